"""The TCU's plausibility detectors (controller.plausibility) on a closed loop whose sensor
values go wrong before the frame is protected: each fault is named by its detector, within its
stated debounce, and the TCU goes SAFE."""
import numpy as np
import pytest

from blocks.codes import SAFE
from blocks.detectors import (
    DET_TCU_LOCK,
    DET_TCU_RATE_W_C,
    DET_TCU_RATE_W_E,
    DET_TCU_RATE_W_W,
    DET_TCU_RATE_X_C,
    DET_TCU_RATIO,
)
from hil.sim.rig import build_rig
from hil.sim.scenario import load_scenario
from tests.helpers import python_closed_loop

K0 = 2000  # 2.0 s into upshift-2-3: engaged in 3rd, clutch closed (lock-up at 1.73 s)


def _run(field, offset, k0=K0):
    """upshift-2-3 closed loop with `offset` added to the TCU's input `field` from tick k0 on;
    returns the TCU's detector word and phase per tick."""
    rig = build_rig(load_scenario("upshift-2-3"))
    n = rig.n_ticks
    det, phase = np.zeros(n, np.int64), np.zeros(n, np.int64)

    def offset_from_k0(k, u):
        if k >= k0:
            u[field] += offset

    def read(k, ps, ts):
        det[k], phase[k] = ts.tcu_y["detectors"], ts.tcu_y["phase"]

    python_closed_loop(rig, inputs=offset_from_k0, probe=read)
    return det, phase, rig.tcu.tcu_p


def _first(det, bit):
    hits = np.flatnonzero(det & bit)
    return int(hits[0]) if hits.size else None


def test_a_clutch_speed_offset_is_seen_as_a_jump_then_as_a_lock_and_ratio_fault():
    det, phase, p = _run("w_c_meas_rad_s", 80.0)
    assert not det[:K0].any()
    assert _first(det, DET_TCU_RATE_W_C) == K0  # the jump, on its first sample
    assert _first(det, DET_TCU_LOCK) == K0 + p["n_lock_debounce"] - 1  # engaged, closed: w_e != w_c
    assert _first(det, DET_TCU_RATIO) == K0 + p["n_ratio_debounce"] - 1  # 80 rad/s > 40 + 5 % of ~300
    assert phase[K0 + p["n_lock_debounce"] + p["n_fault_debounce"]] == SAFE
    assert (det[K0 + p["n_ratio_debounce"]:] & DET_TCU_RATIO).all()  # it stays while the offset does


@pytest.mark.parametrize("field, offset, bit", [
    ("w_e_meas_rad_s", 30.0, DET_TCU_RATE_W_E),
    ("w_w_meas_rad_s", 15.0, DET_TCU_RATE_W_W),
    ("x_c_meas_mm", -2.0, DET_TCU_RATE_X_C),
])
def test_a_jump_beyond_the_physical_rate_is_named_on_its_first_sample(field, offset, bit):
    det, _, _ = _run(field, offset)
    assert not det[:K0].any() and _first(det, bit) == K0


def _envelope_variant(variant, base="launch"):
    """Variant `variant` of the envelope campaign on `base`, as `amt-hil sweep envelope` runs it."""
    from hil.campaigns.design import design_columns, noise_seeds
    from hil.campaigns.spec import load_campaign
    from hil.campaigns.variants import variant_scenario

    c = load_campaign("envelope")
    b = [x.name for x in c.bases].index(base)
    values = {k: v[variant] for k, v in design_columns(c).items()}
    return variant_scenario(c, b, values, int(noise_seeds(c.seed, variant, variant + 1)[0]), variant)


@pytest.mark.parametrize("variant", [2, 619])  # the envelope's two largest unwindings in 1st gear
def test_a_hill_launch_s_halfshaft_unwinding_is_not_a_ratio_fault(variant):
    # at the lock-up of a heavy car's launch uphill the halfshaft unwinds: the clutch shaft runs
    # 60-120 rad/s behind i_g i_d times the wheels for ~90 ms, longer than n_ratio_debounce.
    # Its integral is the twist's change (here over 6 rad), within what the halfshaft can wind
    rig = build_rig(_envelope_variant(variant))
    p = rig.tcu.tcu_p
    det = np.zeros(rig.n_ticks, np.int64)
    phi, run_n, worst = [0.0], [0], [(0, 0.0)]

    def read(k, ps, ts):
        u, g = ts.tcu_u, ts.tcu_u["gear_meas"]
        det[k] = ts.tcu_y["detectors"]
        if 1 <= g <= 5:
            w_expect = p["i_g"][g - 1] * p["i_d"] * u["w_w_meas_rad_s"]
            r = u["w_c_meas_rad_s"] - w_expect
            if abs(r) > p["w_ratio_tol_rad_s"] + p["w_ratio_tol_rel"] * abs(w_expect):
                run_n[0] += 1
                phi[0] += r * 1e-3
                worst[0] = max(worst[0], (run_n[0], abs(phi[0])))
                return
        run_n[0], phi[0] = 0, 0.0

    python_closed_loop(rig, probe=read)
    n, angle = worst[0]
    assert n > p["n_ratio_debounce"] and 5.0 < angle < p["phi_ratio_max_rad"][1]
    assert not (det & DET_TCU_RATIO).any()


@pytest.mark.parametrize("gear_tick, offset, ms", [
    (300, 80.0, 111),    # 1st gear: 80 rad/s takes ~100 ms to turn past 1st gear's 8.3 rad of wind-up
    (300, 150.0, 55),
    (1500, 80.0, 50),    # 2nd: 4.4 rad, past within the debounce
])
def test_an_offset_in_a_low_gear_is_a_ratio_fault_once_it_exceeds_the_wind_up(gear_tick, offset, ms):
    rig = build_rig(load_scenario("upshifts"))
    det = np.zeros(gear_tick + 400, np.int64)

    def wrong(k, u):
        if k >= gear_tick:
            u["w_c_meas_rad_s"] += offset

    def read(k, ps, ts):
        det[k] = ts.tcu_y["detectors"]

    python_closed_loop(rig, gear_tick + 400, inputs=wrong, probe=read)
    assert not (det[:gear_tick] & DET_TCU_RATIO).any()
    assert abs(_first(det, DET_TCU_RATIO) - gear_tick - ms) <= 3
