"""The TCU block: the five-phase gearshift controller of Glielmo et al. (2006) at 1 kHz.

Records (numpy structured, `blocks.params.state_record`):
- parameters `p`: `make_tcu_params(overrides=None, where="")` validates the overrides against
  `controller.params.TCU` (ParamError with `where` in front of the message) and fills the
  derived constants (`tcu_init`). Read `p["name"]`.
- states `TCU_DW`, inputs `TCU_U`, outputs `TCU_Y` (field lists below).

Functions (all jitted with `blocks.jit.njit`):
- `tcu_init(p)`: derived constants into `p` (per-gear gains, filter coefficients, tick counts,
  the inverse clutch map). `make_tcu_params` calls it.
- `tcu_reset(p, dw, y, gear)`: start in `gear` 1..5 (ENGAGED, clutch closed) or 0 (NEUTRAL,
  clutch open at standstill); the kiss estimate starts at `p["x_kiss_init_mm"]`. The first
  step then starts its filters and commands from the measurements it gets (bumpless start:
  the torque request ramps from the ECU's reported torque).
- `tcu_reset_kiss(p, dw, x_kiss_mm)`: replace the kiss estimate and forget learned samples.
- `tcu_step(p, dw, u, y) -> status`: one tick. Never raises, never allocates; `status` bits
  are `controller.status.ST_*`, also in `y["status"]`; `y["fault_flags"]` has `FLT_*`.

The TCU sees only TCU_U: measured speeds, measured bearing position, the ECU's torque
estimate, the gear the gearbox reports, the pedal and the driver's gear request.
"""
from __future__ import annotations

import numpy as np

from blocks.detectors import DET_TCU_GEAR, DET_TCU_RANGE
from blocks.jit import njit, njit_inline
from blocks.params import state_record
from controller.design import tcu_design
from controller.engine_lag import engine_lag_reset, engine_lag_step, leads
from controller.estimator import estimator_reset, estimator_step
from controller.kiss import kiss_reset
from controller.closing import law_approach, law_closing
from controller.laws import law_engaged, law_neutral
from controller.opening import law_opening
from controller.synchro import law_synchronization
from controller.params import KISS_BUF, N_GEARS, check_tcu_params
from controller.plausibility import plausibility_reset, plausibility_step
from controller.phases import (
    ENGAGED,
    GEAR_NONE,
    GO_TO_SLIPPING,
    NEUTRAL,
    SAFE,
    SLIPPING_CLOSING,
    SLIPPING_OPENING,
    SYNCHRONIZATION,
    enter_phase,
    phase_update,
)
from controller.safe import inputs_plausible, law_safe, safe_enter
from controller.precision import lit
from controller.saturation import clamp
from controller.status import (
    FLT_GEAR_MISMATCH,
    FLT_INPUT_IMPLAUSIBLE,
    FLT_INPUT_INVALID,
    FLT_SAFE_LATCHED,
    ST_INPUT_HOLD,
    ST_SAFE,
)

F = np.float64
I = np.int64

TCU_U = np.dtype([
    ("w_e_meas_rad_s", F),   # engine speed sensor
    ("w_c_meas_rad_s", F),   # clutch (gearbox input shaft) speed sensor
    ("w_w_meas_rad_s", F),   # wheel speed sensor
    ("x_c_meas_mm", F),      # bearing position sensor, 0 = open
    ("T_e_est_nm", F),       # engine torque as the ECU reports it
    ("gear_meas", I),        # gear the gearbox reports, 0 = neutral
    ("pedal", F),            # accelerator pedal 0..1
    ("gear_request", I),     # driver's desired gear 0..5, 7 = no request
    ("inputs_valid", I),     # 1 = all frames fresh and good
])

TCU_Y = np.dtype([
    ("T_e_ref_nm", F),       # engine torque request
    ("x_c_ref_mm", F),       # bearing position request, 0 = open .. x_full = closed
    ("T_s_ref_nm", F),       # synchronizer torque magnitude request, >= 0
    ("gear_cmd", I),         # gear the gearbox actuator should be in
    ("phase", I),            # controller.phases code
    ("target_gear", I),      # gear being shifted to (or held)
    ("w_e_ref_rad_s", F),    # engine speed reference (measured value while engaged)
    ("w_c_ref_rad_s", F),    # clutch speed reference (measured value outside sync/closing)
    ("T_c_hat_nm", F),       # clutch torque estimate, eq. (7)
    ("x_kiss_est_mm", F),    # kiss-point estimate
    ("status", I),           # ST_* bits of this tick
    ("fault_flags", I),      # FLT_* bits
    ("T_c_ref_nm", F),       # clutch torque reference (slipping-closing; Tc_hat while engaged, 0 otherwise)
    ("shift_count", I),      # completed lock-ups since reset
    ("loop_info", F, (3, 4)),  # controller.laws.LOOPS x (P, I, FF, limit): what each loop did this tick
    ("detectors", I),        # blocks.detectors DET_TCU_* bits active this tick
    ("gear", I),             # gear the TCU believes engaged (0 neutral)
])

