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
  w_ratio_tol_rad_s + w_ratio_tol_rel i_g i_d |w_w| for n_ratio_debounce ticks in a row, and
  its integral over those ticks beyond what the halfshaft can wind: the residual is the twist
  rate seen from the clutch (times i), so its integral is the twist angle's change, at most
  i^2 T_ratio_wind / k_tw (phi_ratio_max_rad; a hill launch's lock-up unwinds 3-7 rad in
  1st gear for 50-105 ms at 60-120 rad/s). A wrong reading runs past it: bound
  max(n_ratio_debounce ticks, phi_ratio_max / its error) after the residual leaves the
  tolerance (an 80 rad/s offset, measured in `upshifts`: 111 ms in 1st, 50 ms in 2nd and above).
- lock (tcu.lock): ENGAGED with the bearing within x_lock_margin_mm of x_full (the clutch
  closed), |w_e - w_c| above w_lock_check_rad_s for n_lock_debounce ticks in a row; bound:
  n_lock_debounce ticks.
- frozen (tcu.frozen_w_c): a stuck or frozen clutch-speed reading, where the physics says the
  shaft moves. A moving shaft changes a quantised reading (noise only makes it change more),
  so the check asks for the reading unchanged to the bit for n_frozen ticks in a row and,
  since its last change, (a) in gear: i_g i_d times the wheel speed reading moved by more
  than w_frozen_rad_s (the ratio check's tolerance is wide, for wind-up: a stuck
  reading takes it hundreds of ms to leave), or (b) synchronizing: the cone's torque request
  at least T_frozen_nm on each of those ticks (T_frozen over J_c moves any shaft of the plant
  table by more than a reading's step in fewer). Cruising at a steady speed, or in neutral with the cone off, a frozen reading is
  not visible and is not claimed. Bound: n_frozen ticks in synchronization; in gear, the
  time the wheels take to move w_frozen / (i_g i_d).

Ranges (tcu.range) are controller.safe.inputs_plausible; the gear report (tcu.gear) is the
TCU step's. Thresholds are parameters (controller.params) sized from the fault-free built-in
and robust-* scenarios, with their noise, lag and ratio errors (tests/controller).
Ticks with `inputs_valid == 0` are skipped: stale values prove nothing, and the next rate check
spans the gap.
"""
from blocks.codes import ENGAGED, N_GEARS, SYNCHRONIZATION
from blocks.detectors import (
    DET_TCU_FROZEN_W_C,
    DET_TCU_LOCK,
    DET_TCU_RATE_W_C,
    DET_TCU_RATE_W_E,
    DET_TCU_RATE_W_W,
    DET_TCU_RATE_X_C,
    DET_TCU_RATIO,
)
from blocks.jit import njit, njit_inline
from controller.precision import lit
from controller.saturation import clamp


@njit
def plausibility_reset(dw):
    dw["pl_age"] = 0
    dw["pl_ratio_n"] = 0
    dw["pl_ratio_phi_rad"] = 0.0
    dw["pl_lock_n"] = 0
    dw["pl_frz_ww_rad_s"] = 0.0
    dw["pl_frz_gear"] = -1
    dw["pl_frz_n"] = 0
    dw["pl_frz_sync_n"] = 0


@njit_inline
def _frozen_w_c(p, dw, w_c, prev_w_c, w_w, g, fresh):
    """tcu.frozen_w_c's bit this tick (the module docstring): `prev_w_c` the last valid
    reading, `fresh` whether there was one, `w_w` the wheel speed reading. Raw, not the
    observer's: its lag moves on after the wheels stop (a car braking to rest, its shaft
    reading 0). The ratio times the wheel reading's noise matters only with the clutch
    reading's noise below its step: a noisier one never repeats n_frozen times."""
    if not fresh or w_c != prev_w_c or dw["pl_frz_gear"] != g:
        dw["pl_frz_gear"] = g
        dw["pl_frz_n"] = 0
        dw["pl_frz_sync_n"] = 0
        return 0
    dw["pl_frz_n"] += 1
    if dw["pl_frz_n"] == 1:  # the wheels' reading when the clutch's stopped changing
        dw["pl_frz_ww_rad_s"] = w_w
    if dw["phase"] == SYNCHRONIZATION and dw["T_s_ref_nm"] >= p["T_frozen_nm"]:
        dw["pl_frz_sync_n"] += 1
    else:
        dw["pl_frz_sync_n"] = 0
    if dw["pl_frz_sync_n"] >= p["n_frozen"]:
        return DET_TCU_FROZEN_W_C
    if (dw["pl_frz_n"] >= p["n_frozen"] and 1 <= g <= N_GEARS
            and abs(p["i_g"][g - 1] * p["i_d"] * (w_w - dw["pl_frz_ww_rad_s"])) > p["w_frozen_rad_s"]):
        return DET_TCU_FROZEN_W_C
    return 0


@njit_inline
def _ratio(p, dw, w_c, w_w, g):
    """tcu.ratio's bit this tick (the module docstring)."""
    if 1 <= g <= N_GEARS:
        w_expect = p["i_g"][g - 1] * p["i_d"] * w_w
        r = w_c - w_expect
        if abs(r) > p["w_ratio_tol_rad_s"] + p["w_ratio_tol_rel"] * abs(w_expect):
            dw["pl_ratio_n"] += 1
            # held within twice the allowance: past it the check fires anyway, and the state
            # keeps a range (a persistent offset would grow it for ever)
            cap = lit(r, 2.0) * p["phi_ratio_max_rad"][g]
            dw["pl_ratio_phi_rad"] = clamp(dw["pl_ratio_phi_rad"] + r * p["dt_s"], -cap, cap)
        else:
            dw["pl_ratio_n"] = 0
            dw["pl_ratio_phi_rad"] = lit(r, 0.0)
    else:
        dw["pl_ratio_n"] = 0
        dw["pl_ratio_phi_rad"] = lit(w_c, 0.0)
        return 0
    if dw["pl_ratio_n"] >= p["n_ratio_debounce"] and abs(dw["pl_ratio_phi_rad"]) > p["phi_ratio_max_rad"][g]:
        return DET_TCU_RATIO
    return 0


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
    g = u["gear_meas"]
    det |= _frozen_w_c(p, dw, w_c, prev[1], w_w, g, dw["pl_age"] > 0)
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

    det |= _ratio(p, dw, w_c, w_w, g)

    closed = x_c >= p["x_full_mm"] - p["x_lock_margin_mm"]
    if dw["phase"] == ENGAGED and closed and abs(w_e - w_c) > p["w_lock_check_rad_s"]:
        dw["pl_lock_n"] += 1
    else:
        dw["pl_lock_n"] = 0
    if dw["pl_lock_n"] >= p["n_lock_debounce"]:
        det |= DET_TCU_LOCK
    return det
