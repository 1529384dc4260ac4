"""Phase codes and the phase machine (Fig. 6 of the paper plus neutral, launch and SAFE).

| from | event (measured) | to |
|---|---|---|
| ENGAGED | accepted request for gear g != current (1..5) or 0 | SLIPPING_OPENING |
| ENGAGED | w_e < w_e_min + w_e_guard (no-kill guard) | SLIPPING_OPENING (to neutral) |
| SLIPPING_OPENING | the engine's torque faded (gear_cmd = 0 from then), then gear_meas == 0 | SYNCHRONIZATION, or NEUTRAL if the target is 0 |
| SLIPPING_OPENING | t > t_open_max + t_pull_max, the gear still in | GO_TO_SLIPPING in the old gear (SHIFT_ABORTED) |
| SYNCHRONIZATION | gear_meas == target | GO_TO_SLIPPING |
| SYNCHRONIZATION | t > t_sync_max | back to the old gear once, else NEUTRAL (SYNC_TIMEOUT) |
| GO_TO_SLIPPING | the bearing at the near end of the kiss belief's band and w_e - w_c >= w_slip_gts, or timeout; a launch also waits for the pedal | SLIPPING_CLOSING |
| SLIPPING_CLOSING | the disks felt and the low-passed abs(w_e - w_c) < w_lock_tol for n_lock_ticks | ENGAGED (kiss learning) |
| NEUTRAL | accepted request for gear g (launch from standstill, or rolling) | SYNCHRONIZATION |
| any | inputs invalid for n_fault_debounce ticks | SAFE (controller.safe) |

Requests are edge-triggered: the TCU acts on a gear request when it differs from the last one
it handled, so a refused request stays refused until the driver asks for something else.
"""
from blocks.codes import (  # noqa: F401  (re-exported: the phase codes belong to the phase machine)
    ENGAGED,
    GEAR_NONE,
    GO_TO_SLIPPING,
    N_GEARS,
    NEUTRAL,
    PHASE_NAMES,
    SAFE,
    SLIPPING_CLOSING,
    SLIPPING_OPENING,
    SYNCHRONIZATION,
)
from blocks.jit import njit, njit_inline
from controller.kiss import kiss_arm, kiss_learn
from controller.precision import lit
from controller.laws import approach_start_mm
from controller.status import (
    ST_GTS_TIMEOUT,
    ST_KISS_UPDATED,
    ST_NOKILL,
    ST_REFUSED_BUSY,
    ST_REFUSED_GEAR,
    ST_REFUSED_SPEED,
    ST_SHIFT_DONE,
    ST_SHIFT_STARTED,
    ST_SHIFT_ABORTED,
    ST_SYNC_TIMEOUT,
)


@njit
def enter_phase(p, dw, u, phase):
    """Switch to `phase` and set up its references; the laws do the bumpless part."""
    dw["phase"] = phase
    dw["k_phase"] = 0
    dw["entry"] = 1
    dw["c_model_on"] = 0  # only the closing, once the disks are felt, models the clutch's torque
    if phase == SYNCHRONIZATION:
        dw["w_e_slope_rad_s"] = dw["dw_e_ref_rad_s2"] * p["dt_s"]  # the tracker continues the reference
    elif phase == GO_TO_SLIPPING:
        kiss_arm(dw)
        dw["x_shift_kiss_mm"] = dw["x_kiss_est_mm"]
    elif phase == SLIPPING_CLOSING:
        dw["lock_count"] = 0
        dw["launch_giveup_k"] = -1
        dw["slip_lock_rad_s"] = dw["w_e_obs_rad_s"] - dw["w_c_obs_rad_s"]
    elif phase == ENGAGED:
        dw["gear"] = dw["target_gear"]
        dw["launch"] = 0
        dw["k_locked"] = 0
    elif phase == NEUTRAL:
        dw["w_e_slope_rad_s"] = dw["dw_e_ref_rad_s2"] * p["dt_s"]
        dw["gear"] = 0
        dw["target_gear"] = 0
        dw["launch"] = 0


@njit
def _accept(p, dw, u, r):
    """Decide on a new request r from ENGAGED or NEUTRAL; returns status bits."""
    if r == GEAR_NONE:
        return 0
    if r < 0 or r > N_GEARS:
        return ST_REFUSED_GEAR
    ph = dw["phase"]
    if ph == ENGAGED:
        if r == dw["gear"]:
            return 0
        if r != 0:
            w_new = p["i_tot"][r] * dw["w_w_obs_rad_s"]
            if w_new < p["w_e_shift_min_rad_s"] or w_new > p["w_e_shift_max_rad_s"]:
                return ST_REFUSED_SPEED
        dw["target_gear"] = r
        dw["gear_from"] = dw["gear"]
        dw["retry"] = 0
        enter_phase(p, dw, u, SLIPPING_OPENING)
        return ST_SHIFT_STARTED
    # NEUTRAL
    if r == 0:
        return 0
    w_new = p["i_tot"][r] * dw["w_w_obs_rad_s"]
    if w_new > p["w_e_shift_max_rad_s"]:
        return ST_REFUSED_SPEED
    if w_new < p["w_lock_min_rad_s"]:
        # too slow to lock at once: a launch (standing or rolling), only in the low gears
        if r > p["launch_gear_max"]:
            return ST_REFUSED_SPEED
        dw["launch"] = 1
    else:
        dw["launch"] = 0
    dw["target_gear"] = r
    dw["gear_from"] = 0
    dw["retry"] = 0
    enter_phase(p, dw, u, SYNCHRONIZATION)
    return ST_SHIFT_STARTED


