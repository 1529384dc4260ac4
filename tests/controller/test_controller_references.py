"""Reference generators: the tracker's S-curve and the slip's landing law."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller.references import landing_decel, track

DT = 1e-3


def _ride(start, goal, k_v, up, dn, jerk, n=2000):
    w, v = start, 0.0
    values, slopes = [], []
    for _ in range(n):
        w, v_new = track(w, v, goal, k_v, up, dn, jerk)
        assert abs(v_new - v) <= jerk + 1e-12 and -dn - 1e-12 <= v_new <= up + 1e-12
        v = v_new
        values.append(w)
        slopes.append(v)
    return np.array(values), np.array(slopes)


@pytest.mark.parametrize("start, goal", [(100.0, 200.0), (200.0, 100.0), (0.0, 152.0), (112.0, 0.0)])
@pytest.mark.parametrize("k_v", [1 / 30, 1.0])
def test_the_tracker_reaches_its_goal_within_its_limits_and_never_overshoots(start, goal, k_v):
    """An S-curve: the slope within its rate limits, changing by at most the jerk step per tick,
    and brought to zero on the goal (the stopping distance sqrt(2 jerk |e|) caps it), even with
    k_v = 1 (a goal the slope would otherwise rush at: the old tracker overshot by 9 N m on a
    torque fade of the engaged clutch, one S-curve's worth of slope)."""
    w, v = _ride(start, goal, k_v, 1.0, 1.0, 0.02)
    s = np.sign(goal - start)
    assert np.all(s * (w - goal) <= 1e-9)  # never beyond the goal
    assert abs(w[-1] - goal) < 1e-3 and abs(v[-1]) < 1e-3
    assert np.max(np.abs(v)) == pytest.approx(1.0)  # the rate limit is reached on the way


def test_the_tracker_follows_a_slower_exponential_approach_when_k_v_asks_less():
    w, v = _ride(100.0, 200.0, 1 / 30, 10.0, 10.0, 10.0, n=400)
    # with limits that never bind the slope is k_v (goal - w): w approaches like 1 - (1 - k)^n
    k = np.arange(1, 401)
    np.testing.assert_allclose(w, 200.0 - 100.0 * (1 - 1 / 30) ** k, rtol=1e-12)


@pytest.mark.parametrize("s0", [30.0, 120.0])
@pytest.mark.parametrize("rho", [2500.0 / 0.2, 1000.0 / 0.2])
def test_the_landing_law_stops_the_slip_as_its_square_root_law_and_crosses_zero_at_k_f_s_end(s0, rho):
    """Followed exactly (ds/dt = -r(s)), the slip falls along the time-optimal stop of slip jerk
    rho down to s_f (checked against scipy's solution of the same ODE), then approaches s_end
    exponentially at k_f: it crosses zero at the rate k_f |s_end|, in the predicted time."""
    s_f, k_f, s_end = 0.5, 40.0, -0.1
    sol = solve_ivp(lambda t, s: [-landing_decel(s[0], s_f, rho, k_f, s_end)], (0.0, 1.0), [s0],
                    max_step=1e-4, rtol=1e-9, atol=1e-12, dense_output=True)
    # above s_f: r^2 = 2 rho (s - s_f) + r_f^2, so r falls at exactly rho: r(t) = r0 - rho t
    r_f = k_f * (s_f - s_end)
    r0 = np.sqrt(2 * rho * (s0 - s_f) + r_f ** 2)
    t_f = (r0 - r_f) / rho
    assert sol.sol(t_f)[0] == pytest.approx(s_f, abs=1e-5)
    # below: s - s_end = (s_f - s_end) exp(-k_f t): zero at t_f + ln((s_f - s_end) / -s_end) / k_f
    t_0 = t_f + np.log((s_f - s_end) / -s_end) / k_f
    assert sol.sol(t_0)[0] == pytest.approx(0.0, abs=1e-5)
    assert landing_decel(0.0, s_f, rho, k_f, s_end) == pytest.approx(k_f * -s_end)
    # continuous at s_f, zero at and below s_end, and never negative
    assert landing_decel(s_f, s_f, rho, k_f, s_end) == pytest.approx(landing_decel(s_f - 1e-9, s_f, rho, k_f, s_end))
    assert landing_decel(s_end, s_f, rho, k_f, s_end) == 0.0 and landing_decel(-5.0, s_f, rho, k_f, s_end) == 0.0
