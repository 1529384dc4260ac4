"""The command line's conventions: one-line usage errors, and the options several commands share.

argparse prints a usage block and exits from inside `parse_args`; `Parser.error` raises
`UsageError` instead, so that every bad input, from argparse or from a file, is printed the
same way (one line, exit status 2) by `hil.cli.main`.
"""
from __future__ import annotations

import argparse

from blocks.errors import InputError


class UsageError(InputError):
    """Bad command-line input: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def add_scenario_arg(p) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name (see `amt-hil scenarios`) or path to a .toml file")


def add_out_args(p) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must not exist, be empty, or --force)")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds a previous run")


def add_tcu_arg(p) -> None:
    from controller.variants import DEFAULT_VARIANT, VARIANTS  # numba-free

    p.add_argument("--tcu", default=DEFAULT_VARIANT, choices=VARIANTS,
                   help="the TCU's number format: float64 (reference), float32 (the same step on float32 records), "
                        "fixed (the integer TCU, controller.qtype; on the bus it reads and writes the DBC's raw integers); default float64")


def add_round_params_arg(p) -> None:
    from controller.variants import ROUNDINGS  # numba-free

    p.add_argument("--round-params", choices=ROUNDINGS, metavar="FORMAT",
                   help="with --tcu float64: its parameters rounded into FORMAT's storage (float32 or fixed), "
                        "nothing else changed: the closed loop's own conditioning (a floor, `amt-hil backtoback --floor`)")


def add_mf4_arg(p, help_text: str | None = None) -> None:
    p.add_argument("--mf4", action="store_true",
                   help=help_text or "also write signals.mf4: the signals in ASAM MDF 4.10 with units, value texts and "
                                     "the scenario (docs/mdf4.md; needs the optional extra mdf: pip install 'amt-hil[mdf]')")


def add_rt_arg(p, default: str) -> None:
    from hil.nodes.realtime import RT_MODES  # numba-free

    p.add_argument("--rt", default=default, choices=RT_MODES,
                   help="real-time measures of a real-time run (SCHED_FIFO, one core per node, mlockall; "
                        "docs/hil.md): auto applies what the machine allows, on fails if any is refused, off none; "
                        f"reported in metrics.json hil.rt; default {default}")


def check_mf4(args) -> None:
    """With --mf4, fail before the run if asammdf is missing (one line naming the extra)."""
    if getattr(args, "mf4", False):
        from hil.can.recorder import require_asammdf

        require_asammdf("--mf4")


def run_files(args) -> list[str]:
    """The run folder's files a command writes (RUN_FILES, and signals.mf4 with --mf4)."""
    from hil.runs.outputs import MF4, RUN_FILES

    return list(RUN_FILES) + ([MF4] if getattr(args, "mf4", False) else [])


def print_written(folder, files) -> None:
    print(f"wrote {folder}/: {', '.join(files)}")


def print_notes(scenario) -> None:
    """The scenario's notes (retired parameters it still sets) on stderr, one line each."""
    import sys

    for note in scenario.notes:
        print(f"amt-hil: note: {note}", file=sys.stderr)
