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
