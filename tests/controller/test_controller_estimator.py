"""The TCU's observers (controller.estimator) on a sampled engine whose clutch torque is known
exactly: the clutch torque estimate against the transfer function it must have (scipy), no
bias while the engine's torque moves, bounded noise from 1 rad/s of speed noise, accelerations,
and the learning of the ECU torque estimate's gain and offset with the clutch open."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from blocks.params import state_record
from controller.estimator import estimator_reset, estimator_step
from controller.tcu import TCU_DW, make_tcu_params

X_CLOSED, X_OPEN = 6.0, 0.5  # bearing positions: clutch engaged / surely open (kiss belief 3.6)


def _engine_run(p, Te, Tc, noise=0.0, x=X_CLOSED, Te_est=None, seed=3):
    """Je (w[k] - w[k-1]) = dt (Te[k] - Tc[k]); the ECU reports Te_est (default Te). Returns
    the TCU's Tc_hat per tick and the record."""
    dw = state_record(TCU_DW)
    dw["x_kiss_est_mm"] = p["x_kiss_init_mm"]
    dt, Je = p["dt_s"], p["J_e"]
    Te_est = Te if Te_est is None else Te_est
    rng = np.random.default_rng(seed)
    w = 300.0
    estimator_reset(p, dw, w, 0.0, Te_est[0], x, 20.0)
    out = np.empty(len(Te))
    for k in range(len(Te)):
        if k > 0:
            w += dt * (Te[k] - Tc[k]) / Je
        estimator_step(p, dw, w + noise * rng.normal(), 0.0, Te_est[k], x, 20.0)
        out[k] = dw["T_c_hat_nm"]
    return out, dw


def _reference(p, Tc):
    """The estimate's transfer function from the true clutch torque: the observer's error
    dynamics, both poles at z = exp(-2 dt / tau_est), driven through its input (scipy)."""
    g1, g2, dt = p["obs_e_g1"], p["obs_e_g2"], p["dt_s"]
    # error dynamics of the current-estimator form on (w - w_hat, v - v_hat): (I - L C) A
    a = (np.eye(2) - np.array([[g1], [g2]]) @ np.array([[1.0, 0.0]])) @ np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[dt], [0.0]])
    c = np.array([[0.0, 1.0]])
    sys = signal.StateSpace(a, b, c, np.zeros((1, 1)), dt=dt)
    return sys, a


def test_the_estimate_converges_to_the_clutch_torque_with_the_designed_poles():
    p = make_tcu_params()
    n = 800
    Tc = np.concatenate([np.full(100, 30.0), np.full(700, 130.0)])  # a 100 N m step
    Te = np.full(n, 30.0)
    est, _ = _engine_run(p, Te, Tc)
    assert np.max(np.abs(est[:100] - 30.0)) < 1e-9  # steady start: no transient
    z = np.exp(-2.0 * p["dt_s"] / p["tau_est_s"])
    _, a = _reference(p, Tc)
    assert np.allclose(np.linalg.eigvals(a), z, atol=1e-6)  # the double pole of the design
    assert abs(est[-1] - 130.0) < 1e-6  # no steady-state error
    k63 = np.argmax(est[100:] - 30.0 >= 63.0)
    # a critically damped second order: 63 % after about 2.1 time constants of each pole
    assert 1.5 * p["tau_est_s"] / 2 <= k63 * p["dt_s"] <= 3.0 * p["tau_est_s"] / 2


def test_estimate_is_unbiased_while_the_engine_torque_moves():
    """The engine's torque is the observer's known input: a 100 N m step of it is no clutch torque."""
    p = make_tcu_params()
    Tc = np.full(400, 80.0)
    Te = np.concatenate([np.full(150, 80.0), np.full(250, -20.0)])
    est, _ = _engine_run(p, Te, Tc)
    assert np.max(np.abs(est - 80.0)) < 1e-6


def test_one_rad_s_of_speed_noise_leaves_a_few_n_m():
    """1 rad/s standard deviation on the engine speed (the envelope's worst) through the observer."""
    p = make_tcu_params()
    n = 6000
    Tc = np.full(n, 60.0)
    Te = np.full(n, 60.0)
    est, _ = _engine_run(p, Te, Tc, noise=1.0)
    sd = np.std(est[500:] - 60.0)
    # a dirty derivative with the old 4 ms time constant gave about 40 N m here
    assert sd < 4.0, sd


def test_wheel_acceleration_reads_a_ramp():
    p = make_tcu_params()
    dw = state_record(TCU_DW)
    estimator_reset(p, dw, 300.0, 0.0, 0.0, 4.0, 20.0)
    for k in range(1, 3000):
        estimator_step(p, dw, 300.0, 0.0, 0.0, 4.0, 20.0 - 0.6 * k * p["dt_s"])
    assert dw["a_w_obs_rad_s2"] == pytest.approx(-0.6, rel=1e-6)


def test_the_ecu_estimate_gain_and_offset_are_learned_with_the_clutch_open():
    """ECU reports 1.1 T_e + 12 N m. With the clutch open (T_c = 0) and the engine's torque
    swinging as in a synchronization, the bias fit finds both, and Tc_hat reads zero."""
    p = make_tcu_params()
    n = 2000
    t = np.arange(n) * p["dt_s"]
    Te = 60.0 * np.sin(2 * np.pi * 0.5 * t) + 40.0  # -20 .. 100 N m
    Te_est = 1.1 * Te + 12.0
    est, dw = _engine_run(p, Te, np.zeros(n), x=X_OPEN, Te_est=Te_est)
    # b = T_est - T_e = T_est (1 - 1/g) + o/g
    assert dw["bias1"] == pytest.approx(1 - 1 / 1.1, abs=0.01)
    assert dw["bias0_nm"] == pytest.approx(12.0 / 1.1, abs=1.0)
    assert np.max(np.abs(est[-500:])) < 1.5


def test_the_bias_is_held_while_the_clutch_may_carry_torque():
    p = make_tcu_params()
    n = 1000
    Te = np.full(n, 50.0)
    est, dw = _engine_run(p, Te, np.full(n, 50.0), x=X_CLOSED, Te_est=Te + 10.0)
    assert dw["bias0_nm"] == 0.0 and dw["bias1"] == 0.0
    assert est[-1] == pytest.approx(60.0, abs=1e-6)  # the offset reads as torque: nothing to learn from
