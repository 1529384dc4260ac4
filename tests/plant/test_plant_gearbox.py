"""Gearbox and synchronizer rules, engine stall and the zero-speed stop, command validation,
sensors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant.plant import make_plant_params, new_plant_records, plant_reset, plant_step
from tests.plant.test_plant_support import (
    ST_BAD_INPUT,
    ST_DISENGAGE_REFUSED,
    ST_ENGAGE_BLOCKED,
    ST_GEAR_ENGAGED,
    ST_STALLED,
    energy_residual_j,
    energy_throughput_j,
    first_tick_with,
    position_for_capacity_mm,
    ratio,
    road_load_nm,
    simulate,
    times,
)


def neutral_after(p, g_old, w_w=30.0):
    """Initial state in neutral, clutch open, clutch shaft still at the old gear's speed."""
    w_c = ratio(p, g_old) * w_w
    return (0, 250.0, w_c, w_w, 0.0, 0.0)


@pytest.mark.parametrize("g_old, g_new", [(2, 3), (4, 5), (4, 3), (2, 1)])
@pytest.mark.parametrize("T_s", [5.0, 15.0])
def test_synchronizer_matches_speeds_in_jc_dv_over_ts_and_only_then_engages(g_old, g_new, T_s):
    p = make_plant_params()
    init = neutral_after(p, g_old)
    w_w0 = init[3]
    i_new = ratio(p, g_new)
    dv0 = i_new * w_w0 - init[2]          # > 0: the shaft must speed up (downshift)
    s = math.copysign(1.0, dv0)
    # Clutch open: the synchronizer torque s*T_s alone acts on J_c; its reaction -i s T_s and
    # the road load act on J_w. d(dv)/dt = i dw_w - dw_c, constant over a ~10-50 ms sync.
    dw_c = s * T_s / p["J_c"]
    dw_w = (-i_new * s * T_s - road_load_nm(p, w_w0)) / p["J_w"]
    closing_rate = abs(i_new * dw_w - dw_c)
    t_sync = (abs(dv0) - p["w_sync_tol_rad_s"]) / closing_rate
    # the paper's estimate J_c dv / T_s is the leading term (the car is 1e4 x heavier)
    assert math.isclose(t_sync, p["J_c"] * (abs(dv0) - p["w_sync_tol_rad_s"]) / T_s, rel_tol=0.05)

    y0, out, _ = simulate(p, init, 200, T_e=0.0, x_c=0.0, T_s=T_s, gear=g_new)
    k = first_tick_with(out, ST_GEAR_ENGAGED)
    assert k is not None
    t_end = times(p, out)
    # engaged at the end of the substep (h = 0.1 ms) in which |dv| fell below the tolerance;
    # the load changes by < 1e-4 over the sync, so the linear estimate is good to << h
    h = p["dt_s"] / p["n_substeps"]
    t_engage_lo, t_engage_hi = t_end[k] - p["dt_s"], t_end[k]
    assert t_engage_lo - h < t_sync <= t_engage_hi
    # before: neutral, synchronizer torque on, speeds apart by at least the tolerance
    mismatch = np.abs(out["w_c_rad_s"] - i_new * out["w_w_rad_s"])
    assert np.all(out["gear"][:k] == 0)
    assert np.all(mismatch[:k] >= p["w_sync_tol_rad_s"])
    np.testing.assert_array_equal(out["T_s_nm"][:k], s * T_s)
    # after: in gear, the synchronizer idle, engaged once
    assert np.all(out["gear"][k:] == g_new) and np.all(out["T_s_nm"][k + 1:] == 0.0)
    assert np.sum((out["status"] & ST_GEAR_ENGAGED) > 0) == 1
    assert out["E_sync_J"][-1] > 0.0


JERK_WINDOW_TICKS = 10  # hil.runs.metrics' jerk: the 10 ms difference quotient of the car's acceleration


