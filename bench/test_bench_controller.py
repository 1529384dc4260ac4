"""Cost of the TCU's 1 ms step: compiled, called from a jitted loop and from Python, side by
side with the same code in pure Python (the controller package imported with numba's JIT
disabled, what NUMBA_DISABLE_JIT=1 gives); and the closed-loop real-time factor of every
built-in scenario (plant + driver + TCU in-process, hil.sim.cosim).

The step benchmarks replay the same recorded input sequence: the TCU's inputs during the first
1400 ticks of `upshift-2-3` (engaged, slipping-opening, synchronization, go-to-slipping,
slipping-closing, lock-up, engaged). Divide by 1400 for the cost of one tick. Timings only;
nothing here passes or fails on speed.

Run: .venv/bin/python -m pytest bench/test_bench_controller.py --benchmark-only \
         --benchmark-columns=min,median,mean,max,rounds --benchmark-group-by=group
"""
from __future__ import annotations

import dataclasses
import importlib
import sys

import numba
import numpy as np
import pytest

from blocks.jit import JIT_OPTIONS
from controller.tcu import TCU_U, make_tcu_params, new_tcu_records, tcu_reset, tcu_step
from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_rig, run_ticks
from hil.sim.rig import build_rig
from hil.sim.scenario import builtin_names, load_scenario
from tests.helpers import python_closed_loop

N_TICKS = 1400
GROUP = f"controller: {N_TICKS} TCU ticks (upshift-2-3 inputs replayed)"
P = make_tcu_params()


def _record_inputs(n):
    us = np.zeros(n, TCU_U)

    def record(k, u):
        us[k] = u

    python_closed_loop("upshift-2-3", n, inputs=record)
    return us


US = _record_inputs(N_TICKS)


def _fresh(reset=tcu_reset, records=new_tcu_records):
    dw, u, y = records()
    reset(P, dw, y, 2)
    return dw, y


# not cached: numba's cache would keep an old tcu_step inside it after controller/*.py changes.
# The records go in as the arrays behind them, fresh states copied and reset inside (as in
# bench/test_bench_variants.py): numba types a record argument from Python field by field,
# ~20 us for the TCU's, which would be ~30 ns of every tick here; so a round times the steps.
@numba.njit(**{**JIT_OPTIONS, "cache": False})
def _jitted_loop(p, dw0, dw, us, y):
    dw[0] = dw0[0]
    tcu_reset(p[0], dw[0], y[0], 2)
    acc = 0
    for k in range(us.shape[0]):
        acc |= tcu_step(p[0], dw[0], us[k], y[0])
    return acc


def test_tcu_step_in_a_jitted_loop(benchmark):
    benchmark.group = GROUP
    dw0, _, y = (r.base for r in new_tcu_records())
    dw = dw0.copy()

    def run():
        _jitted_loop(P.base, dw0, dw, US, y)
        return y[0]

    run()  # compile outside the timing
    y = benchmark(run)
    benchmark.extra_info["shift_count"] = int(y["shift_count"])


def test_tcu_step_called_from_python(benchmark):
    benchmark.group = GROUP

    def run():
        dw, y = _fresh()
        for k in range(N_TICKS):
            tcu_step(P, dw, US[k], y)
        return y

    run()
    y = benchmark(run)
    benchmark.extra_info["shift_count"] = int(y["shift_count"])


def _pure_python_tcu_module():
    """controller.tcu imported afresh with numba's JIT disabled, without disturbing the compiled
    modules everyone else uses."""
    names = [n for n in sys.modules if n == "controller" or n.startswith("controller.")]
    saved = {n: sys.modules.pop(n) for n in names}
    was = numba.config.DISABLE_JIT
    numba.config.DISABLE_JIT = True
    try:
        pure = importlib.import_module("controller.tcu")
    finally:
        numba.config.DISABLE_JIT = was
        for n in [n for n in sys.modules if n == "controller" or n.startswith("controller.")]:
            sys.modules.pop(n)
        sys.modules.update(saved)
    assert not isinstance(pure.tcu_step, numba.core.dispatcher.Dispatcher)
    return pure


def test_tcu_step_pure_python(benchmark):
    benchmark.group = GROUP
    pure = _pure_python_tcu_module()
    p = pure.make_tcu_params()

    def run():
        dw, _, y = pure.new_tcu_records()
        pure.tcu_reset(p, dw, y, 2)
        for k in range(N_TICKS):
            pure.tcu_step(p, dw, US[k], y)
        return y

    y = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    benchmark.extra_info["shift_count"] = int(y["shift_count"])


# ------------------------------------------------------------------ closed-loop real-time factor

def _stepping_loop(args, n):
    run_ticks(*args, 0, n, DRIVER_PERIOD_TICKS)


def _bench_closed_loop(benchmark, sc):
    """One round = the stepping loop of one whole in-process run (`hil.sim.cosim.run_ticks`, the
    loop `run_rig` times), its records and pre-faulted signals made outside the timing."""
    run_rig(build_rig(sc))  # compile / load from cache outside the timing
    benchmark.pedantic(_stepping_loop, setup=lambda: ((loop_args(build_rig(sc)), sc.n_ticks), {}),
                       rounds=5, iterations=1)
    benchmark.extra_info["sim_s"] = sc.n_ticks * 1e-3
    benchmark.extra_info["realtime_factor_median"] = sc.n_ticks * 1e-3 / benchmark.stats.stats.median
    benchmark.extra_info["per_tick_ns_median"] = benchmark.stats.stats.median / sc.n_ticks * 1e9


@pytest.mark.parametrize("integrator", [0, 1], ids=["exact", "rk4"])
@pytest.mark.parametrize("name", builtin_names())
def test_closed_loop_scenario(benchmark, name, integrator):
    """The real-time factor is the simulated time over a round's time. `rk4`: the plant's
    integrator 1 (RK4 for every tick, what the closed loop ran before the exact ticks), side
    by side."""
    benchmark.group = f"closed loop: {name}, in-process (hil.sim.cosim)"
    sc = load_scenario(name)
    _bench_closed_loop(benchmark, dataclasses.replace(sc, plant_overrides={**sc.plant_overrides, "integrator": integrator}))


@pytest.mark.parametrize("name", ["upshift-2-3", "launch"])
def test_closed_loop_electrohydraulic_actuator(benchmark, name):
    """The closed loop with the electrohydraulic clutch actuator (plant parameter actuator_model
    1): a nonlinear model, RK4 for every tick (docs/plant.md section 5), its own row beside the
    default models' (`test_closed_loop_scenario`)."""
    benchmark.group = f"closed loop: {name}, in-process (hil.sim.cosim)"
    sc = load_scenario(name)
    _bench_closed_loop(benchmark, dataclasses.replace(sc, plant_overrides={**sc.plant_overrides, "actuator_model": 1}))