TCU_DW = np.dtype([
    # the phase machine
    ("phase", I), ("k_phase", I), ("entry", I), ("first", I),
    ("gear", I), ("target_gear", I), ("gear_cmd", I), ("req_last", I), ("launch", I),
    ("gear_from", I), ("retry", I), ("shift_count", I), ("open_stage", I), ("k_faded", I), ("sync_approach", I), ("sync_released", I),
    ("lock_count", I), ("k_there", I), ("slip_lock_rad_s", F), ("launch_giveup_k", I), ("k_locked", I), ("felt", I),
    ("loop_info", F, (3, 4)),  # per loop (C3, clutch torque, synchronizer): P, I, FF, limit; zero while inactive
    # integrators: C3's, and the landing's of the slip rate's error (N m)
    ("i3", F), ("i_land_nm", F),
    # estimator states and estimates
    ("w_e_obs_rad_s", F), ("a_e_dist_rad_s2", F), ("w_c_obs_rad_s", F), ("a_c_dist_rad_s2", F), ("w_w_obs_rad_s", F), ("a_w_obs_rad_s2", F),
    ("bias_nm", F), ("bias0_nm", F), ("bias1", F), ("bias_acc", F, (5,)),
    ("c_model_on", I), ("c_model_was", I), ("T_c_model_nm", F),  # the observers' known clutch torque
    ("T_c_hat_nm", F), ("x_c_lp_mm", F), ("a_c_rad_s2", F), ("a_e_rad_s2", F),
    # the engine's lag (controller.engine_lag): learned per direction, its model, the request sent
    ("tau_e_hat_s", F, (2,)), ("T_e_model_nm", F), ("T_e_sent_nm", F),
    # last commands and references (bumpless transfer starts from these)
    ("T_e_ref_nm", F), ("x_c_ref_mm", F), ("T_s_ref_nm", F), ("T_c_ref_nm", F),
    ("w_e_ref_rad_s", F), ("w_c_ref_rad_s", F), ("w_e_slope_rad_s", F), ("dw_e_ref_rad_s2", F),
    # torque ramps and the closing's plan
    ("T_e_slope_nm", F), ("T_c_plan_nm", F), ("T_c_plan_slope_nm", F), ("T_hill_nm", F), ("s_hold_now_rad_s", F),
    ("x_slow_mm", F), ("x_shift_kiss_mm", F), ("sync_dir", F),
    # kiss-point learning
    ("x_kiss_est_mm", F), ("kiss_unc_mm", F), ("kiss_base_nm", F), ("kiss_detected", I), ("kiss_run", I), ("kiss_cand_mm", F),
    ("kiss_sample_mm", F), ("kiss_buf", F, (KISS_BUF,)), ("kiss_n", I), ("kiss_head", I),
    # input faults and SAFE
    ("bad_count", I), ("good_count", I), ("safe_mode", I), ("k_safe", I), ("pedal_last", F),
    ("fault_latched", I), ("detectors", I),
    # plausibility (controller.plausibility): last valid speeds and bearing, ticks since, debounces,
    # and the frozen clutch-speed check's wheel speed and gear at the reading's last change
    ("pl_prev", F, (4,)), ("pl_age", I), ("pl_ratio_n", I), ("pl_ratio_phi_rad", F), ("pl_lock_n", I),
    ("pl_frz_ww_rad_s", F), ("pl_frz_gear", I), ("pl_frz_n", I), ("pl_frz_sync_n", I),
])


@njit
def tcu_init(p):
    """Derived constants of the TCU parameter record (runs once, outside the 1 kHz path)."""
    tcu_design(p)


def make_tcu_params(overrides: dict | None = None, where: str = ""):
    """A validated TCU parameter record with its derived constants.

    `overrides` maps parameter names of `controller.params.TCU` to values; unknown names, wrong
    shapes and out-of-range values raise `blocks.params.ParamError` prefixed with `where`
    (`controller.params.check_tcu_params`, numba-free)."""
    p = check_tcu_params(overrides, where)
    tcu_init(p)
    return p