@pytest.mark.parametrize("g_old, g_new", [(2, 3), (4, 5), (4, 3), (2, 1), (5, 4)])
@pytest.mark.parametrize("T_s", [0.5, 5.0])
def test_the_engagement_passes_no_jolt_to_the_car_beyond_the_end_of_the_cone_torque(g_old, g_new, T_s):
    """The cone closes the speed difference to zero before the dog teeth mesh and the halfshaft
    keeps its (zero) twist: what the car feels at the engagement is the cone's reaction i_t T_s
    ending, a step of r_w i_t T_s / J_v in its acceleration, and, where the gear went in within
    the tolerance rather than at the crossing, the damping's pulse beta_tw w_sync_tol / i_t as
    it closes the rest. Stated bound: the jerk over the metrics' 10 ms window at the engagement
    is at most their sum over the window (+2 %): 0.7 to 2.1 m/s^3 here. The plant engaged within
    2 rad/s before and closed the rest through the damping: 0.3 m/s^2 in one tick, ~30 m/s^3."""
    p = make_plant_params()
    init = neutral_after(p, g_old)
    i_new = ratio(p, g_new)
    y0, out, _ = simulate(p, init, 1500, T_e=0.0, x_c=0.0, T_s=T_s, gear=g_new)
    k = first_tick_with(out, ST_GEAR_ENGAGED)
    assert k is not None and k > 2 * JERK_WINDOW_TICKS
    a = out["a_m_s2"]
    w = JERK_WINDOW_TICKS
    jerk = np.abs(a[k - w + 1: k + w] - a[k - 2 * w + 1: k]) / (w * p["dt_s"])
    step = p["r_w_m"] * (i_new * T_s + p["beta_tw"] * p["w_sync_tol_rad_s"] / i_new) / p["J_v"]
    assert jerk.max() <= 1.02 * step / (w * p["dt_s"]) + 1e-6
    # the speed difference is closed (the located crossing, or within the tolerance)
    dv = out["w_c_rad_s"][k] - i_new * out["w_w_rad_s"][k]
    assert abs(dv) < p["w_sync_tol_rad_s"]
    # and the halfshaft keeps its twist: zero before, and after only what the residual (below
    # the tolerance) winds while the damping closes it, dv J_c i_t / beta_tw
    assert out["twist_rad"][k - 1] == 0.0
    assert abs(out["twist_rad"][k]) <= 1.5 * p["w_sync_tol_rad_s"] * p["J_c"] * i_new / p["beta_tw"]


def test_engagement_is_blocked_without_synchronizer_torque_and_reported():
    p = make_plant_params()
    init = neutral_after(p, 2)
    y0, out, _ = simulate(p, init, 300, T_e=0.0, x_c=0.0, T_s=0.0, gear=3)
    assert np.all(out["gear"] == 0)
    assert np.all(out["status"] & ST_ENGAGE_BLOCKED)
    assert first_tick_with(out, ST_GEAR_ENGAGED) is None
    # nothing acts on the clutch shaft: it keeps its speed exactly
    np.testing.assert_array_equal(out["w_c_rad_s"], init[2])


@pytest.mark.parametrize("T_s", [0.0, 20.0])
def test_a_gear_whose_speeds_already_match_goes_in_at_once_without_synchronizer_torque(T_s):
    p = make_plant_params()
    w_w = 30.0
    i3 = ratio(p, 3)
    # within the tolerance but not exactly equal
    init = (0, 250.0, i3 * w_w + 0.5 * p["w_sync_tol_rad_s"], w_w, 0.0, 0.0)
    y0, out, _ = simulate(p, init, 20, T_e=0.0, x_c=0.0, T_s=T_s, gear=3)
    assert first_tick_with(out, ST_GEAR_ENGAGED) == 0
    assert first_tick_with(out, ST_ENGAGE_BLOCKED) is None
    assert np.all(out["gear"] == 3)
    # no synchronizer torque ever acted: it would have thrown the tiny J_c through zero
    # mismatch inside the first substep (20 N m / J_c * 0.1 ms = 0.5 rad/s)
    assert np.all(out["T_s_nm"] == 0.0) and np.all(out["E_sync_J"] == 0.0)


