"""Cost of the plant's 1 ms tick: the compiled step called from Python and from a jitted loop,
side by side with what a user would write instead: the same model stepped by
`scipy.integrate.solve_ivp` over each 1 ms, and the plant's own code in pure Python.

Every benchmark advances the same 100 ms (100 ticks) from the same state: slipping in 5th
gear (the stiffest configuration: clutch-side pole ~ -5700 1/s), engine torque equal to the
clutch capacity, a smooth segment without lock-up, so that solve_ivp needs no event handling.
Divide by 100 for the cost of one tick. The realistic models (docs/plant.md) are rows of their
own, and a second group runs 2000 ticks per call from records made outside the timing (divide
by 2000). Timings only; nothing here passes or fails on speed.

Run: .venv/bin/python -m pytest bench/test_bench_plant.py --benchmark-only \
         --benchmark-columns=min,median,mean,max,rounds --benchmark-group-by=group
"""
from __future__ import annotations

import importlib
import math
import sys

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from blocks.jit import JIT_OPTIONS
from plant.plant import make_plant_params, new_plant_records, plant_reset, plant_step

N_TICKS = 100
GEAR = 5
T_C = 30.0  # clutch capacity held, N m
GROUP = "plant: 100 ticks (100 ms), slipping in 5th"

P = make_plant_params()
I_TOT = P["i_g"][GEAR - 1] * P["i_d"]


def _x_for_capacity(p, T):
    k = p["T_c_full_nm"] / (p["x_full_mm"] - p["x_kiss_mm"] - 0.5 * p["x_toe_mm"])
    return p["x_kiss_mm"] + T / k + 0.5 * p["x_toe_mm"]


X_C = _x_for_capacity(P, T_C)
INIT = (GEAR, 400.0, 150.0, 150.0 / I_TOT, X_C, T_C)


def _fresh(mod_reset=plant_reset, mod_records=new_plant_records):
    dw, u, y = mod_records()
    mod_reset(P, dw, y, *INIT)
    u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = T_C, X_C, 0.0, GEAR
    return dw, u, y


# --------------------------------------------------------------------------- compiled plant

def test_plant_step_called_from_python(benchmark):
    benchmark.group = GROUP

    def run():
        dw, u, y = _fresh()
        for _ in range(N_TICKS):
            plant_step(P, dw, u, y)
        return y

    run()  # compile / load from cache outside the timing
    y = benchmark(run)
    benchmark.extra_info["w_c_end_rad_s"] = float(y["w_c_rad_s"])


# not cached: numba's cache would keep an old plant_step inside it after plant/*.py changes
@numba.njit(**{**JIT_OPTIONS, "cache": False})
def _jitted_loop(p, dw, u, y, n):
    for _ in range(n):
        plant_step(p, dw, u, y)
    return y["w_c_rad_s"]


def test_plant_step_in_a_jitted_loop(benchmark):
    benchmark.group = GROUP

    def run():
        dw, u, y = _fresh()
        return _jitted_loop(P, dw, u, y, N_TICKS)

    run()
    w_c = benchmark(run)
    benchmark.extra_info["w_c_end_rad_s"] = float(w_c)


# the realistic models (docs/plant.md), each alone and all together, against the default's cost
MODELS = {
    "engine paths and drag": {"tau_e_s": 0.1, "tau_e_cut_s": 0.003, "T_drag_0_nm": 18.9,
                              "T_drag_1_nm_s_rad": 0.028, "T_drag_2_nm_s2_rad2": 8.9e-5},
    "toothed wheels 60-2/40/48": {"teeth_e": 60, "gap_teeth_e": 2, "teeth_c": 40, "teeth_w": 48},
    "electrohydraulic actuator": {"actuator_model": 1},
}
MODELS["all of them"] = {k: v for m in MODELS.values() for k, v in m.items()}


@pytest.mark.parametrize("models", list(MODELS))
def test_plant_step_in_a_jitted_loop_with_realistic_models(benchmark, models):
    benchmark.group = GROUP
    p = make_plant_params(MODELS[models])

    def run():
        dw, u, y = new_plant_records()
        plant_reset(p, dw, y, *INIT)
        u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = T_C, X_C, 0.0, GEAR
        return _jitted_loop(p, dw, u, y, N_TICKS)

    run()
    w_c = benchmark(run)
    benchmark.extra_info["w_c_end_rad_s"] = float(w_c)