def new_tcu_records():
    """(dw, u, y) zeroed records."""
    return state_record(TCU_DW), state_record(TCU_U), state_record(TCU_Y)


@njit
def tcu_reset_kiss(p, dw, x_kiss_mm):
    kiss_reset(p, dw, x_kiss_mm)


@njit
def tcu_reset(p, dw, y, gear):
    """Start engaged in `gear` (1..5) or in neutral at standstill (0; other values: neutral)."""
    g = gear if 1 <= gear <= N_GEARS else 0
    dw["gear"] = g
    dw["target_gear"] = g
    dw["gear_cmd"] = g
    dw["phase"] = ENGAGED if g > 0 else NEUTRAL
    dw["k_phase"] = 0
    dw["entry"] = 1
    dw["first"] = 1
    dw["req_last"] = GEAR_NONE
    dw["launch"] = 0
    dw["lock_count"] = 0
    dw["shift_count"] = 0
    dw["i3"] = 0.0
    dw["i_land_nm"] = 0.0
    dw["T_e_ref_nm"] = 0.0
    zero = lit(p["x_full_mm"], 0.0)
    dw["x_c_ref_mm"] = p["x_full_mm"] if g > 0 else zero
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["w_e_ref_rad_s"] = 0.0
    dw["w_c_ref_rad_s"] = 0.0
    dw["dw_e_ref_rad_s2"] = 0.0
    dw["w_e_slope_rad_s"] = 0.0
    dw["bad_count"] = 0
    dw["good_count"] = 0
    dw["safe_mode"] = 0
    dw["k_safe"] = 0
    dw["pedal_last"] = 0.0
    dw["fault_latched"] = 0
    dw["detectors"] = 0
    plausibility_reset(dw)
    kiss_reset(p, dw, p["x_kiss_init_mm"])
    estimator_reset(p, dw, zero, zero, zero, dw["x_c_ref_mm"], zero)
    engine_lag_reset(p, dw)
    _outputs(p, dw, y, 0, 0)


@njit
def _first_tick(p, dw, u):
    """Filters and commands start from the measurements: nothing jumps on the first tick."""
    estimator_reset(p, dw, u["w_e_meas_rad_s"], u["w_c_meas_rad_s"], u["T_e_est_nm"], u["x_c_meas_mm"], u["w_w_meas_rad_s"])
    dw["T_e_ref_nm"] = clamp(u["T_e_est_nm"], p["T_e_min_nm"], p["T_e_max_nm"])
    dw["T_e_model_nm"] = dw["T_e_ref_nm"]
    dw["T_e_sent_nm"] = dw["T_e_ref_nm"]
    dw["x_c_ref_mm"] = clamp(u["x_c_meas_mm"], lit(p["x_full_mm"], 0.0), p["x_full_mm"])
    dw["w_e_ref_rad_s"] = u["w_e_meas_rad_s"]
    dw["w_c_ref_rad_s"] = u["w_c_meas_rad_s"]
    dw["pedal_last"] = u["pedal"]
    dw["first"] = 0


@njit_inline
def _run_law(p, dw, u):
    ph = dw["phase"]
    entry = dw["entry"] != 0
    if ph == ENGAGED:
        st = law_engaged(p, dw, u, entry)
    elif ph == SLIPPING_OPENING:
        st = law_opening(p, dw, u, entry)
    elif ph == SYNCHRONIZATION:
        st = law_synchronization(p, dw, u, entry)
    elif ph == GO_TO_SLIPPING:
        st = law_approach(p, dw, u, entry)
    elif ph == SLIPPING_CLOSING:
        st = law_closing(p, dw, u, entry)
    else:
        st = law_neutral(p, dw, u, entry)
    dw["entry"] = 0
    dw["k_phase"] += 1
    return st


@njit
def _outputs(p, dw, y, status, faults):
    """Copy the commands out, each within its bounds (the last line of defence)."""
    y["T_e_ref_nm"] = clamp(dw["T_e_sent_nm"], p["T_e_min_nm"], p["T_e_max_nm"])
    zero = lit(p["x_full_mm"], 0.0)
    y["x_c_ref_mm"] = clamp(dw["x_c_ref_mm"], zero, p["x_full_mm"])
    y["T_s_ref_nm"] = clamp(dw["T_s_ref_nm"], zero, p["T_s_max_nm"])
    g = dw["gear_cmd"]
    y["gear_cmd"] = g if 0 <= g <= N_GEARS else 0
    y["phase"] = dw["phase"]
    y["target_gear"] = dw["target_gear"]
    y["w_e_ref_rad_s"] = dw["w_e_ref_rad_s"]
    y["w_c_ref_rad_s"] = dw["w_c_ref_rad_s"]
    y["T_c_hat_nm"] = dw["T_c_hat_nm"]
    y["x_kiss_est_mm"] = dw["x_kiss_est_mm"]
    y["T_c_ref_nm"] = dw["T_c_ref_nm"]
    y["shift_count"] = dw["shift_count"]
    for r in range(3):
        for c in range(4):
            y["loop_info"][r, c] = dw["loop_info"][r, c]
            dw["loop_info"][r, c] = 0.0  # a loop that does not run next tick reads zero
    y["status"] = status
    y["fault_flags"] = faults
    y["detectors"] = dw["detectors"]
    y["gear"] = dw["gear"]