def test_gear_pull_out_is_refused_while_the_shaft_is_loaded_then_done_when_unloaded():
    p = make_plant_params()
    i2 = ratio(p, 2)
    n_dis = int(round(p["t_disengage_s"] / p["dt_s"]))
    # locked in 2nd at 100 N m, neutral requested from t = 0; torque off and clutch open at 0.2 s
    y0, out, _ = simulate(
        p, (2, 300.0, 300.0, 300.0 / i2, 9.0, 100.0), 500,
        T_e=lambda t: 100.0 if t < 0.2 else 0.0,
        x_c=lambda t: 9.0 if t < 0.2 else 0.0,
        gear=0,
    )
    refused = (out["status"] & ST_DISENGAGE_REFUSED) > 0
    k_out = int(np.argmax(out["gear"] == 0))
    assert k_out > 200
    # the shift fork needs t_disengage before it tries; no refusal before that
    assert not refused[: n_dis - 1].any()
    assert refused[n_dis - 1: k_out].all()
    # the decision uses the shaft torque at the start of the tick (end of the previous one),
    # referred to the clutch shaft, against T_disengage_max
    T_sh_c = np.abs(out["T_shaft_nm"]) / i2
    assert np.all(T_sh_c[n_dis - 2: k_out - 1] >= p["T_disengage_max_nm"])
    assert T_sh_c[k_out - 1] < p["T_disengage_max_nm"]
    assert np.all(out["gear"][k_out:] == 0) and not refused[k_out:].any()
    # the spring's energy is released as an event at the pull-out, and the books still close
    th = out["twist_rad"][k_out - 1]
    assert math.isclose(out["E_event_J"][k_out] - out["E_event_J"][k_out - 1], 0.5 * p["k_tw"] * th * th, rel_tol=1e-12)
    assert np.max(np.abs(energy_residual_j(y0, out))) <= 1e-8 * energy_throughput_j(y0, out)


def test_engine_stall_is_detected_latched_and_cuts_the_torque():
    # Almost stopped in 2nd (clutch shaft at 26 rad/s), engine at 100 rad/s with little torque,
    # clutch slammed shut: the clutch drags the engine under w_e_stall.
    p = make_plant_params()
    i2 = ratio(p, 2)
    y0, out, _ = simulate(p, (2, 100.0, 3.0 * i2, 3.0, 9.0, 10.0), 400, T_e=10.0, x_c=9.0)
    k = first_tick_with(out, ST_STALLED)
    assert k is not None and k > 0
    w_e = out["w_e_rad_s"]
    # checked at the start of each tick (the end of the previous one)
    assert w_e[k - 1] < p["w_e_stall_rad_s"] and np.all(w_e[: k - 1] >= p["w_e_stall_rad_s"])
    assert np.all(out["stalled"][k:] == 1) and np.all(out["status"][k:] & ST_STALLED)
    assert np.all(out["T_e_nm"][k:] == 0.0) and np.all(out["T_e_nm"][:k] == 10.0)
    assert np.all(w_e >= 0.0)
    # a reset clears the latch
    dw, u, y = new_plant_records()
    assert plant_reset(p, dw, y, 2, 100.0, 100.0, 100.0 / i2, 9.0, 10.0) & ST_STALLED == 0


@pytest.mark.parametrize("clutch", ["closed", "slipping"])
def test_engine_speed_never_goes_negative_when_the_car_rolls_back(clutch):
    # 20 % grade, 1st gear, no engine torque: the car rolls back and the clutch (locked, or
    # slipping at 30 N m, half the grade torque at the clutch) drags the engine down to zero.
    p = make_plant_params(overrides={"grade_pct": 20.0})
    i1 = ratio(p, 1)
    x = 9.0 if clutch == "closed" else position_for_capacity_mm(p, 30.0)
    y0, out, _ = simulate(p, (1, 45.0, 45.0, 45.0 / i1, x, 0.0), 2000, T_e=0.0, x_c=x)
    assert out["w_e_rad_s"].min() >= 0.0
    assert out["w_e_rad_s"][-1] == 0.0          # stopped, not creeping backwards
    assert out["stalled"][-1] == 1
    if clutch == "slipping":
        assert out["w_c_rad_s"][-1] < 0.0       # the car rolls back through the slipping clutch
        np.testing.assert_allclose(out["T_c_nm"][-100:], 30.0, rtol=1e-12)  # forward drag = capacity
    else:
        # the stopped engine holds the car through the locked clutch: the clutch carries the
        # shaft torque (reported as the holding torque T_e - J_e dw/dt of the locked pair, which
        # differs from it by the share J_c / (J_e + J_c) = 2 %)
        assert np.all(out["locked"][-100:] == 1) and np.all(out["w_c_rad_s"][-100:] == 0.0)
        T_sh_c = out["T_shaft_nm"][-1] / i1
        assert math.isclose(out["T_c_nm"][-1], T_sh_c * p["J_e"] / (p["J_e"] + p["J_c"]), rel_tol=1e-12)
    assert np.max(np.abs(energy_residual_j(y0, out))) <= 1e-8 * energy_throughput_j(y0, out)


