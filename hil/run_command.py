"""`amt-hil run SCENARIO --bus BUS --mode lockstep|realtime --out DIR [--trace FILE]`.

A HIL run: the PLANT node and the TCU node exchange only the DBC's frames over the bus. The
output folder gets signals.csv, metrics.json (with its `hil` section) and plot.png, written
atomically; the trace (if asked for) is written through python-can's writer for its suffix and
is complete even when the run is interrupted or a node dies.
"""
from __future__ import annotations

from hil.bus import BusError, parse_bus


def add_run(sub) -> None:
    from hil.runner import MODES

    p = sub.add_parser(
        "run",
        help="HIL run over a CAN bus (plant and TCU nodes)",
        description="Run a scenario as a HIL test: PLANT and TCU nodes exchanging the DBC's frames over BUS.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name or path to a .toml file")
    p.add_argument("--bus", default="virtual", metavar="BUS",
                   help="socketcan:vcan0 | virtual (both nodes in one process) | udp_multicast:239.74.163.2 "
                        "(only inside a private network namespace); default virtual")
    p.add_argument("--mode", default="lockstep", choices=MODES, help="lockstep (deterministic) or realtime (1 kHz wall clock)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--trace", metavar="FILE", help="CAN trace of every frame (.blf, .asc, .log, .trc, .mf4)")
    p.add_argument("--dbc", metavar="FILE", help="CAN matrix (default: the packaged hil/amt.dbc)")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds a previous run")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from hil.cli import UsageError
    from hil.outputs import check_out_dir, format_table, write_run
    from hil.recorder import TraceError, check_trace_path
    from hil.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    try:
        spec = parse_bus(args.bus)
        trace = check_trace_path(args.trace) if args.trace else None
    except (BusError, TraceError) as e:
        raise UsageError(str(e)) from None
    check_out_dir(args.out, args.force)

    from hil.dbc import DEFAULT_DBC, DbcError, load_dbc
    from hil.runner import HilError, run_hil

    dbc = args.dbc or DEFAULT_DBC
    try:
        load_dbc(dbc)
        if spec.interface == "udp_multicast":
            from hil.bus import check_private_netns
            check_private_netns()
        result = run_hil(scenario, spec, args.mode, trace=trace, dbc_path=dbc)
    except (DbcError, BusError, HilError, ValueError) as e:
        raise UsageError(str(e)) from None
    metrics = write_run(args.out, scenario, result.signals, result.sim_wall_s, force=args.force,
                        extra_metrics={"hil": result.hil})
    print(format_table(metrics))
    h = result.hil
    print(f"hil: {h['bus']} {h['mode']}, {h['ticks']} ticks, late replies {h['late_replies']}, "
          f"round trip p50 {h['round_trip_ms']['p50']:.3f} ms, CRC errors {h['crc_errors']}, "
          f"counter errors {h['counter_errors']}, timeouts {h['timeouts']}, worst-case bus load {h['bus_load_worst_case_pct']} %")
    print(f"wrote {args.out}/: signals.csv, metrics.json, plot.png" + (f"; trace {trace}" if trace else ""))
    return 0
