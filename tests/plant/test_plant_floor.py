"""The physical floor of a shift (plant.floor) against hand calculations of its stated model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant.floor import T_LAND_S, W_LOCK_LAUNCH_RAD_S, shift_floor_s
from plant.plant import load_torque_nm, make_plant_params

J = 17.6
NO_LOAD = {"c_rr": 0.0, "cd_a_m2": 0.0, "grade_pct": 0.0}


def _fade_s(p, i1, T_d, w_w):
    """Driving to coasting at J: the acceleration's change over the jerk bound."""
    T_l = load_torque_nm(p, w_w)
    a_drive = p["r_w_m"] * (i1 * T_d - T_l) / (p["J_v"] + (p["J_e"] + p["J_c"]) * i1 ** 2)
    a_free = -p["r_w_m"] * T_l / p["J_v"]
    return abs(a_drive - a_free) / J, 0.5 * (a_drive + a_free)


def test_a_downshift_floor_is_fade_then_the_longer_of_synchronizer_and_blip_then_the_landing():
    p = make_plant_params()
    i5, i4 = p["i_tot"][5], p["i_tot"][4]
    w_e, pedal = 300.0, 0.3
    T_d = pedal * 224.0
    w_w = w_e / i5
    t_fade, a_mean = _fade_s(p, i5, T_d, w_w)
    w_w += a_mean * t_fade / p["r_w_m"]
    dw = (i4 - i5) * w_w
    t_sync = 0.004 * dw / 20.0                 # J_c dw / T_s_max
    t_blip = 0.2 * dw / 224.0                   # J_e dw / T_e_max: the engine is the slower here
    assert t_blip > 0.02 + t_sync
    hand = t_fade + t_blip + T_LAND_S
    assert shift_floor_s(p, 5, 4, w_e, pedal, J) == pytest.approx(hand, rel=1e-12)
    assert 0.15 < hand < 0.2  # "5->4 at pedal 0.3 below 0.2 s" (DESIGN.md section 10)


@pytest.mark.parametrize("g", [1, 2, 3, 4])
def test_an_upshift_floor_solves_the_inertia_phase_in_closed_form(g):
    """Without road load the inertia phase has a closed form: T_c = R t on the car, the engine
    at T_e_min until t1, then T_c - T_e falls linearly to 0 over T_LAND; the slip
    s(t) = s0 - int (T_c - T_e) / J_e - i2^2 int T_c / J_slip reaches 0 at t1 + T_LAND."""
    p = make_plant_params(NO_LOAD)
    i1, i2 = p["i_tot"][g], p["i_tot"][g + 1]
    w_e, pedal = 390.0, 0.7
    T_d = pedal * 224.0
    Je, Jc, Tmin = 0.2, 0.004, -20.0
    t_fade = p["r_w_m"] * i1 * T_d / (p["J_v"] + (Je + Jc) * i1 ** 2) / J
    a = p["r_w_m"] * i1 * T_d / (p["J_v"] + (Je + Jc) * i1 ** 2)
    w_w = w_e / i1 + 0.5 * a * t_fade / p["r_w_m"]
    t_sync = Jc * (i1 - i2) * w_w / 20.0
    t_open = 0.02 + t_sync
    s0 = i1 * w_w + Tmin / Je * t_open - i2 * w_w
    j_slip = p["J_v"] + Jc * i2 ** 2
    R = J * j_slip / (p["r_w_m"] * i2)
    L = T_LAND_S
    # s0 = (R t1^2 / 2 - Tmin t1) / Je + (R t1 - Tmin) L / (2 Je) + i2^2 R (t1 + L)^2 / (2 j_slip)
    qa = R / (2 * Je) + i2 ** 2 * R / (2 * j_slip)
    qb = -Tmin / Je + R * L / (2 * Je) + i2 ** 2 * R * L / j_slip
    qc = -Tmin * L / (2 * Je) + i2 ** 2 * R * L * L / (2 * j_slip) - s0
    t1 = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    hand = t_fade + t_open + t1 + L
    assert shift_floor_s(p, g, g + 1, w_e, pedal, J) == pytest.approx(hand, abs=2e-6)


def test_the_upshift_floors_are_the_design_notes_estimates():
    """DESIGN.md section 10: 0.48 / 0.43 / 0.33 / 0.28 s at pedal 0.7 (1-2 .. 4-5), 1->2 at
    pedal 1 about 0.55-0.65 s, 2->3 at pedal 0.6 about 0.40-0.46 s: the model lands within
    0.015 s of the first four and in (or just under) the ranges."""
    p = make_plant_params()
    got = [shift_floor_s(p, g, g + 1, 390.0, 0.7, J) for g in (1, 2, 3, 4)]
    np.testing.assert_allclose(got, [0.48, 0.43, 0.33, 0.28], atol=0.015)
    assert 0.55 <= shift_floor_s(p, 1, 2, 400.0, 1.0, J) <= 0.65
    assert 0.38 <= shift_floor_s(p, 2, 3, 400.0, 0.6, J) <= 0.46


def test_a_launch_floor_in_closed_form_and_a_hopeless_one():
    """No road load: the clutch torque rises at R to the driver's torque T_d, the car's
    w_w(t) = i R t^2 / (2 J) then linear in t; the clutch locks at W_LOCK / i."""
    p = make_plant_params(NO_LOAD)
    i = p["i_tot"][1]
    j_slip = p["J_v"] + 0.004 * i * i
    R = J * j_slip / (p["r_w_m"] * i)
    T_d = 0.3 * 224.0
    t_r = T_d / R
    w_r = i * R * t_r ** 2 / (2 * j_slip)
    w_lock = W_LOCK_LAUNCH_RAD_S / i
    assert w_r < w_lock
    hand = t_r + (w_lock - w_r) * j_slip / (i * T_d)
    assert shift_floor_s(p, 0, 1, 100.0, 0.3, J) == pytest.approx(hand, abs=1e-3)
    # 2000 kg up 15 %: 67 N m in 1st (816 N m at the wheels) cannot hold 2910 N of grade
    hill = make_plant_params({"m_kg": 2000.0, "grade_pct": 15.0})
    assert math.isinf(shift_floor_s(hill, 0, 1, 100.0, 0.3, J))
    assert math.isfinite(shift_floor_s(hill, 0, 1, 100.0, 0.6, J))


def test_a_lower_jerk_bound_raises_every_floor_and_a_shift_to_neutral_has_none():
    p = make_plant_params()
    for args in ((2, 3, 380.0, 0.5), (5, 4, 300.0, 0.3), (0, 1, 100.0, 0.3)):
        comfort, standard, sport = (shift_floor_s(p, *args, j) for j in (10.0, 17.6, 25.0))
        assert comfort > standard > sport > 0.0
    assert math.isnan(shift_floor_s(p, 3, 0, 300.0, 0.5, J))
