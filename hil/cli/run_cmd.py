"""`amt-hil run SCENARIO --out DIR [--bus BUS] [--mode lockstep|realtime] [--trace FILE]`.

A HIL run: the PLANT node and the TCU node exchange only the DBC's frames over the bus. The
output folder gets signals.csv, metrics.json (with its `hil` section), plot.png,
scenario.toml and the CAN trace, `DIR/trace.blf` unless `--trace` names another file (inside
DIR or elsewhere; the format is the file name's: .blf, .asc, .log, .trc, .mf4) or `--no-trace`.
The trace is written while the run goes and closed whatever happens: a run that fails or is
interrupted keeps its folder with the complete trace and `incomplete.json` only.
"""
from __future__ import annotations

import sys

from blocks.errors import RunError
from hil.cli.parser import (add_mf4_arg, add_out_args, add_rt_arg, add_scenario_arg, add_tcu_arg, check_mf4, print_notes,
                            print_written, run_files)

DEFAULT_TRACE = "trace.blf"


def add_run(sub) -> None:
    p = sub.add_parser(
        "run",
        help="HIL run over a CAN bus (plant and TCU nodes)",
        description="Run a scenario as a HIL test: PLANT and TCU nodes exchanging the DBC's frames over BUS.",
    )
    add_scenario_arg(p)
    p.add_argument("--bus", default="virtual", metavar="BUS",
                   help="socketcan:vcan0 | virtual (both nodes in one process) | udp_multicast:239.74.163.2 "
                        "(only inside a private network namespace); default virtual")
    p.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"),
                   help="lockstep (deterministic) or realtime (1 kHz wall clock)")
    add_out_args(p)
    trace = p.add_mutually_exclusive_group()
    trace.add_argument("--trace", metavar="FILE",
                       help=f"CAN trace of every frame (.blf, .asc, .log, .trc, .mf4: ASAM MDF4 bus logging, "
                            f"recorded as FILE.mf4.log and converted at the end); default DIR/{DEFAULT_TRACE}")
    trace.add_argument("--no-trace", action="store_true", help="record no trace")
    p.add_argument("--dbc", metavar="FILE", help="CAN matrix (default: the packaged hil/amt.dbc)")
    add_tcu_arg(p)
    add_mf4_arg(p)
    add_rt_arg(p, "auto")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from pathlib import Path

    from controller.variants import check_variant
    from hil.can.bus import parse_bus
    from hil.can.recorder import check_trace_path
    from hil.runs.outputs import RunFolder, format_table
    from hil.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    check_variant(args.tcu, "--tcu: ")
    check_mf4(args)
    from hil.nodes.realtime import check_rt

    check_rt(args.rt if args.mode == "realtime" else "off")
    print_notes(scenario)
    spec = parse_bus(args.bus)
    trace = None if args.no_trace else Path(args.trace or Path(args.out) / DEFAULT_TRACE)
    if trace is not None:
        check_trace_path(trace, must_exist_folder=not _inside(trace, args.out))

    from hil.can.bus import check_private_netns
    from hil.can.dbc import DEFAULT_DBC, load_dbc
    from hil.nodes.runner import run_hil
    from hil.runs.provenance import run_record
    from hil.sim.rig import build_rig

    dbc = Path(args.dbc) if args.dbc else DEFAULT_DBC
    matrix = load_dbc(dbc)
    if spec.interface == "udp_multicast":
        check_private_netns()
    with RunFolder(args.out, args.force) as folder:
        rig = build_rig(scenario, tcu_variant=args.tcu)  # the nodes build the same records; this validates them first
        from hil.nodes.steps import tcu_node_state

        tcu_node_state(matrix, rig.tcu)  # the TCU's ports on this DBC, checked here: in two processes its node builds them
        record, toml = run_record(scenario, rig.plant, rig.tcu, command="run", bus=str(spec), mode=args.mode,
                                  dbc=str(matrix.path), dbc_sha256=matrix.sha256)
        trace_file = (folder.staged(trace) or trace) if trace is not None else None
        try:
            result = run_hil(scenario, spec, args.mode, trace=trace_file, dbc_path=dbc, tcu_variant=args.tcu, rt=args.rt)
        except KeyboardInterrupt:
            kept = folder.abandon("interrupted (Ctrl-C)")
            if kept is not None:
                print(f"amt-hil: kept {kept}/ with the complete trace so far and incomplete.json", file=sys.stderr)
            raise
        except RunError as e:
            reason = " ".join(str(e).split())
            kept = folder.abandon(reason)
            if kept is None:
                raise
            raise RunError(f"{reason}; kept {kept}/ with the complete trace so far and incomplete.json") from None
        from hil.runs.faultreport import fault_report, format_fault_table

        report = fault_report(scenario, result.signals, result.injected, matrix, rig.tcu.design_p)
        if result.tcu_overflows is not None:
            record["tcu_overflows"] = result.tcu_overflows
        metrics = folder.commit(scenario, result.signals, result.sim_wall_s, {**record, "hil": result.hil, **report}, toml,
                                mf4=args.mf4)
    print(format_table(metrics))
    if scenario.faults or report["false_alarms"]["count"]:
        print(format_fault_table(report))
    h = result.hil
    print(f"hil: {h['bus']} {h['mode']}, {h['ticks']} ticks, late replies {h['late_replies']}, "
          f"round trip p50 {_ms(h['round_trip_ms']['p50'])}, CRC errors {h['crc_errors']}, "
          f"counter errors {h['counter_errors']}, timeouts {h['timeouts']}, worst-case bus load {h['bus_load_worst_case_pct']} %")
    if h.get("trace_frames_missing"):
        print(f"amt-hil: warning: the trace misses {h['trace_frames_missing']} of the frames the nodes sent "
              "(the recorder's socket overflowed); metrics.json hil.trace_frames_missing", file=sys.stderr)
    files = run_files(args)
    if trace is not None:
        files.append(str(trace.relative_to(args.out)) if _inside(trace, args.out) else f"trace {trace}")
    print_written(args.out, files)
    return 0


def _ms(x) -> str:
    return "-" if x is None else f"{x:.3f} ms"  # none measured: a plant killed by a fault


def _inside(path, folder) -> bool:
    from pathlib import Path

    try:
        Path(path).resolve().relative_to(Path(folder).resolve())
        return True
    except ValueError:
        return False
