"""The exact locked tick (plant parameter integrator = 0, plant.exact) against RK4 (integrator
= 1), the oracle it replaces: the same trajectories, events and energy books, in every gear,
with the engine's lag paths, a moving bearing, a grade; and where it does not apply (slipping,
neutral, near a breakaway, the realistic models) RK4 runs, unchanged."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant.exact import expm_into
from plant.params import N_GEARS
from plant.plant import make_plant_params
from tests.plant.test_plant_support import (
    ST_CLUTCH_LOCKED,
    ST_CLUTCH_UNLOCKED,
    ST_GEAR_ENGAGED,
    energy_residual_j,
    energy_throughput_j,
    first_tick_with,
    make_rhs,
    position_for_capacity_mm,
    ratio,
    simulate,
    state_of,
)

ENERGIES = ("E_engine_J", "E_clutch_J", "E_sync_J", "E_damp_J", "E_load_J", "E_event_J", "E_kin_J")


def both(over, init, n, **cmds):
    """The same run with the exact locked tick and with RK4 throughout."""
    runs = []
    for integrator in (0, 1):
        p = make_plant_params(overrides={**over, "integrator": integrator})
        runs.append(simulate(p, init, n, **cmds))
    return runs


def assert_same_run(a, b, rtol_speed=1e-9, atol_x_mm=1e-9, rtol_energy=1e-9):
    (y0a, oa, _), (y0b, ob, _) = a, b
    np.testing.assert_allclose(oa["x_c_mm"], ob["x_c_mm"], rtol=0, atol=atol_x_mm)
    for name in ("w_e_rad_s", "w_c_rad_s", "w_w_rad_s"):
        np.testing.assert_allclose(oa[name], ob[name], rtol=rtol_speed, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(oa["twist_rad"], ob["twist_rad"], rtol=0, atol=rtol_speed * np.abs(ob["twist_rad"]).max() + 1e-15)
    for name in ("locked", "gear", "status"):
        np.testing.assert_array_equal(oa[name], ob[name], err_msg=name)
    scale = energy_throughput_j(y0b, ob)
    for name in ENERGIES:
        np.testing.assert_allclose(oa[name], ob[name], rtol=0, atol=rtol_energy * scale, err_msg=name)
    # the books close with either integrator (docs/plant.md section 6: 1e-8 of the flows)
    for y0, out in ((y0a, oa), (y0b, ob)):
        assert np.all(np.abs(energy_residual_j(y0, out)) <= 1e-8 * energy_throughput_j(y0, out))


def test_the_matrix_exponential_matches_the_eigendecomposition():
    rng = np.random.default_rng(1)
    for n in (3, 6, 9):
        A = rng.normal(size=(n, n)) * rng.choice([0.1, 3.0, 60.0])
        out = np.zeros((n, n))
        expm_into(A, n, out)
        lam, V = np.linalg.eig(A)
        ref = (V @ np.diag(np.exp(lam)) @ np.linalg.inv(V)).real
        np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_the_unlocked_ticks_matrices_are_the_integrals_of_their_torques():
    # plant.exact_slip's matrices against their definition, by quadrature: s(h) = Phi s(0) +
    # int_0^h exp(A (h - u)) b f(u) du for a unit torque f in (1, t, t^2, E1, E2) on the clutch
    # shaft (b = e_wc / J_c) and (1, t, t^2) on the car (b = e_ww / J_v); A written here from the
    # equations of the module's docstring, per gear (0 = neutral: no halfshaft) and step length;
    # the integrands are smooth over a tick: 24-point Gauss-Legendre is exact to rounding
    from scipy.linalg import expm

    from plant.exact_slip import N_STEPS, step_length_s

    p = make_plant_params({})
    r1 = p["inv_tau_x"]
    clutch_basis = (lambda u: 1.0 + 0 * u, lambda u: u, lambda u: u * u, lambda u: np.exp(-r1 * u),
                    lambda u: np.exp(-2 * r1 * u))
    nodes, weights = np.polynomial.legendre.leggauss(24)
    for g in range(N_GEARS + 1):
        A = np.zeros((5, 5))  # w_c, w_w, theta, and the angles phi_c, phi_w
        A[3, 0] = A[4, 1] = 1.0
        if g > 0:
            i, k, b = ratio(p, g), p["k_tw"], p["beta_tw"]
            # T_sh = k theta + b (w_c / i - w_w): J_c dw_c = -T_sh / i, J_v dw_w = T_sh
            A[0] = np.array([-b / i, b, -k, 0, 0]) / (i * p["J_c"])
            A[1] = np.array([b / i, -b, k, 0, 0]) / p["J_v"]
            A[2, :2] = 1.0 / i, -1.0
        for step in range(N_STEPS):
            h = step_length_s(p, step)
            np.testing.assert_allclose(p["xs_phi"][g, step], expm(A * h)[:, :3], rtol=1e-12, atol=1e-14)
            u = 0.5 * h * (nodes + 1.0)
            kernels = np.array([expm(A * (h - ui)) for ui in u])  # (node, 5, 5)
            for row, inv_j, basis, got in ((0, 1 / p["J_c"], clutch_basis, p["xs_gc"][g, step]),
                                           (1, 1 / p["J_v"], clutch_basis[:3], p["xs_gw"][g, step])):
                for j, f in enumerate(basis):
                    ref = 0.5 * h * np.einsum("n,na,n->a", weights, kernels[:, :, row] * inv_j, f(u))
                    np.testing.assert_allclose(got[j], ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max(),
                                               err_msg=f"gear {g} step {step} row {row} basis {j}")


@pytest.mark.parametrize("gear", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("engine", ["ideal", "lag", "rise-and-cut"])
def test_locked_in_every_gear_the_exact_tick_is_the_rk4_trajectory(gear, engine):
    over = {"grade_pct": 4.0, **{"ideal": {}, "lag": {"tau_e_s": 0.03},
                                 "rise-and-cut": {"tau_e_s": 0.1, "tau_e_cut_s": 0.003}}[engine]}
    p = make_plant_params(overrides=over)
    i = ratio(p, gear)
    init = (gear, 260.0, 260.0, 260.0 / i, 9.0, 60.0)
    # torque steps up and down (both lag paths) and the bearing moving within the locked range
    T_e = lambda t: 60.0 if t < 0.1 else (150.0 if t < 0.4 else (20.0 if t < 0.6 else 110.0))
    x_c = lambda t: 9.0 if t < 0.3 else 7.5
    a, b = both(over, init, 800, T_e=T_e, x_c=x_c)
    assert np.all(a[1]["locked"] == 1)
    assert_same_run(a, b)
    assert not a[2]["k4"].any() and b[2]["k4"].any()  # the exact tick ran (no RK4 stage), RK4 ran there


def test_a_breakaway_happens_at_the_same_tick_as_with_rk4():
    # locked in 2nd under 120 N m, the bearing opening: the capacity falls under the holding
    # torque; the exact tick hands the ticks near it to RK4, which finds the same substep
    over = {"tau_e_s": 0.02}
    p = make_plant_params(overrides=over)
    i2 = ratio(p, 2)
    x_break = position_for_capacity_mm(p, 60.0)
    init = (2, 300.0, 300.0, 300.0 / i2, 9.0, 120.0)
    a, b = both(over, init, 300, T_e=120.0, x_c=lambda t: 9.0 if t < 0.05 else x_break - 0.5)
    k = first_tick_with(b[1], ST_CLUTCH_UNLOCKED)
    assert k is not None and first_tick_with(a[1], ST_CLUTCH_UNLOCKED) == k
    # the bearing reaches the end of its rate limit while locked: the exact tick follows the
    # model exactly there, RK4 steps over the kink with an error of its own (measured 7e-7 mm,
    # below), which the capacity then carries into the slipping clutch (2e-5 N m, 4e-6 rad/s)
    assert_same_run(a, b, rtol_speed=1e-7, atol_x_mm=2e-6, rtol_energy=1e-7)
    t = (np.arange(300) + 1) * p["dt_s"]
    x_exact = first_order_bearing(p, 9.0, lambda tt: 9.0 if tt < 0.05 - 1e-12 else x_break - 0.5, t)
    # exact in the exact ticks; RK4's own error of the exponential in the ticks near the
    # breakaway and after it (~1e-12), none of the kink's
    np.testing.assert_allclose(a[1]["x_c_mm"], x_exact, rtol=0, atol=1e-10)
    assert 1e-8 < np.abs(b[1]["x_c_mm"] - x_exact).max() < 2e-6


def first_order_bearing(p, x0, x_ref_of, t_end):
    """The first-order bearing model's exact solution at the tick ends `t_end` (written from
    docs/plant.md: dx/dt = sat((x_ref - x) / tau_x, +-rate), x_ref held over each tick)."""
    tau, rate = p["tau_x_s"], p["x_rate_max_mm_s"]
    x, out, t0 = x0, [], 0.0
    for t1 in t_end:
        ref, h = x_ref_of(t0), t1 - t0
        e = ref - x
        if abs(e) > rate * tau:
            t_r = (abs(e) - rate * tau) / rate  # time at the rate limit
            if t_r >= h:
                x += np.sign(e) * rate * h
            else:
                x = ref - np.sign(e) * rate * tau * np.exp(-(h - t_r) / tau)
        else:
            x = ref - e * np.exp(-h / tau)
        out.append(x)
        t0 = t1
    return np.array(out)


def exact_share(run):
    """The share of a run's ticks done in one exact step."""
    y0, out, dw = run
    return int(dw["n_exact_ticks"]) / len(out)


