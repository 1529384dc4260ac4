"""Speed sensors as toothed wheels measured by tooth period: at constant speed the reading is
exact (across a 60-2 crank wheel's gap too); on a ramp it is the mean over the last tooth, i.e.
the speed half a tooth period before that tooth's edge; the pitch error pattern is the one
docs/plant.md defines; below the minimum speed (no edge within the timeout) the reading is 0;
the wheel senses direction; noise and quantisation come on top. Oracles: the edge times of the
analytic shaft angle."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant.params import MAX_TEETH
from plant.plant import make_plant_params, new_plant_records, plant_reset, plant_step
from plant.sensors import tooth_error_unit

TWO_PI = 2.0 * math.pi
# the shafts free of every torque: neutral, clutch open, no engine torque, no road load
FREE = {"c_rr": 0.0, "cd_a_m2": 0.0, "w_e_stall_rad_s": 0.0}
WHEELS = {"teeth_e": 60, "gap_teeth_e": 2, "teeth_c": 40, "teeth_w": 48}


def run(p, init, n, T_e=0.0, x_c=0.0):
    """Step the plant from Python, tick by tick; per tick the outputs, and per sensor its raw
    reading (before noise and quantisation) and the time of its last edge."""
    dw, u, y = new_plant_records()
    plant_reset(p, dw, y, *init)
    u["T_e_ref_nm"], u["x_c_ref_mm"], u["T_s_ref_nm"], u["gear_cmd"] = T_e, x_c, 0.0, init[0]
    out = np.zeros(n, dtype=y.dtype)
    raw = np.zeros((n, 3))
    t_last = np.zeros((n, 3))
    for k in range(n):
        plant_step(p, dw, u, y)
        out[k] = y
        raw[k] = dw["tw_w"]
        t_last[k] = dw["tw_t_last"]
    return out, raw, t_last


def pattern(j, k):
    """The pitch error pattern as docs/plant.md section 4 defines it, computed independently of
    plant.sensors: in numpy's uint32 arrays, whose products and sums wrap modulo 2^32 by
    themselves (the docs' `& M32`), where the plant masks Python integers in int64. A mask or a
    shift slipped in either shows as a difference."""
    u32 = np.uint32
    x = np.asarray(k, dtype=u32) * u32(40503) + np.asarray(j, dtype=u32) * u32(65599) + u32(12345)
    x = x ^ (x >> u32(16))
    x = x * u32(0x7FEB352D)
    x = x ^ (x >> u32(15))
    x = x * u32(0x2C1B3C6D)
    x = x ^ (x >> u32(16))
    return x.astype(np.float64) * (2.0 / 4294967295.0) - 1.0


def edges(p, j, n_rev):
    """(true angle, nominal angle) of sensor j's edges over revolutions 0..n_rev-1, in order."""
    teeth = (p["teeth_e"], p["teeth_c"], p["teeth_w"])[j]
    gap = p["gap_teeth_e"] if j == 0 else 0
    pitch = TWO_PI / teeth
    true, nom = [], []
    for r in range(n_rev):
        for k in range(teeth - gap):
            nom.append(r * TWO_PI + k * pitch)
            true.append(nom[-1] + p["tooth_pitch_error"] * pitch * float(pattern([j], [k])[0]))
    return np.array(true), np.array(nom), pitch


def expected_readings(t_edge, nom, t_ticks, t_before, nom_before, w_reset):
    """The reading at each tick end: nominal angle over time between the last two edges at or
    before it (the edge before the first being at t_before, nominal nom_before); before the
    first edge after the reset, the reset's reading w_reset. Also the period of that last
    tooth and its edge's time (NaN before the first edge)."""
    t_all = np.r_[t_before, t_edge]
    n_all = np.r_[nom_before, nom]
    k = np.searchsorted(t_all, t_ticks, side="right") - 1  # last edge at or before each tick
    assert np.all(k >= 0)
    km = np.maximum(k, 1)
    period = np.where(k >= 1, t_all[km] - t_all[km - 1], np.nan)
    reading = np.where(k >= 1, (n_all[km] - n_all[km - 1]) / period, w_reset)
    return reading, period, np.where(k >= 1, t_all[km], np.nan)


def test_the_pitch_error_pattern_is_fixed_bounded_and_differs_per_wheel():
    u = np.array([[tooth_error_unit(j, k) for k in range(MAX_TEETH)] for j in range(3)])
    ref = np.array([pattern(np.full(MAX_TEETH, j), np.arange(MAX_TEETH)) for j in range(3)])
    np.testing.assert_array_equal(u, ref)  # the docs' definition, bit for bit
    assert np.all(np.abs(u) <= 1.0)
    # roughly uniform on [-1, 1] (mean 0, std 1/sqrt(3) = 0.577) and different on each wheel
    assert np.all(np.abs(u.mean(axis=1)) < 0.15) and np.all(np.abs(u.std(axis=1) - 0.577) < 0.06)
    assert abs(np.corrcoef(u[0], u[1])[0, 1]) < 0.2 and abs(np.corrcoef(u[1], u[2])[0, 1]) < 0.2


def test_at_constant_speed_every_wheel_reads_the_speed_exactly_across_the_gap_too():
    p = make_plant_params({**FREE, **WHEELS, "tooth_pitch_error": 0.0})
    speeds = (300.0, 150.0, 20.0)
    out, raw, _ = run(p, (0, *speeds, 0.0, 0.0), 1000)
    for j, (name, w) in enumerate(zip(("w_e_rad_s", "w_c_rad_s", "w_w_rad_s"), speeds)):
        assert np.all(out[name] == w)  # the shafts really turn at constant speed
        # edge times located by inverse Hermite interpolation, exact for a constant speed;
        # round-off of the angle (~1e-13 rad after 50 turns) over a tooth period: 1e-10
        np.testing.assert_allclose(raw[:, j], w, rtol=1e-10)
    # quantised at the CAN resolution on top, as the ideal sensor is
    assert np.all(out["w_e_meas_rad_s"] == 300.0) and np.all(out["w_w_meas_rad_s"] == 20.0)


def test_on_a_ramp_the_reading_is_the_mean_over_the_last_tooth_half_a_tooth_period_late():
    # neutral, clutch open, constant torque, no drag: w_e = w0 + a t exactly, the crank angle
    # theta(t) = theta0 + w0 t + a t^2 / 2 (theta0 = half a pitch past edge 0 at the reset)
    p = make_plant_params({**FREE, **WHEELS, "tooth_pitch_error": 0.0})
    w0, T = 100.0, 20.0
    a = T / p["J_e"]  # 100 rad/s^2
    n = 1500
    out, raw, _ = run(p, (0, w0, 0.0, 0.0, 0.0, T), n, T_e=T)
    t_ticks = (np.arange(n) + 1) * p["dt_s"]
    np.testing.assert_allclose(out["w_e_rad_s"], w0 + a * t_ticks, rtol=1e-12)
    true, nom, pitch = edges(p, 0, 60)
    theta0 = 0.5 * pitch
    t_edge = (-w0 + np.sqrt(w0 * w0 + 2.0 * a * (true[1:] - theta0))) / a  # edges 1, 2, ... after the reset
    # the reset assumes the shaft turned at w0 before: edge 0 passed at -theta0 / w0
    expected, period, t_k = expected_readings(t_edge, nom[1:], t_ticks, -theta0 / w0, 0.0, w0)
    # the edge times come from the inverse cubic Hermite of t(theta) over each 0.1 ms
    # substep: error ~ (h a / w)^3 h ~ 1e-14 s against tooth periods of 0.2-1 ms
    np.testing.assert_allclose(raw[:, 0], expected, rtol=1e-9)
    # the mean over a tooth of a linear ramp is the speed at the tooth's middle: the reading
    # is the speed half a tooth period before its edge (the first readings still see the
    # constant speed assumed before t = 0, hence from 10 ms on)
    late = t_ticks > 0.01
    np.testing.assert_allclose(raw[late, 0], w0 + a * (t_k[late] - period[late] / 2.0), rtol=1e-9)
    # across the 60-2 gap the period is three pitches long, and the reading still the mean
    assert np.any(np.isclose(period * expected, 3 * pitch, rtol=1e-9))
    # so the reading lags the truth by half a period to one and a half (it is held between edges)
    lag = (out["w_e_rad_s"] - raw[:, 0]) / a
    assert np.all(lag[late] >= period[late] / 2.0 - 1e-9)
    assert np.all(lag[late] <= t_ticks[late] - t_k[late] + period[late] / 2.0 + 1e-9)


def test_the_pitch_error_shows_as_the_ratio_of_nominal_to_true_tooth_spacing():
    e = 0.1  # exaggerated: 10 % of a pitch
    p = make_plant_params({**FREE, **WHEELS, "tooth_pitch_error": e})
    speeds = (300.0, 150.0, 20.0)
    n = 600
    _, raw, _ = run(p, (0, *speeds, 0.0, 0.0), n)
    t_ticks = (np.arange(n) + 1) * p["dt_s"]
    for j, w in enumerate(speeds):
        true, nom, pitch = edges(p, j, 40)
        theta0 = 0.5 * pitch
        t_edge = (true[1:] - theta0) / w
        expected, _, _ = expected_readings(t_edge, nom[1:], t_ticks, (true[0] - theta0) / w, nom[0], w)
        # each reading is w times nominal over true spacing (1e-10: the constant-speed bar)
        np.testing.assert_allclose(raw[:, j], expected, rtol=1e-10)
        assert np.max(np.abs(raw[:, j] / w - 1.0)) > 0.02  # the error shows, up to +-2 e of the speed
        assert np.max(np.abs(raw[:, j] / w - 1.0)) <= 2.0 * e / (1.0 - 2.0 * e) + 1e-12
    # over whole revolutions the errors cancel: nominal 2 pi over the time of a turn is exact
    true, nom, pitch = edges(p, 2, 3)
    spacing_true = np.diff(true)
    np.testing.assert_allclose(np.sum(spacing_true[:48]), TWO_PI, rtol=1e-14)


@pytest.mark.parametrize("w_w, reads", [(1.0, False), (2.0, False), (3.0, True), (5.0, True)])
def test_below_the_minimum_speed_no_edge_comes_within_the_timeout_and_the_reading_is_zero(w_w, reads):
    # the tone ring of 48 teeth, timeout 50 ms: the minimum speed is 2 pi / 48 / 0.05 = 2.6 rad/s
    p = make_plant_params({**FREE, **WHEELS, "tooth_pitch_error": 0.0})
    w_min = TWO_PI / p["teeth_w"] / p["tooth_timeout_s"]
    assert 2.6 < w_min < 2.65
    out, raw, _ = run(p, (0, 0.0, 0.0, w_w, 0.0, 0.0), 1000)
    assert np.all(out["w_w_rad_s"] == w_w)
    if reads:
        np.testing.assert_allclose(raw[:, 2], w_w, rtol=1e-10)
    else:
        # the reset's reading lasts until the timeout after the edge it assumes (half a pitch
        # back), then no two edges ever come within the timeout
        after = np.arange(1, 1001) * p["dt_s"] > p["tooth_timeout_s"]
        assert np.all(raw[after, 2] == 0.0) and np.all(out["w_w_meas_rad_s"][after] == 0.0)
    # a shaft at rest reads 0 (and the engine here stands still)
    assert np.all(raw[:, 0] == 0.0)


def test_a_stopping_shaft_holds_its_last_reading_until_the_timeout_then_reads_zero():
    # the engine spins down on its drag to rest: edges come ever more slowly, then not at all
    drag = {"T_drag_0_nm": 18.9, "T_drag_1_nm_s_rad": 0.028, "T_drag_2_nm_s2_rad2": 8.9e-5}
    p = make_plant_params({**FREE, **WHEELS, **drag, "tooth_pitch_error": 0.0})
    n = 2500
    out, raw, t_last = run(p, (0, 60.0, 0.0, 0.0, 0.0, 0.0), n)
    t_ticks = (np.arange(n) + 1) * p["dt_s"]
    timed_out = t_ticks - t_last[:, 0] > p["tooth_timeout_s"]
    assert timed_out.any() and not timed_out[:100].any()
    assert np.all(raw[timed_out, 0] == 0.0)
    first = int(np.argmax(timed_out))
    assert raw[first - 1, 0] > 0.0  # held up to the timeout ...
    assert np.all(raw[first - 1 - 20:first, 0] == raw[first - 1, 0])  # ... unchanged (no edge for 50 ms)
    assert out["w_e_rad_s"][first] < TWO_PI / 60 / p["tooth_timeout_s"]  # slower than the minimum speed


def test_a_wheel_turning_backwards_reads_a_negative_speed():
    p = make_plant_params({**FREE, **WHEELS, "tooth_pitch_error": 0.0})
    _, raw, _ = run(p, (0, 0.0, -50.0, -8.0, 0.0, 0.0), 500)
    np.testing.assert_allclose(raw[:, 1], -50.0, rtol=1e-10)
    np.testing.assert_allclose(raw[:, 2], -8.0, rtol=1e-10)


def test_noise_and_quantisation_come_on_top_of_the_tooth_reading():
    p = make_plant_params({**FREE, **WHEELS, "noise_w_rad_s": 0.3})
    out, raw, _ = run(p, (0, 300.0, 150.0, 20.0, 0.0, 0.0), 2000)
    res = p["res_w_e_rad_s"]
    q = out["w_e_meas_rad_s"] / res
    np.testing.assert_allclose(q, np.round(q), rtol=0, atol=1e-6)  # on the CAN grid
    err = out["w_e_meas_rad_s"] - raw[:, 0]
    assert abs(err.mean()) < 0.05 and 0.25 < err.std() < 0.35  # the noise, around the tooth reading


def test_the_crank_wheels_gap_must_leave_two_teeth():
    with pytest.raises(ValueError, match=r"plant\.gap_teeth_e = 5 leaves the crank wheel of teeth_e = 6 with fewer than 2 teeth"):
        make_plant_params({"teeth_e": 6, "gap_teeth_e": 5})
    make_plant_params({"teeth_e": 7, "gap_teeth_e": 5})
