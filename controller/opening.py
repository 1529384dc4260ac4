"""Slipping-opening (Section IV-C, Fig. 6): the torque fade through the slipping clutch, then
the gear pull.

The car feels the clutch's torque: while the clutch slips its side of the driveline is the
tiny J_c and the halfshaft's mode is overdamped, so a capacity that falls at the jerk-sized
rate (`T_rate_nm_s`) gives the car that jerk and no more; a fade of the engine's torque through
the locked clutch would excite the locked driveline's first mode (30-40 % overshoot in 1st and
2nd, controller.design.mode_overshoot). So:

- stage 0: the clutch's capacity plan T_c_ref starts above what the clutch holds by
  T_open_margin plus what the kiss belief's band can take off it (k_lin kiss_unc), falls at
  three times the jerk-sized rate down to what it holds, then at the jerk-sized rate to zero;
  the bearing follows it through the nominal curve from the kiss belief. The clutch breaks
  loose where the capacity meets what it holds and the car's torque falls with the capacity.
  The engine keeps the clutch slipping by s_open_rad_s: its request is the capacity plus
  J_e (a_c + b_s (s_open - s)) plus an integral of that slip error (what the clutch holds
  beyond its plan: the characteristic's error), never above its request before the shift
  (until the clutch breaks loose the car feels the engine);
- stage 1, the capacity at zero and the engine giving no more than T_open_th beyond it (the
  clutch holds nothing): the gear is pulled (the gearbox takes t_disengage_s) and the bearing
  goes to park at the actuator's rate. The phase machine starts the synchronization when the
  gearbox reports neutral.

`t_open_max_s` bounds the fade: then stage 1 starts whatever the torques say (ST_OPEN_TIMEOUT).
"""
from blocks.jit import njit
from controller.clutch_model import offset_mm
from controller.laws import loop_info, park_mm
from controller.precision import lit
from controller.saturation import clamp, rate_limit
from controller.status import ST_OPEN_TIMEOUT


@njit
def _capacity(p, dw, g, T_hold):
    """The clutch's capacity plan one tick on: fast while surely above `T_hold` (N m, what the
    clutch holds), then at the jerk-sized rate, down to zero."""
    zero = lit(T_hold, 0.0)
    rate = p["T_rate_nm_s"][g] * p["dt_s"]
    cap = dw["T_c_ref_nm"]
    fast = cap > T_hold + p["T_open_margin_nm"] + p["k_lin_nm_mm"] * dw["kiss_unc_mm"]
    cap = rate_limit(cap, zero, lit(rate, 3.0) * rate if fast else rate)
    dw["T_c_ref_nm"] = cap
    return cap


@njit
def _engine_slipping(p, dw, cap, s):
    """The engine's request that keeps the clutch slipping by s_open: the capacity, the clutch
    shaft's acceleration and a PI on the slip, at most its request before the shift."""
    e = p["s_open_rad_s"] - s
    kp = p["J_e"] * p["b_s_1_s"]
    ff = cap + p["J_e"] * dw["a_c_rad_s2"]
    hi = dw["T_e_hold_nm"]
    T, i = _pi_open(p, kp, e, ff, dw["i_open"], hi)
    loop_info(dw, 0, kp * e, dw["i_open"], ff, T)
    dw["i_open"] = i
    dw["T_e_ref_nm"] = T
    return T - cap


@njit
def _pi_open(p, kp, e, ff, integ, hi):
    """The opening's slip PI: output within [T_e_min, hi], its integral (what the clutch holds
    beyond the plan) only where the output is free (conditional integration)."""
    u = ff + kp * e + integ
    d = p["ki_open_dt"] * e
    zero = lit(e, 0.0)
    if u > hi:
        u = hi
        if d > zero:
            d = zero
    elif u < p["T_e_min_nm"]:
        u = p["T_e_min_nm"]
        if d < zero:
            d = zero
    return u, clamp(integ + d, -p["i3_lim"], p["i3_lim"])


@njit
def law_opening(p, dw, u, entry):
    g = dw["gear"]
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    zero = lit(T_hat, 0.0)
    if entry:
        dw["open_stage"] = 0
        dw["T_e_hold_nm"] = dw["T_e_ref_nm"]
        dw["i_open"] = zero
        held = T_hat if T_hat > zero else zero
        dw["T_c_ref_nm"] = held + p["T_open_margin_nm"] + p["k_lin_nm_mm"] * dw["kiss_unc_mm"]
    # until the clutch breaks loose the car feels the engine: its torque fades at the locked
    # driveline's jerk-sized rate meanwhile
    dw["T_e_hold_nm"] = rate_limit(dw["T_e_hold_nm"], p["T_open_target_nm"], p["T_fade_rate_nm_s"][g] * p["dt_s"])
    held = T_hat - p["J_e"] * dw["a_e_rad_s2"]
    cap = _capacity(p, dw, g, held if held > zero else zero)
    beyond = _engine_slipping(p, dw, cap, dw["obs_we"] - dw["obs_wc"])
    late = dw["k_phase"] >= p["n_open_max"]
    if dw["open_stage"] == 0 and ((cap <= zero and beyond < p["T_open_th_nm"]) or late):
        dw["open_stage"] = 1
    if dw["open_stage"] == 0:
        goal = dw["x_kiss_est_mm"] + offset_mm(p, cap)
    else:
        goal = park_mm(p, dw)
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], clamp(goal, zero, p["x_full_mm"]), p["x_step_mm"])
    dw["T_s_ref_nm"] = 0.0
    dw["w_e_ref_rad_s"] = dw["obs_wc"] + p["s_open_rad_s"]
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    dw["gear_cmd"] = 0 if dw["open_stage"] == 1 else g
    return ST_OPEN_TIMEOUT if dw["k_phase"] == p["n_open_max"] else 0
