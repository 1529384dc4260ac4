"""`amt-hil`: the rig's command line.

    amt-hil scenarios                      list the built-in scenarios
    amt-hil check SCENARIO...              validate scenario files without running them
    amt-hil sim SCENARIO --out DIR         closed loop in-process (no CAN): signals, metrics, plot
    amt-hil run SCENARIO --bus BUS --mode lockstep|realtime --out DIR [--trace FILE]
                                           HIL run over CAN (hil/run_command.py)

Each subcommand is one `add_<name>(subparsers)` function in COMMANDS that registers its parser
and its handler.

Bad input of any kind (options, scenario files, output folder) prints one line
`amt-hil: error: <reason>` to stderr and exits with status 2; Ctrl-C exits with 130 and leaves
no half-written output folder.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from hil.outputs import OutputError, check_out_dir, format_table, write_run
from hil.scenario import ScenarioError, builtin_names, load_scenario

PROG = "amt-hil"
EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130


class UsageError(Exception):
    """Bad input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage block and exits from inside parse_args; we want one line
    # and a single place that decides the exit status.
    def error(self, message):
        raise UsageError(message)


def add_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios", description="List the built-in scenarios.")
    p.set_defaults(func=cmd_scenarios)


def cmd_scenarios(args) -> int:
    rows = [load_scenario(name) for name in builtin_names()]
    width = max(len(s.name) for s in rows)
    for s in rows:
        print(f"{s.name:<{width}}  {s.duration_s:6.2f} s  {s.description}")
    return EXIT_OK


def add_check(sub) -> None:
    p = sub.add_parser(
        "check", help="validate scenario files", description="Validate scenarios (built-in names or TOML paths) without running them."
    )
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="built-in name or path to a .toml file")
    p.set_defaults(func=cmd_check)


def cmd_check(args) -> int:
    for arg in args.scenarios:
        s = load_scenario(arg)
        print(f"{arg}: ok: '{s.name}', {s.duration_s:g} s, {len(s.events)} event(s), wear {s.wear}")
    return EXIT_OK


def add_sim(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="closed-loop simulation without CAN",
        description="Run a scenario in-process (TCU and plant step functions called directly, no CAN) "
        "and write signals.csv, metrics.json and plot.png into the output folder.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name (see `amt-hil scenarios`) or path to a .toml file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must not exist, be empty, or --force)")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds a previous run")
    p.set_defaults(func=cmd_sim)


def cmd_sim(args) -> int:
    scenario = load_scenario(args.scenario)
    check_out_dir(args.out, args.force)
    from hil.cosim import build_rig, run_rig  # imports numba: only once the input is known good

    try:
        rig = build_rig(scenario)  # validates the [plant]/[tcu] overrides against the blocks
    except ValueError as e:
        raise UsageError(str(e)) from None
    result = run_rig(rig)
    metrics = write_run(args.out, scenario, result.signals, result.sim_wall_s, force=args.force)
    print(format_table(metrics))
    print(f"wrote {args.out}/: signals.csv, metrics.json, plot.png")
    return EXIT_OK


def add_run(sub) -> None:
    # the HIL run lives with the rig's nodes (hil/run_command.py)
    from hil.run_command import add_run as add

    add(sub)


# One entry per subcommand, in the order `amt-hil --help` lists them.
COMMANDS: list[Callable] = [add_scenarios, add_check, add_sim, add_run]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Software HIL rig for an AMT gearshift controller (Glielmo et al. 2006).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (UsageError, ScenarioError, OutputError) as e:
        return _fail(e)


def _fail(e: Exception) -> int:
    msg = " ".join(str(e).split("\n"))
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":
    # run through the package module, so that `python -m hil.cli` and the subcommand modules
    # share one set of exception classes (this file would otherwise be loaded twice)
    from hil.cli import main as _main

    sys.exit(_main())