def test_invalid_commands_are_reported_and_the_last_good_ones_held():
    p = make_plant_params()
    i2 = ratio(p, 2)
    dw, u, y = new_plant_records()
    plant_reset(p, dw, y, 2, 300.0, 300.0, 300.0 / i2, 9.0, 50.0)
    u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = 70.0, 9.0, 0.0, 2
    assert plant_step(p, dw, u, y) & ST_BAD_INPUT == 0
    assert y["T_e_nm"] == 70.0
    u["T_e_ref_nm"] = math.nan
    assert plant_step(p, dw, u, y) & ST_BAD_INPUT
    assert y["T_e_nm"] == 70.0
    u["T_e_ref_nm"], u["gear_cmd"] = 60.0, 9
    assert plant_step(p, dw, u, y) & ST_BAD_INPUT
    assert y["gear"] == 2 and y["T_e_nm"] == 60.0  # the good field is taken, the bad one held
    # out-of-range but finite requests are saturated to the physical limits, not refused
    u["T_e_ref_nm"], u["gear_cmd"] = 1e6, 2
    assert plant_step(p, dw, u, y) & ST_BAD_INPUT == 0
    assert y["T_e_nm"] == p["T_e_max_nm"]


def test_sensors_are_quantised_at_their_resolution_and_noise_has_the_set_deviation():
    # Neutral, clutch locked, no torque: constant true speeds; 2000 samples.
    for noise in (0.0, 0.3):
        p = make_plant_params(overrides={"noise_w_rad_s": noise, "noise_x_mm": noise / 10,
                                         "T_e_est_gain": 0.9, "T_e_est_offset_nm": 2.0})
        y0, out, _ = simulate(p, (0, 200.0, 200.0, 20.0, 9.0, 0.0), 2000, T_e=0.0, x_c=9.0, gear=0)
        for meas, truth, res, sigma in (
            ("w_e_meas_rad_s", "w_e_rad_s", p["res_w_e_rad_s"], noise),
            ("w_c_meas_rad_s", "w_c_rad_s", p["res_w_c_rad_s"], noise),
            ("w_w_meas_rad_s", "w_w_rad_s", p["res_w_w_rad_s"], noise),
            ("x_c_meas_mm", "x_c_mm", p["res_x_c_mm"], noise / 10),
        ):
            m = out[meas]
            # on the grid of the CAN signal (to round-off of the multiplication)
            np.testing.assert_allclose(m / res, np.round(m / res), atol=1e-6)
            e = m - out[truth]
            if sigma == 0.0:
                assert np.all(np.abs(e) <= 0.5 * res * (1 + 1e-9))
            else:
                # std of a 2000-sample estimate: relative error ~ 1/sqrt(2N) = 1.6 %; allow 5 sigma
                expected = math.sqrt(sigma ** 2 + res ** 2 / 12)
                assert abs(np.std(e) - expected) <= 0.08 * expected, meas
                assert abs(np.mean(e)) <= 5 * expected / math.sqrt(len(e))
        # the ECU's torque estimate: gain * actual + offset, quantised
        T_est = 0.9 * out["T_e_nm"] + 2.0
        assert np.all(np.abs(out["T_e_est_nm"] - T_est) <= 0.5 * p["res_T_e_nm"] * (1 + 1e-9))
        assert np.all(out["gear_meas"] == out["gear"])


def test_the_noise_generator_is_park_miller_exactly():
    # the division-free reduction against Python's exact integers: the first states from a seed,
    # the corners of the state space and a spread of states in between
    from plant.sensors import park_miller_next

    M = 2 ** 31 - 1
    states = [1, 2, 48271, M - 2, M - 1, 2 ** 30, 2 ** 30 + 1, 44488, 44489, 3399, 16807]
    states += [int(s) for s in np.random.default_rng(7).integers(1, M, 2000)]
    x = 12345
    for _ in range(1000):
        states.append(x)
        x = 48271 * x % M
    for s in states:
        assert park_miller_next(s) == 48271 * s % M, s
    # the minimal standard's check value (Park & Miller 1993, with a = 48271): x_10000 from x_0 = 1
    x = 1
    for _ in range(10000):
        x = park_miller_next(x)
    assert x == 399268537
