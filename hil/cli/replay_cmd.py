"""`amt-hil replay TRACE --out DIR [--dbc FILE] [--scenario SCENARIO] [--force]`.

The TCU driven open loop by the PLANT and DRIVER frames of a recorded trace, its TCU frames
compared with the trace's, signal by signal (hil.runs.replay). Writes DIR/replay.json (and
DIR/signals.mf4 with --mf4: both sides' frames decoded); exit
status 0 when nothing diverged, 1 when something did, 2 on bad input.
"""
from __future__ import annotations

import sys

from hil.cli.parser import add_mf4_arg, check_mf4, print_written

EXIT_SAME, EXIT_DIVERGED = 0, 1


def add_replay(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="drive the TCU with a recorded trace and compare its frames",
        description="Feed the PLANT frames of TRACE (.blf, .asc, .log, .trc, .mf4) to a TCU node in lock-step with the "
        "trace's ticks, compare its TCU_Command and TCU_Status frames with the trace's signal by signal (one LSB "
        "for scaled signals, exact for codes and flags) and write DIR/replay.json. Exit status 0: no mismatch; "
        "1: a divergence (replay.json names the first); 2: bad input.",
    )
    p.add_argument("trace", metavar="TRACE", help="CAN trace: .blf, .asc, .log (candump -L), .trc or .mf4 (ASAM MDF4 bus logging; needs the extra mdf)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder for replay.json (must not exist or be empty)")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds a previous replay")
    p.add_argument("--dbc", metavar="FILE", help="CAN matrix (default: the packaged hil/amt.dbc)")
    p.add_argument("--scenario", metavar="SCENARIO",
                   help="TCU parameters and initial state: built-in name or .toml; default TRACE's folder's "
                        "scenario.toml if there is one, else the defaults with the initial gear of the first "
                        "PLANT_Actuation frame")
    add_mf4_arg(p, "also write DIR/signals.mf4: the trace's frames and the replay's TCU frames decoded with the DBC, "
                   "side by side (ASAM MDF 4.10; docs/mdf4.md; needs the optional extra mdf)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args) -> int:
    from hil.runs.outputs import MF4
    from hil.runs.replay import REPORT, check_report_dir, replay_trace, summary_line, write_replay_mf4, write_report

    check_report_dir(args.out, args.force)  # before the replay: a bad --out costs no time
    check_mf4(args)
    result = replay_trace(args.trace, dbc=args.dbc, scenario=args.scenario)
    also = (lambda stage: write_replay_mf4(stage, result, args.dbc)) if args.mf4 else None
    write_report(args.out, result.report, args.force, also)
    for w in result.report["scenario"]["warnings"]:
        print(f"amt-hil: warning: {w}", file=sys.stderr)
    print(summary_line(result.report))
    print_written(args.out, [REPORT] + ([MF4] if args.mf4 else []))
    return EXIT_DIVERGED if result.diverged else EXIT_SAME
