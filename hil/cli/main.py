"""`amt-hil`: the rig's command line.

    amt-hil scenarios                      list the built-in scenarios
    amt-hil check SCENARIO...              validate scenario files without running them
    amt-hil sim SCENARIO --out DIR         closed loop in-process (no CAN): signals, metrics, plot
    amt-hil run SCENARIO --out DIR [--bus BUS] [--mode lockstep|realtime] [--trace FILE]
                                           HIL run over CAN; the trace goes into DIR/trace.blf
    amt-hil replay TRACE --out DIR         drive the TCU with a recorded trace, compare its frames
    amt-hil node tcu --bus BUS             a TCU node alone on a bus, until stopped
    amt-hil campaigns                      list the built-in campaigns
    amt-hil sweep CAMPAIGN --out DIR       a campaign of variants on local cores or a Dask cluster
    amt-hil backtoback REF VAR --out DIR   two sweeps of one campaign, a TCU variant against float64

Each subcommand is one `add_<name>(subparsers)` function in COMMANDS that registers its parser
and its handler, in a module of its own (hil/cli/*_cmd.py) that imports what it runs only when
it runs: `amt-hil check` never imports numba.

Bad input of any kind (options, scenario files, DBC, trace, output folder: every
`blocks.errors.InputError`) prints one line `amt-hil: error: <reason>` to stderr and exits
with status 2, as does a HIL run whose node died or did not start; Ctrl-C exits with 130.
Anything else is a bug and keeps its traceback.
"""
from __future__ import annotations

import sys
from collections.abc import Callable

from blocks.errors import InputError, RunError
from hil.cli.backtoback_cmd import add_backtoback
from hil.cli.info_cmd import add_check, add_scenarios
from hil.cli.node_cmd import add_node
from hil.cli.parser import Parser
from hil.cli.replay_cmd import add_replay
from hil.cli.run_cmd import add_run
from hil.cli.sim_cmd import add_sim
from hil.cli.sweep_cmd import add_campaigns, add_sweep

PROG = "amt-hil"
EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130

# One entry per subcommand, in the order `amt-hil --help` lists them.
COMMANDS: list[Callable] = [add_scenarios, add_check, add_sim, add_run, add_replay, add_node, add_campaigns, add_sweep, add_backtoback]


def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Software HIL rig for an AMT gearshift controller (Glielmo et al. 2006).")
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
    except (InputError, RunError) as e:
        return _fail(e)


def entry() -> None:
    """The `amt-hil` program (console script and `python -m hil.cli`): `main`, then exit.
    The objects left at exit (numba's type registries, the compiled code) are frozen first, so
    that the interpreter's last garbage collections skip them: ~0.1 s less at every exit."""
    import gc

    code = main()
    sys.stdout.flush()
    gc.freeze()
    sys.exit(code)


def _fail(e: Exception) -> int:
    msg = " ".join(str(e).split())
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return EXIT_USAGE
