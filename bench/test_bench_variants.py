"""Cost of the TCU's step in each number format (controller.variants), side by side:

- in a compiled loop: `tcu_reset`, then `tcu_step` over the same 1400 recorded input ticks of
  `upshift-2-3` as bench/test_bench_controller.py (the inputs cast to each variant's input
  record), one compiled call a round;
- through the TCU node: the PLANT frames of a recorded lock-step HIL run of `upshift-2-3`
  (2500 ticks) fed to a real `TcuNode` (ports, E2E checks, decode, step, encode, as
  `amt-hil replay` does), one round = the node's start and the whole trace.

- in the closed loop: the rig's in-process stepping loop of `upshift-2-3`
  (`hil.sim.cosim.run_ticks`, plant + driver + TCU), one round a whole run; beside float64 in
  the same run, the difference is the step's (and the boundary conversions') cost.

Every row runs float64, float32 and the fixed-point TCU (its inputs converted to its formats
before the timing, as its node does on the way in). Timings only; nothing here passes or fails
on speed.

Run: .venv/bin/python -m pytest bench/test_bench_variants.py --benchmark-only \
         --benchmark-columns=min,median,mean,max,rounds --benchmark-group-by=group
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from blocks.jit import JIT_OPTIONS
from controller.precision import nested_record
from controller.tcu import tcu_reset, tcu_step
from controller.variants import VARIANTS
from hil.formats.ranges import run_logged
from hil.sim.rig import build_tcu_side
from hil.sim.scenario import load_scenario

N_TICKS = 1400


# the float64 TCU's inputs of a closed-loop upshift-2-3, the same for every variant
US = run_logged(load_scenario("upshift-2-3"))[1][:N_TICKS]


# The records go in as the one-element arrays behind them (`_one_element`), as the nodes pass
# them, and the fresh states are copied and reset inside: from Python, numba types a record
# argument field by field on every call and numpy copies a structured record field by field,
# about 20 us each for the TCU's records, four of them a round (80 us, 57 ns a tick, more than
# the steps themselves); an array argument costs well under 1 us. So a round times the steps.
# (An array's element is typed as a plain record: `nested_record` gives a fixed-point one its
# Q formats, and is the record itself for a float one.)
@numba.njit(**{**JIT_OPTIONS, "cache": False})
def _jitted_loop(p, dw0, dw, us, y):
    dw[0] = dw0[0]
    pr, dwr, yr = nested_record(p[0]), nested_record(dw[0]), nested_record(y[0])
    tcu_reset(pr, dwr, yr, 2)
    acc = 0
    for k in range(us.shape[0]):
        acc |= tcu_step(pr, dwr, nested_record(us[k]), yr)
    return acc


def _one_element(record):
    """The one-element array behind `record` (a record made from a 0-d array, as the float32 and
    fixed-point parameter records are, is viewed as one)."""
    b = record.base
    return b if b.ndim == 1 else b.reshape(1)


def _inputs(u_dtype, variant):
    """The recorded float64 inputs as records of `u_dtype`."""
    if variant != "fixed":
        return US.astype(u_dtype)
    from controller.qtype import to_fixed

    out = np.zeros(len(US), u_dtype)
    for k in range(len(US)):
        out[k] = to_fixed(US[k], u_dtype)
    return out


@pytest.mark.parametrize("variant", VARIANTS)
def test_tcu_step_in_a_jitted_loop(benchmark, variant):
    benchmark.group = f"TCU step by variant: {N_TICKS} ticks in a jitted loop (upshift-2-3 inputs)"
    side = build_tcu_side(load_scenario("upshift-2-3"), variant=variant)
    p, dw0, y0 = side.tcu_p, side.tcu_dw, side.tcu_y
    us = _inputs(side.tcu_u.dtype, variant)
    p, dw0 = _one_element(p), _one_element(dw0)
    dw, y = dw0.copy(), _one_element(y0).copy()

    def run():
        _jitted_loop(p, dw0, dw, us, y)
        return y[0]

    run()  # compile outside the timing
    y = benchmark(run)
    benchmark.extra_info["shift_count"] = int(y["shift_count"])
    benchmark.extra_info["per_tick_ns"] = benchmark.stats.stats.median / N_TICKS * 1e9


@pytest.fixture(scope="module")
def plant_frames(tmp_path_factory):
    from hil.can.bus import parse_bus
    from hil.can.dbc import load_dbc
    from hil.nodes.runner import run_hil
    from hil.runs.replay import read_trace, split_trace

    trace = tmp_path_factory.mktemp("trace") / "t.log"
    run_hil(load_scenario("upshift-2-3"), parse_bus("virtual"), "lockstep", trace=trace)
    matrix = load_dbc()
    return matrix, split_trace(matrix, read_trace(trace)).plant


@pytest.mark.parametrize("variant", VARIANTS)
def test_tcu_node_on_a_recorded_trace(benchmark, plant_frames, variant):
    from hil.runs.replay import drive_tcu

    benchmark.group = "TCU step by variant: through the TCU node (2500 ticks of upshift-2-3 frames)"
    matrix, frames = plant_frames
    sc = load_scenario("upshift-2-3")
    drive_tcu(matrix, build_tcu_side(sc, variant=variant), frames[:30])  # compile / load outside the timing
    # the records are made before the timing (for the fixed-point TCU their conversion from the
    # reset float64 ones takes ~6 ms, a calibration's flashing, not the node's work)
    node, _ = benchmark.pedantic(lambda side: drive_tcu(matrix, side, frames),
                                 setup=lambda: ((build_tcu_side(sc, variant=variant),), {}), rounds=5, iterations=1)
    benchmark.extra_info["steps"] = node.j
    benchmark.extra_info["per_step_us"] = benchmark.stats.stats.median / node.j * 1e6


@pytest.mark.parametrize("variant", VARIANTS)
def test_closed_loop_by_variant(benchmark, variant):
    from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_rig, run_ticks
    from hil.sim.rig import build_rig

    benchmark.group = "TCU step by variant: the closed loop of upshift-2-3 in process (plant + driver + TCU)"
    sc = load_scenario("upshift-2-3")
    run_rig(build_rig(sc, tcu_variant=variant))  # compile / load from cache outside the timing
    benchmark.pedantic(lambda args: run_ticks(*args, 0, sc.n_ticks, DRIVER_PERIOD_TICKS),
                       setup=lambda: ((loop_args(build_rig(sc, tcu_variant=variant)),), {}), rounds=5, iterations=1)
    benchmark.extra_info["per_tick_ns"] = benchmark.stats.stats.median / sc.n_ticks * 1e9
