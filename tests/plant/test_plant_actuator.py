"""The clutch actuator's electrohydraulic model, the paper's eqs. (8)-(11) in a PI position loop:
its trajectories against scipy's Radau of the same equations (written here from docs/plant.md),
the linearisation the parameter checks use against the jitted model, rest, end stops, and its
equivalence with the first-order model (step responses within a band, -3 dB bandwidths), and
the checks that refuse an unstable loop or states too stiff for the RK4 substeps, in one line."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from blocks.params import ParamError
from plant.actuator import N_EH, eh_deriv
from plant.params import PLANT, RK4_REAL_STABILITY, eh_jacobian, eh_poles, fastest_pole_1_s
from plant.plant import make_plant_params, new_plant_records, plant_reset
from tests.plant.test_plant_support import simulate

EH = {"actuator_model": 1}
FO_P = make_plant_params()
EH_P = make_plant_params(EH)


def orifice(dp, lam):
    return dp / (dp * dp + lam * lam) ** 0.25


def eh_rhs(p, x_ref):
    """Eqs. (8)-(11) in the position loop as docs/plant.md section 1 states them, for solve_ivp:
    z = [x_c (mm), I (A), y_v (m), y_v' (m/s), p_A (Pa), piston speed dz/dt (m/s), PI integral (A)]."""
    g = {n: float(p[n]) for n in PLANT.by_name if n.startswith("eh_") or n in ("tau_x_s", "x_full_mm")}
    pL, pT, lam = g["eh_p_line_pa"], g["eh_p_tank_pa"], g["eh_dp_laminar_pa"]
    A, d = g["eh_A_piston_m2"], g["eh_underlap_m"]
    K = g["eh_discharge_coeff"] * g["eh_port_width_m"] * math.sqrt(2.0 / g["eh_rho_oil_kg_m3"])
    c_ff = g["eh_discharge_coeff"] * g["eh_velocity_coeff"] * g["eh_port_width_m"] * math.cos(g["eh_jet_angle_rad"])
    # the PI, designed for tau_x: velocity gain at the nominal drop (p_L - p_T) / 2 on one edge
    dp_nom = 0.5 * (pL - pT)
    G = g["eh_k_force_n_a"] / (g["eh_k_spool_n_m"] + c_ff * dp_nom) * K * orifice(dp_nom, lam) / A * 1e3
    kp = 1.0 / (g["tau_x_s"] * G)
    ki = kp * g["eh_pi_zero_1_s"]
    i0 = g["eh_F_spool_preload_n"] / g["eh_k_force_n_a"]

    def f(t, s):
        x, i, y, vy, pA, vp, q = s
        err = x - x_ref
        i_req = i0 + kp * err + q
        sat = 0
        if i_req > g["eh_i_max_a"]:
            i_req, sat = g["eh_i_max_a"], 1
        elif i_req < 0.0:
            i_req, sat = 0.0, -1
        integrate = abs(err) < g["eh_i_zone_mm"] and not (sat > 0 and err > 0) and not (sat < 0 and err < 0)
        dLA, dAT = pL - pA, pA - pT
        F_oil = c_ff * y * (dLA if y > 0 else dAT)
        Q = K * (max(y + d, 0.0) * orifice(dLA, lam) - max(d - y, 0.0) * orifice(dAT, lam)) - g["eh_leak_m3_s_pa"] * dAT
        z = g["x_full_mm"] - x
        F_spring = g["eh_F_spring_0_n"] + g["eh_k_spring_n_mm"] * z + g["eh_k2_spring_n_mm2"] * z * z
        return [
            -1e3 * vp,
            (i_req - i) / g["eh_tau_i_s"],
            vy,
            (g["eh_k_force_n_a"] * i - F_oil - g["eh_b_spool_n_s_m"] * vy - g["eh_k_spool_n_m"] * y
             - g["eh_F_spool_preload_n"]) / g["eh_m_spool_kg"],
            g["eh_bulk_modulus_pa"] * (Q - A * vp) / (g["eh_V_min_m3"] + A * z * 1e-3),
            (A * pA - F_spring - g["eh_b_piston_n_s_m"] * vp) / g["eh_m_piston_kg"],
            ki * err if integrate else 0.0,
        ]

    return f


def at_rest(p, x_c):
    """The plant reset at rest at bearing position x_c, clutch open, neutral: its EH states."""
    dw, _, y = new_plant_records()
    plant_reset(p, dw, y, 0, 100.0, 0.0, 0.0, x_c, 0.0)
    return dw["e"].copy()


def step(p, x0, x1, n=400):
    """Bearing position (mm) from x0 under a step of the request to x1: t = 0, 1 ms, ..."""
    _, out, _ = simulate(p, (0, 100.0, 0.0, 0.0, x0, 0.0), n, T_e=0.0, x_c=x1)
    return np.r_[x0, out["x_c_mm"]], out


# --------------------------------------------------------------------- the model vs scipy

@pytest.mark.slow  # scipy's Radau on a stiff model: `make test-fast` leaves it out
@pytest.mark.parametrize("x0, x1", [(3.6, 4.6), (4.6, 3.6), (5.0, 5.5), (6.0, 7.0), (2.0, 1.5)])
def test_the_electrohydraulic_model_matches_radau_of_eqs_8_to_11(x0, x1):
    # steps that keep the piston and the spool off their stops (solve_ivp knows no stops)
    x, out = step(EH_P, x0, x1, 200)
    e = at_rest(EH_P, x0)
    s0 = [x0, *e]
    t = np.arange(1, 201) * EH_P["dt_s"]
    sol = solve_ivp(eh_rhs(EH_P, x1), (0.0, t[-1]), s0, method="Radau", t_eval=t, rtol=1e-11,
                    atol=[1e-12, 1e-12, 1e-15, 1e-12, 1e-4, 1e-12, 1e-12], max_step=2e-5)
    assert sol.success
    assert np.abs(out["i_valve_a"]).max() < EH_P["eh_i_max_a"]  # unsaturated: a smooth segment...
    # ... but with the kinks of the model inside RK4 stages (the spool crossing a metering edge,
    # the PI's integral zone, the Bernoulli force's switch at y = 0), where RK4 drops to low
    # order: measured 3e-6 .. 7e-6 mm and 2 .. 13 Pa (1e-5 of the pressure). 2e-5 mm is 2 % of
    # the position sensor's resolution; 50 Pa, 1e-4 A.
    np.testing.assert_allclose(x[1:], sol.y[0], rtol=0, atol=2e-5)
    np.testing.assert_allclose(out["p_A_pa"], sol.y[4], rtol=0, atol=50.0)
    np.testing.assert_allclose(out["i_valve_a"], sol.y[1], rtol=0, atol=1e-4)


def test_the_linearisation_the_checks_use_is_that_of_the_jitted_model():
    for x_c in (0.9, 4.5, 8.1):
        e = at_rest(EH_P, x_c)
        s0 = np.r_[x_c, e]
        J = eh_jacobian(EH_P, x_c)[0]

        def f(s, x_ref=x_c):
            de = np.zeros(N_EH)
            dx = eh_deriv(EH_P, x_ref, s[0], s[1:].copy(), de)
            return np.r_[dx, de]

        assert np.max(np.abs(f(s0))) < 1e-6 * np.max(np.abs(np.diag(J)))  # at rest
        # central differences, steps well inside the spool's underlap and the PI's zone
        h = np.array([1e-6, 1e-7, 1e-10, 1e-7, 1.0, 1e-7, 1e-7])
        J_fd = np.column_stack([(f(s0 + h[k] * np.eye(7)[k]) - f(s0 - h[k] * np.eye(7)[k])) / (2 * h[k]) for k in range(7)])
        scale = np.abs(J).max(axis=1, keepdims=True)
        np.testing.assert_allclose(J_fd / scale, J / scale, rtol=0, atol=1e-6)


def test_at_rest_the_actuator_holds_its_position_with_the_springs_pressure():
    for x_c in (0.0, 2.0, 4.5, 7.0, 9.0):
        x, out = step(EH_P, x_c, x_c, 1000)
        np.testing.assert_allclose(x, x_c, rtol=0, atol=1e-6)
        z = EH_P["x_full_mm"] - x_c
        F = EH_P["eh_F_spring_0_n"] + EH_P["eh_k_spring_n_mm"] * z + EH_P["eh_k2_spring_n_mm2"] * z * z
        np.testing.assert_allclose(out["p_A_pa"], F / EH_P["eh_A_piston_m2"], rtol=1e-6)


def test_the_piston_ends_on_its_stops_and_the_spool_on_its_own():
    for x0, x1 in ((4.0, 9.0), (5.0, 0.0), (9.0, 0.0), (0.0, 9.0)):
        x, out = step(EH_P, x0, x1, 300)
        assert np.all((x >= 0.0) & (x <= EH_P["x_full_mm"]))
        assert abs(x[-1] - x1) < 1e-3
        assert np.all(np.isfinite(out["p_A_pa"])) and np.all(out["p_A_pa"] < EH_P["eh_p_line_pa"] * 1.01)


# ------------------------------------------------------ equivalence with the first-order model

STEPS = [(9.0, 4.0), (9.0, 0.0), (0.0, 3.6), (0.0, 9.0), (3.6, 4.6), (4.6, 3.6), (2.0, 2.5), (6.0, 5.5),
         (4.0, 4.1), (8.0, 7.9)]


def t63(x, x0, x1, dt):
    return np.argmax(np.abs(x - x0) >= 0.632 * abs(x1 - x0)) * dt


@pytest.mark.parametrize("x0, x1", STEPS)
def test_a_closed_loop_step_stays_within_a_band_of_the_first_order_model(x0, x1):
    # The band (docs/plant.md section 1): within 13 % of the step's size all along, the
    # 63 % time within 20 %, the two within 15 um after 100 ms and the EH at its target within
    # 1 um at 0.4 s. Measured: 4-12 % of the step (the valve's ~2.5 ms of current loop and spool
    # lag, a delay the first-order model does not have; a rate-limited 9 mm stroke is ~0.9 mm
    # behind at worst), 63 % times -13 % .. +17 %, <= 12 um after 100 ms (the PI's integral zone
    # removing the last few um), <= 0.5 um at 0.4 s.
    x_fo, _ = step(FO_P, x0, x1)
    x_eh, _ = step(EH_P, x0, x1)
    dx = abs(x1 - x0)
    d = np.abs(x_eh - x_fo)
    assert d.max() <= 0.13 * dx + 2e-3, d.max() / dx
    dt = FO_P["dt_s"]
    assert abs(t63(x_eh, x0, x1, dt) / t63(x_fo, x0, x1, dt) - 1.0) <= 0.2
    assert d[100:].max() <= 0.015
    assert abs(x_eh[-1] - x1) <= 1e-3


def gain(p, f_hz, amp, x_mid):
    """|x_c / x_ref| at f_hz for a sinusoidal request of amplitude amp around x_mid (held per
    tick, as the TCU's command is), from a whole number of periods after the transient."""
    n = int(round(max(1.0, 8.0 / f_hz) / p["dt_s"]))
    t = np.arange(n) * p["dt_s"]
    _, out, _ = simulate(p, (0, 100.0, 0.0, 0.0, x_mid, 0.0), n, T_e=0.0, x_c=x_mid + amp * np.sin(2 * math.pi * f_hz * t))
    te = t + p["dt_s"]
    m = te > te[-1] - math.ceil(0.4 * f_hz) / f_hz + 1e-9
    z = 2.0 * np.mean((out["x_c_mm"][m] - x_mid) * np.exp(-2j * math.pi * f_hz * te[m]))
    return abs(z) / amp


def f_3db(p, amp, x_mid):
    return brentq(lambda f: gain(p, f, amp, x_mid) - 1.0 / math.sqrt(2.0), 5.0, 25.0, xtol=1e-3)


def test_the_minus_3_db_bandwidths_agree():
    # first order: 1 / (2 pi tau_x) = 10.61 Hz; simulated (with the 1 ms hold of the request) 10.59
    f_fo = f_3db(FO_P, 0.5, 4.5)
    assert math.isclose(f_fo, 1.0 / (2 * math.pi * FO_P["tau_x_s"]), rel_tol=0.01)
    # The EH loop's: measured 11.9 .. 12.6 Hz over amplitudes 0.2-1 mm and positions 2-7 mm,
    # +12 .. +19 %: the same ~2.5 ms of valve lag peaks its response a little before it rolls
    # off (a loop gain K with a delay T has its -3 dB point near K (1 + K T)). Within 20 %.
    for amp, x_mid in ((0.5, 4.5), (0.2, 4.5), (1.0, 4.5), (0.5, 2.0), (0.5, 7.0)):
        f_eh = f_3db(EH_P, amp, x_mid)
        assert 1.0 <= f_eh / f_fo <= 1.2, (amp, x_mid, f_eh, f_fo)


@pytest.mark.parametrize("tau_x", [0.01, 0.025, 0.04])
def test_the_position_loop_is_designed_for_tau_x_and_follows_it(tau_x):
    fo = make_plant_params({"tau_x_s": tau_x, "x_rate_max_mm_s": 5000.0})
    eh = make_plant_params({**EH, "tau_x_s": tau_x})
    x0, x1 = 4.0, 4.5  # small enough that the valve does not saturate
    a = t63(step(fo, x0, x1)[0], x0, x1, fo["dt_s"])
    b = t63(step(eh, x0, x1)[0], x0, x1, eh["dt_s"])
    assert abs(b / a - 1.0) <= 0.2, (a, b)


# ------------------------------------------------------------------- the parameter checks

def test_an_unstable_position_loop_is_refused_in_one_line_naming_what_to_change():
    # tau_x = 2 ms asks for a loop crossover near the valve's own 1000 1/s
    with pytest.raises(ParamError) as info:
        make_plant_params({**EH, "tau_x_s": 0.002}, where="my.toml: ")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("my.toml: plant.actuator electrohydraulic: its position loop is unstable")
    assert "tau_x_s = 0.002 s" in msg
    make_plant_params({**EH, "tau_x_s": 0.003})
    make_plant_params({"tau_x_s": 0.002})  # the first-order model has no such loop


def test_states_too_stiff_for_the_substeps_are_refused_naming_the_substeps_needed():
    # a 2 cm^3 chamber: the pressure with the valve wide open reaches 2.8e5 1/s
    over = {**EH, "eh_V_min_m3": 2e-6}
    lam, what = fastest_pole_1_s(PLANT.record(over))
    assert what.startswith("electrohydraulic chamber pressure")
    n_min = int(math.floor(1e-3 * lam / RK4_REAL_STABILITY)) + 1
    with pytest.raises(ParamError) as info:
        make_plant_params(over, where="my.toml: ")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("my.toml: plant.n_substeps = 10") and msg.endswith(f"(n_substeps >= {n_min})")
    p = make_plant_params({**over, "n_substeps": n_min})
    x, out = step(p, 9.0, 2.0, 200)
    assert np.all(np.isfinite(out["p_A_pa"])) and abs(x[-1] - 2.0) < 2e-3
    # the defaults keep h |lambda| at 1.7 of RK4's 2.785
    lam0, _ = fastest_pole_1_s(PLANT.record(EH))
    assert 1.5 < 1e-4 * lam0 < 2.0


def test_substeps_just_inside_the_limit_integrate_the_stiffest_state_stably():
    # the pressure bound at h |lambda| = 2.6: steps to the stops and back stay bounded
    base = fastest_pole_1_s(PLANT.record(EH))[0]
    V = EH_P["eh_V_min_m3"] * (1e-4 * base) / 2.6
    p = make_plant_params({**EH, "eh_V_min_m3": V})
    for x0, x1 in ((9.0, 0.0), (0.0, 9.0), (4.0, 4.3)):
        x, out = step(p, x0, x1, 300)
        assert np.all(np.isfinite(out["p_A_pa"])) and np.all(np.abs(out["p_A_pa"]) < 2 * p["eh_p_line_pa"])
        assert abs(x[-1] - x1) < 2e-3


@pytest.mark.parametrize("over, reason", [
    ({"eh_p_line_pa": 2.0e6}, "the diaphragm spring needs 21.2 bar on the piston at a stroke of 6 mm, not below the line pressure eh_p_line_pa = 20 bar"),
    ({"eh_F_spring_0_n": 0.0, "eh_k_spring_n_mm": -10.0, "eh_k2_spring_n_mm2": 0.0}, "not above the tank pressure"),
    ({"eh_i_max_a": 0.5}, "plant.eh_i_max_a = 0.5 A: the valve needs 1.001 A to hold the bearing at rest at 0.9 mm"),
])
def test_spring_and_current_ranges_the_valve_cannot_hold_are_refused(over, reason):
    with pytest.raises(ParamError) as info:
        make_plant_params({**EH, **over})
    assert reason in str(info.value) and "\n" not in str(info.value)
    make_plant_params(over)  # the first-order model does not use them


EH_PARAMS = [p for p in PLANT.params if p.name.startswith("eh_")]


@pytest.mark.parametrize("par", EH_PARAMS, ids=[p.name for p in EH_PARAMS])
def test_every_eh_parameter_at_its_range_limits_is_accepted_or_refused_by_a_cross_check_in_one_line(par):
    for bound in (par.lo, par.hi):
        try:
            p = make_plant_params({**EH, par.name: bound})
        except ParamError as e:
            msg = str(e)
            assert "\n" not in msg and msg.startswith("plant.")
            assert any(w in msg for w in ("unstable", "diaphragm spring", "eh_i_max_a", "n_substeps"))
            continue
        # accepted: a step is integrated to a finite, bounded result
        x, _ = step(p, 6.0, 4.0, 100)
        assert np.all(np.isfinite(x)) and np.all((x >= 0.0) & (x <= p["x_full_mm"]))


def test_the_eh_analysis_is_vectorised_over_variants():
    recs = np.repeat(PLANT.record(EH).base, 3)
    recs["tau_x_s"] = [0.01, 0.015, 0.03]
    lam = eh_poles(recs)["closed loop"]
    assert lam.shape == (3, 3, 7) and np.all(lam.real < 0.0)
    one = eh_poles(PLANT.record({**EH, "tau_x_s": 0.03}))["closed loop"][0]
    np.testing.assert_allclose(np.sort_complex(lam[2].ravel()), np.sort_complex(one.ravel()), rtol=1e-12)
