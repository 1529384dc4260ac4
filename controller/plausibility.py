"""Plausibility of the TCU's inputs: what a valid frame cannot prove right.

E2E protection proves that a frame came unaltered from its sender, in order and in time; a
value that was wrong before protection (a stuck, offset or noisy sensor, a bad signal) is valid
on the bus. These checks catch what physics rules out, each a named detector of
blocks.detectors (its bit is set in `dw["detectors"]` while it is active):

- rates (tcu.rate_w_e, tcu.rate_w_c, tcu.rate_w_w, tcu.rate_x_c): the change of a measurement
  between two valid samples above its largest physical rate (`*_rate_max_*`) times the time
  between them. No debounce: one jump is the fault; bound on time to detect: the first valid
  sample after the jump (1 tick).
- ratio (tcu.ratio): with a gear reported engaged, |w_c - i_g i_d w_w| above
  w_ratio_tol_rad_s + w_ratio_tol_rel i_g i_d |w_w| for n_ratio_debounce ticks in a row; bound:
  n_ratio_debounce ticks after the residual leaves the tolerance.
- lock (tcu.lock): ENGAGED with the bearing within x_lock_margin_mm of x_full (the clutch
  closed), |w_e - w_c| above w_lock_check_rad_s for n_lock_debounce ticks in a row; bound:
  n_lock_debounce ticks.

Ranges (tcu.range) are controller.safe.inputs_plausible; the gear report (tcu.gear) is the
TCU step's. Thresholds are parameters (controller.params) sized from the fault-free built-in
and robust-* scenarios, with their noise, lag and ratio errors (tests/controller).
Ticks with `inputs_valid == 0` are skipped: stale values prove nothing, and the next rate check
spans the gap.
"""
from blocks.codes import ENGAGED, N_GEARS
from blocks.detectors import (
    DET_TCU_LOCK,
    DET_TCU_RATE_W_C,
    DET_TCU_RATE_W_E,
    DET_TCU_RATE_W_W,
    DET_TCU_RATE_X_C,
    DET_TCU_RATIO,
)
from blocks.jit import njit, njit_inline
from controller.precision import lit


@njit
def plausibility_reset(dw):
    dw["pl_age"] = 0
    dw["pl_ratio_n"] = 0
    dw["pl_lock_n"] = 0


@njit
def _jump(v, prev, rate_max, span_s):
    return abs(v - prev) > rate_max * span_s


@njit_inline
def plausibility_step(p, dw, u):
    """The DET_TCU_* bits of the rate, ratio and lock checks on the inputs `u` of this tick."""
    if u["inputs_valid"] == 0:
        if dw["pl_age"] > 0:
            dw["pl_age"] += 1
        return 0
    det = 0
    w_e = u["w_e_meas_rad_s"]
    w_c = u["w_c_meas_rad_s"]
    w_w = u["w_w_meas_rad_s"]
    x_c = u["x_c_meas_mm"]
    prev = dw["pl_prev"]
    if dw["pl_age"] > 0:
        span = lit(p["dt_s"], dw["pl_age"]) * p["dt_s"]  # ticks since the last sample, in s
        if _jump(w_e, prev[0], p["w_e_rate_max_rad_s2"], span):
            det |= DET_TCU_RATE_W_E
        if _jump(w_c, prev[1], p["w_c_rate_max_rad_s2"], span):
            det |= DET_TCU_RATE_W_C
        if _jump(w_w, prev[2], p["w_w_rate_max_rad_s2"], span):
            det |= DET_TCU_RATE_W_W
        if _jump(x_c, prev[3], p["x_c_rate_max_mm_s"], span):
            det |= DET_TCU_RATE_X_C
    prev[0] = w_e
    prev[1] = w_c
    prev[2] = w_w
    prev[3] = x_c
    dw["pl_age"] = 1

    g = u["gear_meas"]
    if 1 <= g <= N_GEARS:
        w_expect = p["i_g"][g - 1] * p["i_d"] * w_w
        if abs(w_c - w_expect) > p["w_ratio_tol_rad_s"] + p["w_ratio_tol_rel"] * abs(w_expect):
            dw["pl_ratio_n"] += 1
        else:
            dw["pl_ratio_n"] = 0
    else:
        dw["pl_ratio_n"] = 0
    if dw["pl_ratio_n"] >= p["n_ratio_debounce"]:
        det |= DET_TCU_RATIO

    closed = x_c >= p["x_full_mm"] - p["x_lock_margin_mm"]
    if dw["phase"] == ENGAGED and closed and abs(w_e - w_c) > p["w_lock_check_rad_s"]:
        dw["pl_lock_n"] += 1
    else:
        dw["pl_lock_n"] = 0
    if dw["pl_lock_n"] >= p["n_lock_debounce"]:
        det |= DET_TCU_LOCK
    return det