# RK4 at 0.1 ms is off by up to 2.2e-5 rad/s (1.1e-7 relative, measured) on the clutch shaft
# in the ticks after a step while slipping (the reset, whose halfshaft twist is the locked car's,
# a bearing or torque step): the halfshaft damping's pole through the light clutch shaft
# (-6000 1/s, h lambda = 0.6) is excited, and RK4's error of it is 6e-4 a substep; the exact
# tick has none (`test_after_a_step_the_exact_unlocked_tick_is_nearer_radau_than_rk4`)
RTOL_SLIP_VS_RK4 = 2e-7


@pytest.mark.parametrize("gear", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("bearing", ["linear", "toe", "ramp"])
def test_slipping_in_every_gear_the_exact_tick_is_the_rk4_trajectory(gear, bearing):
    # the clutch slipping in gear under torque steps (both lag paths), the bearing moving in the
    # linear part, in the toe, or at its rate limit across both to full travel (where the clutch
    # locks up, and in most gears breaks loose when the bearing comes back)
    over = {"grade_pct": 3.0, "tau_e_s": 0.05, "tau_e_cut_s": 0.005}
    p = make_plant_params(overrides=over)
    i = ratio(p, gear)
    k0, toe = p["x_kiss_mm"], p["x_toe_mm"]
    w_c = 1200.0 / i  # the car at 6-22 m/s
    x_a, x_b = {"linear": (k0 + toe + 0.3, k0 + toe + 0.9), "toe": (k0 + 0.2 * toe, k0 + 0.7 * toe),
                "ramp": (k0 + 0.2 * toe, p["x_full_mm"] - 0.2)}[bearing]
    init = (gear, w_c + 120.0, w_c, w_c / i, x_a, 40.0)
    T_e = lambda t: 40.0 if t < 0.05 else (90.0 if t < 0.2 else 30.0)
    x_c = lambda t: x_a if t < 0.1 else (x_b if t < 0.25 else x_a)
    a, b = both(over, init, 300, T_e=T_e, x_c=x_c)
    locks = np.diff(a[1]["locked"])
    assert locks.max() == (1 if bearing == "ramp" else 0) and a[1]["locked"][0] == 0
    assert exact_share(a) > 0.9 and exact_share(b) == 0.0
    assert_same_run(a, b, rtol_speed=RTOL_SLIP_VS_RK4, atol_x_mm=2e-6, rtol_energy=1e-8)


def test_a_lock_up_happens_at_the_same_tick_as_with_rk4():
    p = make_plant_params()
    i3 = ratio(p, 3)
    init = (3, 320.0, 250.0, 250.0 / i3, p["x_kiss_mm"] + 1.0, 60.0)  # slipping in 3rd, then it locks
    a, b = both({}, init, 400, T_e=60.0, x_c=lambda t: p["x_kiss_mm"] + 1.0 if t < 0.1 else 9.0)
    k = first_tick_with(b[1], ST_CLUTCH_LOCKED)
    assert k is not None and first_tick_with(a[1], ST_CLUTCH_LOCKED) == k
    assert a[1]["locked"][-1] == 1 and exact_share(a) > 0.95
    assert_same_run(a, b, rtol_speed=RTOL_SLIP_VS_RK4)


def test_after_a_step_the_exact_unlocked_tick_is_nearer_radau_than_rk4():
    p = make_plant_params()
    i3 = ratio(p, 3)
    x = p["x_kiss_mm"] + 1.0
    init = (3, 320.0, 250.0, 250.0 / i3, x, 60.0)  # the reset's twist is the locked car's: a step
    a, b = both({}, init, 20, T_e=60.0, x_c=x)
    rhs = make_rhs(p, gear=3, locked=False, slip_dir=1, T_e_cmd=60.0, x_ref=x)
    t = (np.arange(20) + 1) * p["dt_s"]
    sol = solve_ivp(rhs, (0.0, t[-1]), state_of(a[0]), method="Radau", t_eval=t, rtol=1e-13, atol=1e-13)
    err_exact = np.abs(a[1]["w_c_rad_s"] - sol.y[1]).max()
    err_rk4 = np.abs(b[1]["w_c_rad_s"] - sol.y[1]).max()
    assert err_exact < 1e-9 < 1e-6 < err_rk4  # measured 1.2e-10 and 6.9e-6 rad/s


def test_synchronizing_in_neutral_the_gear_goes_in_at_the_same_tick_as_with_rk4():
    # neutral, clutch open, 3rd requested: the synchronizer pulls the clutch shaft down to 3rd's
    # speed; then the clutch closes (the kiss point and the toe's end crossed) to a lock-up
    over = {"grade_pct": -2.0}
    p = make_plant_params(overrides=over)
    i3 = ratio(p, 3)
    w_w = 180.0 / i3
    init = (0, 300.0, 260.0, w_w, p["x_kiss_mm"] - 0.5, 30.0)
    a, b = both(over, init, 600, T_e=30.0, x_c=lambda t: p["x_kiss_mm"] - 0.5 if t < 0.3 else 8.0,
                T_s=lambda t: 12.0 if t < 0.3 else 0.0, gear=3)
    k = first_tick_with(b[1], ST_GEAR_ENGAGED)
    assert k is not None and first_tick_with(a[1], ST_GEAR_ENGAGED) == k
    k_lock = first_tick_with(b[1], ST_CLUTCH_LOCKED)
    assert k_lock is not None and first_tick_with(a[1], ST_CLUTCH_LOCKED) == k_lock
    assert exact_share(a) > 0.9
    assert_same_run(a, b, rtol_speed=RTOL_SLIP_VS_RK4, atol_x_mm=2e-6, rtol_energy=1e-8)


@pytest.mark.parametrize("model", [{"actuator_model": 1}, {"teeth_e": 60, "gap_teeth_e": 2},
                                   {"T_drag_0_nm": 18.9, "T_drag_1_nm_s_rad": 0.028}], ids=["eh", "teeth", "drag"])
def test_the_realistic_models_run_rk4_for_every_tick(model):
    assert make_plant_params(overrides=model)["ex_on"] == 0
    assert make_plant_params(overrides={**model, "integrator": 1})["ex_on"] == 0
    assert make_plant_params()["ex_on"] == 1 and make_plant_params(overrides={"integrator": 1})["ex_on"] == 0
    p = make_plant_params(overrides=model)
    i = ratio(p, 3)
    _, _, dw = simulate(p, (3, 250.0, 250.0, 250.0 / i, 9.0, 80.0), 20, T_e=80.0, x_c=9.0)
    assert dw["k4"].any()
