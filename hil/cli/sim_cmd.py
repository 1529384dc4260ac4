"""`amt-hil sim SCENARIO --out DIR`: the closed loop in-process, no CAN (the fastest path)."""
from __future__ import annotations

from hil.cli.parser import (add_mf4_arg, add_out_args, add_round_params_arg, add_scenario_arg, add_tcu_arg, check_mf4,
                            print_notes, print_written, run_files)
from hil.runs.outputs import RunFolder, format_table
from hil.sim.scenario import load_scenario


def add_sim(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="closed-loop simulation without CAN",
        description="Run a scenario in-process (TCU and plant step functions called directly, no CAN) and write "
        "signals.csv, metrics.json, plot.png and scenario.toml (the resolved scenario) into the output folder "
        "(and signals.mf4 with --mf4).",
    )
    add_scenario_arg(p)
    add_out_args(p)
    add_tcu_arg(p)
    add_round_params_arg(p)
    add_mf4_arg(p)
    p.set_defaults(func=cmd_sim)


def cmd_sim(args) -> int:
    from controller.variants import check_rounding, check_variant

    scenario = load_scenario(args.scenario)
    check_variant(args.tcu, "--tcu: ")
    if args.round_params is not None:
        check_rounding(args.round_params, args.tcu, "--round-params: ")
    check_mf4(args)
    print_notes(scenario)
    if scenario.faults:
        import sys

        print(f"amt-hil: note: {scenario.source}: its {len(scenario.faults)} [[faults]] act on the CAN rig "
              "(amt-hil run); amt-hil sim runs without them", file=sys.stderr)
    with RunFolder(args.out, args.force) as folder:
        from hil.runs.plot import PlotAhead

        plotter = PlotAhead()  # matplotlib loads in a child while numba loads here (hil.runs.plot)
        try:
            from hil.runs.provenance import run_record  # imports numba: only once the input is known good
            from hil.sim.cosim import run_rig
            from hil.sim.rig import build_rig

            rig = build_rig(scenario, tcu_variant=args.tcu, round_params=args.round_params)  # validates the [plant]/[tcu] overrides against the blocks
            record, toml = run_record(scenario, rig.plant, rig.tcu, command="sim")
            result = run_rig(rig)
            overflows = rig.tcu.overflows()
            if overflows is not None:
                record["tcu_overflows"] = overflows
            metrics = folder.commit(scenario, result.signals, result.sim_wall_s, record, toml, plotter=plotter, mf4=args.mf4)
        finally:
            plotter.cancel()
    print(format_table(metrics))
    print_written(args.out, run_files(args))
    return 0
