"""Input checks and the SAFE fallback.

An input tick is bad when `inputs_valid == 0` (the HIL layer saw a timeout, a bad CRC or a
stale counter) or when a value is non-finite or outside its physical range. For the first
n_fault_debounce - 1 bad ticks the TCU holds its last commands and freezes its states (the
plant's zero-order hold would do the same with a lost frame). After that it enters SAFE:

- from ENGAGED (mode HOLD): stay in the gear, close the clutch fully, torque request ramps to
  the pedal map of the last good pedal, limited to T_safe_max (limp home);
- from any other phase (mode OPEN: a shift was running, or neutral): abort the shift, open the
  clutch at the actuator rate, no synchronizer torque, torque request to T_safe_open (the
  engine ECU's idle governor holds the engine), and pull the gear out after t_safe_open.

SAFE is left after n_recover good ticks in a row: to ENGAGED if a gear is in and the clutch is
locked by measurement (abs(w_e - w_c) < w_lock_tol), otherwise to NEUTRAL.
"""

from blocks.codes import N_GEARS
from blocks.jit import njit
from controller.laws import pedal_torque_nm
from controller.precision import lit
from controller.saturation import rate_limit

SAFE_HOLD = 1
SAFE_OPEN = 2

# plausibility ranges of the inputs (physical, not tunable: a sensor outside them is broken)
W_MAX_RAD_S = 2000.0
X_LO_MM = -1.0
X_HI_MM = 20.0
T_ABS_MAX_NM = 2000.0
PEDAL_LO = -0.05
PEDAL_HI = 1.05


@njit
def _in(v, lo, hi):
    # NaN fails every comparison and the bounds are finite (so +-inf fall outside): no
    # isfinite needed, which is a test of its own on every input every tick
    return lit(v, lo) <= v <= lit(v, hi)


@njit
def inputs_plausible(u):
    """1 if every input value is finite and within its physical range."""
    ok = (_in(u["w_e_meas_rad_s"], -W_MAX_RAD_S, W_MAX_RAD_S)
          and _in(u["w_c_meas_rad_s"], -W_MAX_RAD_S, W_MAX_RAD_S)
          and _in(u["w_w_meas_rad_s"], -W_MAX_RAD_S, W_MAX_RAD_S)
          and _in(u["x_c_meas_mm"], X_LO_MM, X_HI_MM)
          and _in(u["T_e_est_nm"], -T_ABS_MAX_NM, T_ABS_MAX_NM)
          and _in(u["pedal"], PEDAL_LO, PEDAL_HI)
          and 0 <= u["gear_meas"] <= N_GEARS)
    return 1 if ok else 0


@njit
def safe_enter(p, dw, from_phase):
    dw["safe_mode"] = SAFE_HOLD if from_phase == 0 else SAFE_OPEN
    dw["k_safe"] = 0
    dw["good_count"] = 0


@njit
def law_safe(p, dw):
    """SAFE commands from the held state only (no fresh input is trusted)."""
    if dw["safe_mode"] == SAFE_HOLD:
        T = pedal_torque_nm(p, dw["pedal_last"])
        if T > p["T_safe_max_nm"]:
            T = p["T_safe_max_nm"]
        dw["T_e_ref_nm"] = rate_limit(dw["T_e_ref_nm"], T, p["T_e_step_nm"])
        dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], p["x_full_mm"], p["x_close_step_mm"])
        dw["gear_cmd"] = dw["gear"]
    else:
        dw["T_e_ref_nm"] = rate_limit(dw["T_e_ref_nm"], p["T_safe_open_nm"], p["T_e_step_nm"])
        dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], lit(p["x_step_mm"], 0.0), p["x_step_mm"])
        if dw["k_safe"] >= p["n_safe_open"]:
            dw["gear_cmd"] = 0
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["k_safe"] += 1