LONG = 2000
GROUP_LONG = f"plant: {LONG} ticks per call (the per-call Python overhead amortised), slipping in 5th"


@pytest.mark.parametrize("models", ["default", *MODELS])
def test_plant_step_in_a_long_jitted_loop(benchmark, models):
    # Records built and reset outside the timing: what the compiled tick itself costs, without
    # the ~10-20 us of unboxing the records that each call from Python pays (it grows with the
    # number of fields, 0.05 us a scalar, 0.13 us an array field, measured)
    benchmark.group = GROUP_LONG
    p = make_plant_params(MODELS.get(models, {}))

    def setup():
        dw, u, y = new_plant_records()
        plant_reset(p, dw, y, *INIT)
        u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = T_C, X_C, 0.0, GEAR
        return (p, dw, u, y, LONG), {}

    _jitted_loop(*setup()[0])
    benchmark.pedantic(_jitted_loop, setup=setup, rounds=300, warmup_rounds=5)


GROUP_SLIP = f"plant: {LONG} ticks per call, slipping in 5th (the exact unlocked tick against RK4)"


@pytest.mark.parametrize("integrator", [0, 1], ids=["exact (integrator 0)", "RK4 (integrator 1)"])
def test_slipping_tick_in_a_long_jitted_loop(benchmark, integrator):
    # the state of the other slipping rows, default models: the exact step of plant.exact_slip
    # against the ten RK4 substeps it replaces
    benchmark.group = GROUP_SLIP
    p = make_plant_params({"integrator": integrator})

    def setup():
        dw, u, y = new_plant_records()
        plant_reset(p, dw, y, *INIT)
        u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = T_C, X_C, 0.0, GEAR
        return (p, dw, u, y, LONG), {}

    args = setup()[0]
    _jitted_loop(*args)
    assert args[1]["locked"] == 0 and args[1]["n_exact_ticks"] == (LONG if integrator == 0 else 0)
    benchmark.pedantic(_jitted_loop, setup=setup, rounds=300, warmup_rounds=5)


GROUP_LOCKED = f"plant: {LONG} ticks per call, clutch locked in 3rd (the exact tick against RK4)"
LOCKED_INIT_W = 250.0


@pytest.mark.parametrize("integrator", [0, 1], ids=["exact (integrator 0)", "RK4 (integrator 1)"])
@pytest.mark.parametrize("lag", [False, True], ids=["ideal engine", "engine lag 0.1 s"])
def test_locked_tick_in_a_long_jitted_loop(benchmark, integrator, lag):
    # 2 s of steady acceleration in 3rd, clutch closed (most of a scenario's ticks)
    benchmark.group = GROUP_LOCKED
    p = make_plant_params({"integrator": integrator, **({"tau_e_s": 0.1} if lag else {})})
    i3 = p["i_g"][2] * p["i_d"]

    def setup():
        dw, u, y = new_plant_records()
        plant_reset(p, dw, y, 3, LOCKED_INIT_W, LOCKED_INIT_W, LOCKED_INIT_W / i3, p["x_full_mm"], 60.0)
        u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = 120.0, p["x_full_mm"], 0.0, 3
        return (p, dw, u, y, LONG), {}

    w = _jitted_loop(*setup()[0])
    benchmark.pedantic(_jitted_loop, setup=setup, rounds=300, warmup_rounds=5)
    benchmark.extra_info["w_c_end_rad_s"] = float(w)
    benchmark.extra_info["per_tick_ns"] = benchmark.stats.stats.median / LONG * 1e9


# ------------------------------------------------------------------------ pure-Python plant