@njit
def _opening_events(p, dw, u):
    if dw["open_stage"] == 2 and u["gear_meas"] == 0:
        if dw["target_gear"] == 0:
            enter_phase(p, dw, u, NEUTRAL)
            return ST_SHIFT_DONE
        enter_phase(p, dw, u, SYNCHRONIZATION)
    elif dw["k_phase"] >= p["n_open_max"] + p["n_pull_max"]:
        # the gear would not come out: give the driver back the old gear, clutch closing
        dw["target_gear"] = dw["gear"]
        enter_phase(p, dw, u, GO_TO_SLIPPING)
        return ST_SHIFT_ABORTED
    return 0


@njit
def _sync_events(p, dw, u):
    if u["gear_meas"] == dw["target_gear"]:
        enter_phase(p, dw, u, GO_TO_SLIPPING)
        return 0
    if dw["k_phase"] < p["n_sync_max"]:
        return 0
    back = dw["gear_from"]
    w_back = p["i_tot"][back] * dw["w_w_obs_rad_s"]
    if (dw["retry"] == 0 and back > 0 and back != dw["target_gear"]
            and p["w_e_shift_min_rad_s"] <= w_back <= p["w_e_shift_max_rad_s"]):
        dw["retry"] = 1
        dw["target_gear"] = back  # drive again in the gear that was in
        enter_phase(p, dw, u, SYNCHRONIZATION)
    else:
        enter_phase(p, dw, u, NEUTRAL)
    return ST_SYNC_TIMEOUT | ST_SHIFT_ABORTED


@njit
def _gts_events(p, dw, u):
    w_e = dw["w_e_obs_rad_s"]
    pedal_ok = dw["launch"] == 0 or u["pedal"] >= p["pedal_launch_min"]
    there = dw["x_c_ref_mm"] >= approach_start_mm(p, dw) - lit(w_e, 1e-9)
    slip_ok = w_e - dw["w_c_obs_rad_s"] >= p["w_slip_gts_rad_s"]
    late = dw["k_phase"] >= p["n_gts_max"]
    if pedal_ok and ((there and slip_ok) or late):
        enter_phase(p, dw, u, SLIPPING_CLOSING)
        return 0 if there and slip_ok else ST_GTS_TIMEOUT
    return 0


@njit
def _closing_events(p, dw, u):
    slip = dw["w_e_obs_rad_s"] - dw["w_c_obs_rad_s"]
    if (dw["launch"] != 0 and dw["launch_giveup_k"] >= 0 and dw["w_c_obs_rad_s"] < p["w_lock_min_rad_s"]
            and dw["k_phase"] >= dw["launch_giveup_k"] + p["n_pull_max"]):
        # a launch the car cannot make (laws.launch_hopeless), let go of: defined safe state,
        # neutral with the clutch open and the engine at idle; the driver asks again
        dw["target_gear"] = 0
        enter_phase(p, dw, u, NEUTRAL)
        return ST_SHIFT_ABORTED
    # lock-up: the slip, low-passed so that sensor noise cannot fool the band, within it
    # with the disks felt, for n_lock_ticks in a row
    dw["slip_lock_rad_s"] = p["a_lock"] * dw["slip_lock_rad_s"] + p["b_lock"] * slip
    if abs(dw["slip_lock_rad_s"]) < p["w_lock_tol_rad_s"] and dw["felt"] != 0:
        dw["lock_count"] += 1
    else:
        dw["lock_count"] = 0
    if dw["lock_count"] < p["n_lock_ticks"]:
        return 0
    st = ST_SHIFT_DONE
    if kiss_learn(p, dw):
        st |= ST_KISS_UPDATED
    dw["shift_count"] += 1
    enter_phase(p, dw, u, ENGAGED)
    return st


@njit_inline
def phase_update(p, dw, u):
    """Evaluate this tick's transitions (requests and measured events); returns status bits."""
    st = 0
    ph = dw["phase"]
    r = u["gear_request"]
    if r != dw["req_last"]:
        dw["req_last"] = r
        if ph == ENGAGED or ph == NEUTRAL:
            st |= _accept(p, dw, u, r)
            if st & ST_SHIFT_STARTED:
                return st
        elif r != GEAR_NONE and r != dw["target_gear"]:
            st |= ST_REFUSED_BUSY if 0 <= r <= N_GEARS else ST_REFUSED_GEAR
    if ph == ENGAGED:
        if dw["w_e_obs_rad_s"] < p["w_e_min_rad_s"] + p["w_e_guard_rad_s"]:
            dw["target_gear"] = 0
            enter_phase(p, dw, u, SLIPPING_OPENING)
            st |= ST_NOKILL
    elif ph == SLIPPING_OPENING:
        st |= _opening_events(p, dw, u)
    elif ph == SYNCHRONIZATION:
        st |= _sync_events(p, dw, u)
    elif ph == GO_TO_SLIPPING:
        st |= _gts_events(p, dw, u)
    elif ph == SLIPPING_CLOSING:
        st |= _closing_events(p, dw, u)
    return st
