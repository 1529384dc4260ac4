"""The flexible driveline, eqs. (1)-(4): torsional resonance per gear against the linearised
model, trajectories against scipy's solve_ivp of independently written equations, long-run
boundedness in every gear and configuration, and the RK4 substep stability limit."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant.params import N_GEARS, PLANT
from plant.plant import make_plant_params, plant_init
from tests.plant.test_plant_support import (
    ST_ENGAGE_BLOCKED,
    ST_GEAR_ENGAGED,
    energy_residual_j,
    energy_throughput_j,
    first_tick_with,
    make_rhs,
    position_for_capacity_mm,
    ratio,
    road_load_nm,
    simulate,
    state_of,
    times,
)

GEARS = list(range(1, N_GEARS + 1))


# ------------------------------------------------------------------------------ resonance

def linearised_locked_matrix(p, gear, w_w0):
    """A of dz/dt = A z for z = [w_c (= w_e), w_w, twist] about cruise at w_w0: engine+clutch
    inertia, halfshaft spring-damper, vehicle inertia, load slope dT_L/dw_w."""
    i = ratio(p, gear)
    J_ec = p["J_e"] + p["J_c"]
    J_w, k, b = p["J_w"], p["k_tw"], p["beta_tw"]
    h = 1e-4
    dTL = (road_load_nm(p, w_w0 + h) - road_load_nm(p, w_w0 - h)) / (2 * h)
    return np.array([
        [-b / (i * i * J_ec), b / (i * J_ec), -k / (i * J_ec)],
        [b / (i * J_w), -(b + dTL) / J_w, k / J_w],
        [1.0 / i, -1.0, 0.0],
    ])


def torque_step_twist(p, gear, w_e0=150.0, dT=30.0, n=1000):
    """Cruise in `gear` at w_e0 in exact equilibrium (engine torque = road load / ratio), then a
    step of dT in engine torque: returns (twist samples from t = 0 every tick, w_w0, out)."""
    i = ratio(p, gear)
    w_w0 = w_e0 / i
    T_ss = road_load_nm(p, w_w0) / i
    y0, out, _ = simulate(p, (gear, w_e0, w_e0, w_w0, 9.0, T_ss), n, T_e=T_ss + dT, x_c=9.0)
    assert np.all(out["locked"] == 1)  # it is the engaged model that oscillates
    return np.r_[y0["twist_rad"], out["twist_rad"]], w_w0, out


def prony_poles(x, order, dt):
    """Continuous-time poles of a sum of `order` exponentials fitted to samples x (linear
    prediction x[n] = sum a_j x[n-j], least squares; roots z -> s = ln z / dt)."""
    N = len(x)
    M = np.column_stack([x[order - 1 - j:N - 1 - j] for j in range(order)])
    a = np.linalg.lstsq(M, x[order:], rcond=None)[0]
    z = np.roots(np.r_[1.0, -a]).astype(complex)
    return np.log(z) / dt


@pytest.mark.parametrize("gear", GEARS)
def test_engaged_torsional_modes_per_gear_match_the_linearised_model(gear):
    p = make_plant_params()
    th, w_w0, _ = torque_step_twist(p, gear)
    lam = np.linalg.eigvals(linearised_locked_matrix(p, gear, w_w0))
    fast = lam[np.argsort(np.abs(lam))[1:]]  # the driveline pair (the third is the slow speed mode)
    # After the step the twist increments are a sum of three exponentials: the driveline pair
    # and the slow speed mode. Fit three, keep the two fastest.
    s = prony_poles(np.diff(th), 3, p["dt_s"])
    s_fast = s[np.argsort(np.abs(s))[1:]]
    # RK4 at 0.1 ms has phase/amplitude error ~ (h |s|)^4 / 120 < 1e-12 here; the load's
    # nonlinearity over the run (speed rises ~1 %) shifts the fitted poles by ~1e-7.
    # 1e-5 relative catches any error in inertia, ratio or halfshaft of 1e-4 or more.
    np.testing.assert_allclose(np.sort_complex(s_fast), np.sort_complex(fast), rtol=1e-5)


def test_first_gear_resonance_is_about_2_5_hz_as_the_paper_says_a_few_hertz():
    p = make_plant_params()
    i1 = ratio(p, 1)
    # two-inertia spring: f = sqrt(k (1/(J_ec i^2) + 1/J_w)) / 2 pi  (undamped natural frequency)
    f_two_mass = math.sqrt(p["k_tw"] * (1.0 / ((p["J_e"] + p["J_c"]) * i1 * i1) + 1.0 / p["J_w"])) / (2 * math.pi)
    lam = np.linalg.eigvals(linearised_locked_matrix(p, 1, 150.0 / i1))
    pair = lam[np.abs(lam.imag) > 0]
    f_n = math.sqrt(abs(pair[0] * pair[1])) / (2 * math.pi)
    # the load slope (~1 N m s/rad against k = 6200 N m/rad) moves it by < 1e-3
    assert math.isclose(f_n, f_two_mass, rel_tol=1e-3)
    assert 2.4 < f_n < 2.6  # "a few hertz" (Section II-A); 2.53 Hz with the paper's numbers


@pytest.mark.parametrize("gear", GEARS)
def test_twist_rate_zero_crossings_give_the_damped_frequency_in_every_gear(gear):
    # The plain measurement. With drag off the load is constant, so after the step the car
    # accelerates uniformly at a constant equilibrium twist and d(twist)/dt is a pure damped
    # sinusoid: its zero crossings are exactly pi / omega_d apart. 5th gear is overdamped with
    # the paper's numbers (zeta ~ 1.2): no oscillation at all, at most one crossing.
    p = make_plant_params(overrides={"cd_a_m2": 0.0})
    th, w_w0, _ = torque_step_twist(p, gear)
    lam = np.linalg.eigvals(linearised_locked_matrix(p, gear, w_w0))
    omega_d = np.abs(lam.imag).max()
    rate = np.diff(th)
    idx = np.nonzero(np.sign(rate[1:]) != np.sign(rate[:-1]))[0]
    if omega_d == 0.0:
        assert gear == 5 and len(idx) <= 1
        return
    # crossing times by linear interpolation between ticks; its error for e^(sigma t) sin(omega t)
    # is ~ dt^2 |sigma| / 4 (< 1e-5 s against half periods of 0.15-0.21 s): 1e-4 relative
    t = (idx + rate[idx] / (rate[idx] - rate[idx + 1])) * p["dt_s"]
    halves = np.diff(t[:3])  # the first two half periods (4th gear decays to round-off after that)
    assert len(halves) == 2
    np.testing.assert_allclose(halves, math.pi / omega_d, rtol=1e-4)


# -------------------------------------------------------------------- scipy reference solutions

def compare_with_solve_ivp(p, y0, out, rhs, t_check, rtol_speed, atol_twist):
    t_end = times(p, out)
    sol = solve_ivp(rhs, (0.0, t_check[-1]), state_of(y0), method="Radau", t_eval=t_check,
                    rtol=1e-12, atol=1e-12, dense_output=False)
    assert sol.success
    idx = [int(round(t / p["dt_s"])) - 1 for t in t_check]
    assert np.allclose(t_end[idx], t_check)
    for j, name in enumerate(("w_e_rad_s", "w_c_rad_s", "w_w_rad_s")):
        np.testing.assert_allclose(out[name][idx], sol.y[j], rtol=rtol_speed, err_msg=name)
    np.testing.assert_allclose(out["twist_rad"][idx], sol.y[3], rtol=0, atol=atol_twist)
    np.testing.assert_allclose(out["x_c_mm"][idx], sol.y[4], rtol=1e-10)
    return sol


# The plant's RK4 at h = 0.1 ms against Radau at rtol 1e-12: the plant's global error is
# ~ h^4 times fifth derivatives, measured 1e-14 .. 6e-12 relative on these segments. 1e-9 on
# the speeds and 1e-9 of the twist's scale leave a margin of ~100 and catch any wrong term: a
# 1 % error in J_c alone shows up at 8e-6 in w_c, 6e-5 in the twist.
RTOL_SPEED = 1e-9


def test_slipping_clutch_in_2nd_with_moving_bearing_and_engine_lag_matches_solve_ivp():
    p = make_plant_params(overrides={"grade_pct": 5.0, "tau_e_s": 0.05})
    i2 = ratio(p, 2)
    init = (2, 350.0, 200.0, 200.0 / i2, 4.5, 80.0)
    x_ref, T_e = 5.0, 120.0
    y0, out, _ = simulate(p, init, 500, T_e=T_e, x_c=x_ref)
    assert np.all(out["locked"] == 0) and np.all(out["w_e_rad_s"] > out["w_c_rad_s"])
    assert np.all(out["x_c_mm"] > p["x_kiss_mm"] + p["x_toe_mm"])  # smooth: linear part only
    rhs = make_rhs(p, gear=2, locked=False, slip_dir=1, T_e_cmd=T_e, x_ref=x_ref)
    compare_with_solve_ivp(p, y0, out, rhs, [0.01, 0.05, 0.1, 0.2, 0.35, 0.5], RTOL_SPEED,
                           1e-9 * np.abs(out["twist_rad"]).max())


@pytest.mark.parametrize("gear", [1, 4])
def test_locked_in_gear_after_a_torque_step_through_the_engine_lag_matches_solve_ivp(gear):
    p = make_plant_params(overrides={"tau_e_s": 0.03})
    i = ratio(p, gear)
    init = (gear, 250.0, 250.0, 250.0 / i, 9.0, 40.0)
    y0, out, _ = simulate(p, init, 1000, T_e=150.0, x_c=9.0)
    assert np.all(out["locked"] == 1)
    rhs = make_rhs(p, gear=gear, locked=True, slip_dir=1, T_e_cmd=150.0, x_ref=9.0)
    compare_with_solve_ivp(p, y0, out, rhs, [0.02, 0.1, 0.25, 0.5, 0.75, 1.0], RTOL_SPEED,
                           1e-9 * np.abs(out["twist_rad"]).max())


def test_neutral_with_slipping_clutch_and_synchronizer_toward_3rd_matches_solve_ivp():
    # Neutral, 3rd requested: the synchronizer pulls the clutch shaft down toward 3rd's speed
    # (and pushes the car), the clutch in its toe drags it up toward the engine; the car coasts.
    p = make_plant_params(overrides={"grade_pct": -3.0})
    i3 = ratio(p, 3)
    w_w = 150.0 / i3
    x = p["x_kiss_mm"] + 0.4  # in the quadratic toe
    init = (0, 300.0, 250.0, w_w, x, 30.0)
    y0, out, _ = simulate(p, init, 200, T_e=30.0, x_c=x, T_s=10.0, gear=3)
    assert first_tick_with(out, ST_GEAR_ENGAGED) is None  # still synchronizing at 0.2 s
    assert np.all(out["gear"] == 0) and np.all(out["locked"] == 0)
    assert np.all(np.abs(out["T_s_nm"] + 10.0) == 0.0)  # pulling the shaft down all along
    rhs = make_rhs(p, gear=0, locked=False, slip_dir=1, T_e_cmd=30.0, x_ref=x, T_s_cmd=10.0, gear_target=3)
    compare_with_solve_ivp(p, y0, out, rhs, [0.005, 0.02, 0.05, 0.1, 0.15, 0.2], RTOL_SPEED, 1e-15)


# --------------------------------------------------------------------- long-run boundedness

def bounded_run(p, gear, config):
    """10 s of constant inputs in `config`: 'locked' (in gear, clutch closed, half torque),
    'slipping' (in gear, clutch carrying 30 N m, engine at full torque up to the rev limiter),
    'neutral' (gear `gear` requested but no synchronizer: engagement blocked, clutch closed)."""
    i = ratio(p, gear)
    n = 10000
    if config == "locked":
        # reset coasting (T_e = 0), then a 112 N m torque step: the step excites the resonance
        init = (gear, 200.0, 200.0, 200.0 / i, 9.0, 0.0)
        return simulate(p, init, n, T_e=112.0, x_c=9.0)
    if config == "slipping":
        x = position_for_capacity_mm(p, 30.0)
        init = (gear, 300.0, 50.0, 50.0 / i, x, 150.0)
        return simulate(p, init, n, T_e=150.0, x_c=x)
    init = (0, 200.0, 200.0, 100.0 / i, 9.0, 20.0)
    return simulate(p, init, n, T_e=20.0, x_c=9.0, gear=gear)


@pytest.mark.parametrize("config", ["locked", "slipping", "neutral"])
@pytest.mark.parametrize("gear", GEARS)
def test_long_runs_with_constant_inputs_stay_bounded_in_every_gear(gear, config):
    p = make_plant_params()
    y0, out, _ = bounded_run(p, gear, config)
    fields = ("w_e_rad_s", "w_c_rad_s", "w_w_rad_s", "twist_rad", "T_c_nm", "E_kin_J")
    for name in fields:
        assert np.all(np.isfinite(out[name])), name
    # the configuration held for the whole run
    if config == "locked":
        assert np.all(out["locked"] == 1) and np.all(out["gear"] == gear)
    elif config == "slipping":
        assert np.all(out["locked"] == 0) and np.all(out["gear"] == gear)
        assert np.all(out["w_e_rad_s"] > out["w_c_rad_s"])
        np.testing.assert_allclose(out["T_c_nm"], 30.0, rtol=1e-12)
    else:
        assert np.all(out["gear"] == 0) and np.all(out["status"] & ST_ENGAGE_BLOCKED)
    # Physical bounds. The rev limiter cuts the torque at tick starts only and, locked in a low
    # gear, its chatter drives the driveline resonance, whose spring feeds energy back to the
    # engine: it overshoots the limit by ~1.5 % in 1st. 5 % is the loose "bounded" check; the
    # growth and energy checks below are the tight ones. The twist stays within what twice the
    # largest wheel torque winds up.
    w_lim = 1.05 * p["w_e_max_rad_s"]
    assert np.all(out["w_e_rad_s"] >= 0.0) and np.all(out["w_e_rad_s"] <= w_lim)
    T_max = p["T_e_max_nm"] * ratio(p, gear)
    assert np.all(np.abs(out["twist_rad"]) <= 2.0 * T_max / p["k_tw"])
    # No growth: the oscillation of the twist rate in the last second is no larger than the
    # largest of the seconds before (1.25 allows for the rev limiter's limit cycle, whose
    # amplitude wanders; an unstable integrator grows by orders of magnitude per second).
    second = int(round(1.0 / p["dt_s"]))
    rate = np.diff(np.r_[y0["twist_rad"], out["twist_rad"]]).reshape(-1, second)
    amplitude = np.ptp(rate, axis=1)
    assert amplitude[-1] <= 1.25 * amplitude[:-1].max() + 1e-12, amplitude
    # and the energy books still close after 10 s (an unstable integrator breaks them first)
    res = energy_residual_j(y0, out)
    assert np.max(np.abs(res)) <= 1e-8 * energy_throughput_j(y0, out)  # as test_plant_energy.BALANCE_RTOL


def slipping_5th_clutch_side_pole(p):
    """Fastest pole of the slipping driveline in 5th: the clutch shaft J_c on the halfshaft
    damper, about -beta/(i^2 J_c) (~ -5700 1/s). States [w_c, w_w, twist]."""
    i = ratio(p, 5)
    J_c, J_w, k, b = p["J_c"], p["J_w"], p["k_tw"], p["beta_tw"]
    A = np.array([
        [-b / (i * i * J_c), b / (i * J_c), -k / (i * J_c)],
        [b / (i * J_w), -b / J_w, k / J_w],
        [1.0 / i, -1.0, 0.0],
    ])
    lam = np.linalg.eigvals(A)
    return lam[np.argmax(np.abs(lam))]


def test_rk4_substeps_are_stable_exactly_where_h_lambda_is_inside_rk4s_stability_interval():
    # RK4 is stable on the negative real axis for h |lambda| < 2.785. The fastest pole, slipping
    # in 5th, is real (~ -5740 1/s): the limit is n_substeps > dt |lambda| / 2.785 = 2.06, so
    # 2 substeps (h = 0.5 ms) diverge and 3 are stable. The default 10 has a factor ~5 margin.
    p = make_plant_params()
    lam = slipping_5th_clutch_side_pole(p)
    assert abs(lam.imag) < 1e-9 and 5000.0 < -lam.real < 6500.0
    # |R(z)| = 1 on the negative axis where R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 = 1, i.e. at
    # the real root of 1 + z/2 + z^2/6 + z^3/24
    roots = np.roots([1 / 24, 1 / 6, 1 / 2, 1.0])
    RK4_REAL_LIMIT = -roots[np.abs(roots.imag) < 1e-12].real[0]  # 2.785
    n_min = p["dt_s"] * abs(lam.real) / RK4_REAL_LIMIT
    def run(n_sub):
        # make_plant_params refuses unstable substeps; build the record around that check
        q = PLANT.record({"n_substeps": n_sub, "integrator": 1})  # RK4 for every tick
        plant_init(q)
        x = position_for_capacity_mm(q, 30.0)
        i5 = ratio(q, 5)
        return simulate(q, (5, 400.0, 150.0, 150.0 / i5, x, 60.0), 500, T_e=60.0, x_c=x)[1]

    reference = run(10)["w_c_rad_s"]
    results = {}
    for n_sub in range(1, 6):
        w_c = run(n_sub)["w_c_rad_s"]
        # stable: within 1 rad/s of the 0.1 ms run (RK4 at <= 0.33 ms differs by < 1e-6 rad/s;
        # an unstable run ends hundreds of rad/s off, or NaN)
        results[n_sub] = bool(np.all(np.isfinite(w_c)) and np.max(np.abs(w_c - reference)) < 1.0)
    assert results == {n: n > n_min for n in range(1, 6)}, (results, n_min)
    # and make_plant_params draws the line at the same place
    for n_sub in range(1, 6):
        if n_sub > n_min:
            make_plant_params(overrides={"n_substeps": n_sub})
        else:
            with pytest.raises(ValueError, match="unstable"):
                make_plant_params(overrides={"n_substeps": n_sub})
    assert 10 > 4 * n_min  # the default keeps h |lambda| below 0.6