def _pure_python_plant_module():
    """plant.plant imported afresh with numba's JIT disabled (what NUMBA_DISABLE_JIT=1 gives),
    without disturbing the compiled modules everyone else uses."""
    names = ["plant.plant", "plant.clutch", "plant.sensors", "plant.exact"]
    saved = {n: sys.modules.pop(n) for n in names if n in sys.modules}
    pkg = sys.modules["plant"]
    saved_attrs = {n.split(".")[1]: getattr(pkg, n.split(".")[1], None) for n in names}
    was = numba.config.DISABLE_JIT
    numba.config.DISABLE_JIT = True
    try:
        pure = importlib.import_module("plant.plant")
    finally:
        numba.config.DISABLE_JIT = was
        for n in names:
            sys.modules.pop(n, None)
        sys.modules.update(saved)
        for a, v in saved_attrs.items():
            if v is not None:
                setattr(pkg, a, v)
    assert not isinstance(pure.plant_step, numba.core.dispatcher.Dispatcher)
    return pure


def test_plant_step_pure_python(benchmark):
    benchmark.group = GROUP
    pure = _pure_python_plant_module()

    def run():
        dw, u, y = _fresh(pure.plant_reset, pure.new_plant_records)
        for _ in range(N_TICKS):
            pure.plant_step(P, dw, u, y)
        return y

    y = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    benchmark.extra_info["w_c_end_rad_s"] = float(y["w_c_rad_s"])


# ------------------------------------------------------------------------- solve_ivp stepping

def _rhs_numpy(p, gear, slip_dir, T_e, x_ref):
    """Eqs. (1)-(4) slipping, with the actuator; z = [w_e, w_c, w_w, twist, x_c]."""
    J_e, J_c, J_w = p["J_e"], p["J_c"], p["J_w"]
    k, b = p["k_tw"], p["beta_tw"]
    i = p["i_g"][gear - 1] * p["i_d"]
    x_kiss, x_toe, x_full = p["x_kiss_mm"], p["x_toe_mm"], p["x_full_mm"]
    k_lin = p["T_c_full_nm"] / (x_full - x_kiss - 0.5 * x_toe)
    alpha = math.atan(p["grade_pct"] / 100.0)
    F_roll = p["c_rr"] * p["m_kg"] * 9.81 * math.cos(alpha)
    F_grade = p["m_kg"] * 9.81 * math.sin(alpha)
    c_aero = 0.5 * p["rho_air_kg_m3"] * p["cd_a_m2"]
    r, eps = p["r_w_m"], p["v_roll_eps_m_s"]
    tau_x, rate_max = p["tau_x_s"], p["x_rate_max_mm_s"]

    def capacity(x):
        d = min(x, x_full) - x_kiss
        if d <= 0.0:
            return 0.0
        return k_lin * d * d / (2 * x_toe) if d < x_toe else k_lin * (d - 0.5 * x_toe)

    def f(t, z):
        w_e, w_c, w_w, th, x = z
        T_c = slip_dir * capacity(x)
        rel = w_c / i - w_w
        T_sh = k * th + b * rel
        v = r * w_w
        T_L = r * (F_roll * np.clip(v / eps, -1.0, 1.0) + c_aero * v * abs(v) + F_grade)
        dx = np.clip((x_ref - x) / tau_x, -rate_max, rate_max)
        return np.array([(T_e - T_c) / J_e, (T_c - T_sh / i) / J_c, (T_sh - T_L) / J_w, rel, dx])

    return f


@pytest.mark.parametrize("method", ["RK45", "Radau", "LSODA"])
def test_solve_ivp_over_each_1_ms(benchmark, method):
    benchmark.group = GROUP
    dw, u, y = _fresh()
    z0 = np.array([y["w_e_rad_s"], y["w_c_rad_s"], y["w_w_rad_s"], y["twist_rad"], y["x_c_mm"]])
    f = _rhs_numpy(P, GEAR, 1.0, T_C, X_C)
    dt = P["dt_s"]

    def run():
        z = z0
        for k in range(N_TICKS):
            sol = solve_ivp(f, (k * dt, (k + 1) * dt), z, method=method, rtol=1e-8, atol=1e-10)
            z = sol.y[:, -1]
        return z

    z = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    # how close it ends to the compiled plant (same model, RK4 at 0.1 ms)
    dw, u, y = _fresh()
    for _ in range(N_TICKS):
        plant_step(P, dw, u, y)
    benchmark.extra_info["w_c_end_rad_s"] = float(z[1])
    benchmark.extra_info["rel_diff_w_c_vs_plant"] = float(abs(z[1] / y["w_c_rad_s"] - 1.0))