@njit
def tcu_step(p, dw, u, y):
    """One 1 ms tick of the TCU: inputs `u` -> commands `y`. Returns the status bits."""
    st = 0
    faults = 0
    good = u["inputs_valid"] != 0
    if not good:
        faults |= FLT_INPUT_INVALID
    dw["detectors"] = 0
    if inputs_plausible(u) == 0:
        faults |= FLT_INPUT_IMPLAUSIBLE
        dw["detectors"] |= DET_TCU_RANGE
        good = False
    implausible = plausibility_step(p, dw, u)
    if implausible != 0:
        dw["detectors"] |= implausible
        faults |= FLT_INPUT_IMPLAUSIBLE
        good = False

    if not good:
        dw["bad_count"] += 1
        dw["good_count"] = 0
        if dw["phase"] != SAFE:
            if dw["bad_count"] < p["n_fault_debounce"] or dw["first"] != 0:
                # hold: states frozen, last commands repeated
                st |= ST_INPUT_HOLD
                _outputs(p, dw, y, st, faults | (FLT_SAFE_LATCHED if dw["fault_latched"] else 0))
                return st
            safe_enter(p, dw, dw["phase"])
            dw["phase"] = SAFE
            dw["fault_latched"] = 1
        law_safe(p, dw)
        dw["T_e_sent_nm"] = dw["T_e_ref_nm"]
        st |= ST_SAFE
        _outputs(p, dw, y, st, faults | FLT_SAFE_LATCHED)
        return st

    dw["bad_count"] = 0
    if dw["first"] != 0:
        _first_tick(p, dw, u)
    dw["pedal_last"] = u["pedal"]
    estimator_step(p, dw, u["w_e_meas_rad_s"], u["w_c_meas_rad_s"], u["T_e_est_nm"], u["x_c_meas_mm"], u["w_w_meas_rad_s"])

    if dw["phase"] == SAFE:
        dw["good_count"] += 1
        if dw["good_count"] < p["n_recover"]:
            law_safe(p, dw)
            engine_lag_step(p, dw, u["T_e_est_nm"] - dw["bias_nm"], False)
            st |= ST_SAFE
            _outputs(p, dw, y, st, faults | FLT_SAFE_LATCHED)
            return st
        _leave_safe(p, dw, u)

    st |= phase_update(p, dw, u)
    st |= _run_law(p, dw, u)
    engine_lag_step(p, dw, u["T_e_est_nm"] - dw["bias_nm"], leads(dw["phase"]))
    if dw["phase"] == ENGAGED and u["gear_meas"] != dw["gear"]:
        faults |= FLT_GEAR_MISMATCH
        dw["detectors"] |= DET_TCU_GEAR
    _outputs(p, dw, y, st, faults)
    return st


@njit
def _leave_safe(p, dw, u):
    dw["fault_latched"] = 0
    g = u["gear_meas"]
    locked = abs(u["w_e_meas_rad_s"] - u["w_c_meas_rad_s"]) < p["w_lock_tol_rad_s"]
    # the driver's request is a standing wish, and n_recover good ticks make it trustworthy
    # again: the next tick acts on it as on a new one (ENGAGED in that gear: nothing to do;
    # NEUTRAL while rolling: the gear is engaged, if its engine speed is in range), so a fault
    # mid-shift does not leave the car in neutral with the driver asking for a gear
    dw["req_last"] = GEAR_NONE
    if g > 0 and locked and u["x_c_meas_mm"] > dw["x_kiss_est_mm"]:
        dw["target_gear"] = g
        enter_phase(p, dw, u, ENGAGED)
    else:
        dw["target_gear"] = 0
        dw["w_e_ref_rad_s"] = u["w_e_meas_rad_s"]
        dw["dw_e_ref_rad_s2"] = 0.0
        enter_phase(p, dw, u, NEUTRAL)
