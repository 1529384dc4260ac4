"""`amt-hil backtoback REF VAR --out DIR`: a TCU variant's sweep against the float64 sweep of the
same campaign, row by row on issue 9's bounds and as populations (hil.formats.backtoback_sweeps)."""
from __future__ import annotations

from hil.cli.parser import add_out_args, print_written


def add_backtoback(sub) -> None:
    p = sub.add_parser(
        "backtoback",
        help="compare two sweeps of one campaign (a TCU variant against float64)",
        description="Compare the sweep folder VAR (e.g. `amt-hil sweep C --tcu fixed`) with the sweep folder REF of the "
        "same campaign (`--tcu float64`): every shift on the bounds of a float32 or fixed-point TCU against float64, "
        "and the populations (paired differences with their equivalence test, distributions); writes "
        "backtoback.json and rows.parquet into DIR.",
    )
    p.add_argument("reference", metavar="REF", help="the reference sweep's folder (amt-hil sweep ... --tcu float64)")
    p.add_argument("variant", metavar="VAR", help="the variant's sweep folder (amt-hil sweep ... --tcu float32|fixed)")
    p.add_argument("--floor", metavar="FLOOR", help="a sweep of the float64 TCU with its parameters rounded "
                   "(amt-hil sweep ... --tcu float64 --round-params float32|fixed): the reference's own conditioning, "
                   "compared shift by shift beside VAR's differences")
    add_out_args(p)
    p.set_defaults(func=cmd_backtoback)


def cmd_backtoback(args) -> int:
    from hil.formats.backtoback_sweeps import REPORT, ROWS, check_out, compare_sweeps, format_report, write_report

    check_out(args.out, args.force)
    report, rows = compare_sweeps(args.reference, args.variant, args.floor)
    write_report(args.out, report, rows, force=args.force)
    print(format_report(report))
    print_written(args.out, (REPORT, ROWS))
    return 0
