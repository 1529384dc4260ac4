"""Slipping-opening: the torque fade with the clutch's release overlapped, then the gear pull.

The paper fades the torque through the clutch; ours fades it through the engine, whose torque
the car feels through the locked clutch and driveline:

- stage 0 (fade): the engine's torque request ramps to T_open_target at the rate that gives
  the shift program's jerk through the locked driveline (`T_fade_rate_nm_s`, S-shaped within
  t_T_smooth), and the bearing follows the transmitted torque down to just above what holds
  it (the engine's torque as the TCU believes it plus T_open_margin): the release overlaps the
  fade, so the clutch is at the kiss point when the torque is gone;
- stage 1, once the engine's torque (its ECU estimate less the learned bias) and its request
  are both within T_open_th of T_open_target: the clutch still carries the engine's inertia as
  the car's acceleration fades, so its capacity comes down at the jerk-sized rate through the
  nominal slope, to the kiss belief;
- stage 2, the capacity at zero (the bearing's reference at the kiss belief): the bearing
  goes to park at the actuator's rate. The gear is commanded out t_fork_s before the capacity
  is expected at zero (the torque left over the jerk-sized rate): the gearbox lets it out once
  its fork has pushed that long, unloaded. The phase machine starts
  the synchronization when the gearbox reports neutral.

`t_open_max_s` bounds the fade: then stage 1 starts whatever the torque says (ST_OPEN_TIMEOUT).
"""
from blocks.jit import njit
from controller.clutch_model import offset_mm
from controller.laws import park_mm, torque_ramp
from controller.precision import lit
from controller.saturation import clamp, rate_limit
from controller.status import ST_OPEN_TIMEOUT


@njit
def law_opening(p, dw, u, entry):
    g = dw["gear"]
    if entry:
        dw["open_stage"] = 0
        dw["k_faded"] = 0
        dw["T_e_slope_nm"] = 0.0
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    torque_ramp(p, dw, p["T_open_target_nm"], p["T_fade_rate_nm_s"][g], p["T_fade_slope_step"][g])
    # faded when the request is there and the engine's torque as the TCU believes it follows;
    # a belief off by the ECU estimate's bias (not learned yet) or a lagging engine: then the
    # capacity's ramp from what the clutch is believed to hold lets the rest slip at the
    # jerk-sized rate, t_T_smooth after the request got there
    there = abs(dw["T_e_ref_nm"] - p["T_open_target_nm"]) < p["T_open_th_nm"]
    if not there:
        dw["k_faded"] = 0
    else:
        dw["k_faded"] += 1
    faded = there and (abs(T_hat - p["T_open_target_nm"]) < p["T_open_th_nm"] or dw["k_faded"] >= p["n_T_smooth"])
    late = dw["k_phase"] >= p["n_open_max"]
    if dw["open_stage"] == 0 and (faded or late):
        dw["open_stage"] = 1
    if dw["open_stage"] == 1 and (dw["T_c_ref_nm"] <= lit(T_hat, 0.0) or late):
        dw["open_stage"] = 2
    zero = lit(T_hat, 0.0)
    if dw["open_stage"] == 0:
        # what the engine still gives, with margin: the clutch stays locked
        cap = abs(T_hat) + p["T_open_margin_nm"]
        goal = dw["x_kiss_est_mm"] + offset_mm(p, cap)
        dw["T_c_ref_nm"] = cap
    elif dw["open_stage"] == 1:
        # the clutch still carries the engine's inertia as the car's acceleration fades: its
        # capacity comes down at the jerk-sized rate, through the nominal curve, to the kiss belief
        cap = rate_limit(dw["T_c_ref_nm"], zero, p["T_fade_rate_nm_s"][g] * p["dt_s"])
        goal = dw["x_kiss_est_mm"] + offset_mm(p, cap)
        dw["T_c_ref_nm"] = cap
    else:
        goal = park_mm(p, dw)
        dw["T_c_ref_nm"] = zero
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], clamp(goal, zero, p["x_full_mm"]), p["x_step_mm"])
    dw["T_s_ref_nm"] = 0.0
    dw["w_e_ref_rad_s"] = dw["w_e_obs_rad_s"]
    dw["w_c_ref_rad_s"] = dw["w_c_obs_rad_s"]
    # the fork takes t_fork_s to pull the gear and the gearbox lets it out only unloaded: it is
    # told that long before the clutch's capacity is at zero
    left = abs(T_hat - p["T_open_target_nm"]) + p["T_open_margin_nm"] if dw["open_stage"] == 0 else dw["T_c_ref_nm"]
    pull = dw["open_stage"] == 2 or left <= p["T_fade_rate_nm_s"][g] * p["t_fork_s"]
    dw["gear_cmd"] = 0 if pull else g
    return ST_OPEN_TIMEOUT if dw["k_phase"] == p["n_open_max"] else 0
