"""The TCU's discrete low-pass and PI loop against scipy.signal.cont2discrete, and their limits."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from controller.filters import lowpass_coeffs, lowpass_step
from controller.pi import pi_bumpless, pi_step
from controller.saturation import clamp, rate_limit

DT = 0.001


def _dlsim(sys_d, u, x0=None):
    _, y, _ = signal.dlsim(sys_d, u, x0=x0)
    return y[:, 0]


@pytest.mark.parametrize("tau", [0.002, 0.004, 0.05])
def test_lowpass_is_the_zoh_discretisation(tau):
    rng = np.random.default_rng(3)
    e = rng.normal(size=400)
    A, B, C, D, _ = signal.cont2discrete((np.array([[-1 / tau]]), np.array([[1 / tau]]), np.array([[1.0]]),
                                          np.array([[0.0]])), DT, method="zoh")
    ref = _dlsim((A, B, C, D, DT), e)
    a, b = lowpass_coeffs(tau, DT)
    x = 0.0
    out = np.empty_like(e)
    for k, ek in enumerate(e):
        out[k] = x
        x = lowpass_step(x, ek, a, b)
    assert np.max(np.abs(out - ref)) < 1e-12


@pytest.mark.parametrize("kp,ki", [(12.0, 300.0), (5.57, 10.6), (0.01, 0.5)])
def test_pi_unsaturated_is_the_zoh_discretisation(kp, ki):
    rng = np.random.default_rng(5)
    e = rng.normal(size=300)
    A, B, C, D, _ = signal.cont2discrete((np.array([[0.0]]), np.array([[ki]]), np.array([[1.0]]),
                                          np.array([[kp]])), DT, method="zoh")
    ref = _dlsim((A, B, C, D, DT), e)
    integ = 0.0
    out = np.empty_like(e)
    for k, ek in enumerate(e):
        out[k], integ = pi_step(kp, ki * DT, ek, 0.0, integ, -1e9, 1e9, 1e9)
    assert np.max(np.abs(out - ref)) < 1e-10


def test_pi_anti_windup_holds_the_integrator_on_the_bound_and_recovers_at_once():
    kp, ki_dt, lo, hi = 1.0, 0.1, -5.0, 5.0
    integ = 0.0
    for _ in range(1000):  # a long positive error drives the output onto hi
        u, integ = pi_step(kp, ki_dt, 10.0, 0.0, integ, lo, hi, 100.0)
        assert lo <= u <= hi
    assert u == hi
    assert integ <= hi  # it stopped integrating once on the bound (no 1000 * 1.0 windup)
    u, integ = pi_step(kp, ki_dt, -1.0, 0.0, integ, lo, hi, 100.0)
    assert u < hi  # the first opposite error leaves the bound at once


def test_pi_integrator_is_clamped_and_moving_bounds_do_not_wind_up():
    integ = 0.0
    for k in range(500):  # bounds that move like a rate limiter: hi grows 0.01 per tick
        hi = 0.01 * k
        u, integ = pi_step(0.0, 1.0, 1.0, 0.0, integ, -1.0, hi, 3.0)
        assert u <= hi
        assert -3.0 <= integ <= 3.0
    assert integ <= 5.0


def test_bumpless_initialisation_reproduces_the_previous_output():
    for u_prev, ff, kp, e in [(42.0, 10.0, 12.0, 1.5), (-20.0, 30.0, 2.4, -3.0), (5.3, 4.9, 0.01, 60.0)]:
        integ = pi_bumpless(u_prev, ff, kp, e, 1e3)
        u, _ = pi_step(kp, 0.1, e, ff, integ, -1e3, 1e3, 1e3)
        assert u == pytest.approx(u_prev, abs=1e-12)


def test_clamp_and_rate_limit():
    assert clamp(3.0, 0.0, 2.0) == 2.0
    assert clamp(-1.0, 0.0, 2.0) == 0.0
    assert clamp(math.nan, 0.0, 2.0) == 0.0  # a corrupted value falls to the safe bound
    assert rate_limit(1.0, 5.0, 0.5) == 1.5
    assert rate_limit(1.0, -5.0, 0.5) == 0.5
    assert rate_limit(1.0, 1.2, 0.5) == 1.2
