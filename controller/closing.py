"""Go-to-slipping and slipping-closing: the clutch back onto the engine, straight to a landing.

Go-to-slipping (Section IV-D): the bearing to the near end of the kiss belief's band,
x_kiss_est - kiss_unc - x_gts_margin, where the clutch is surely open; the synchronization has
usually taken it there already, so the phase lasts a tick or two. A launch waits there for the
pedal.

Slipping-closing (ours; the paper's C1 + C3 idea, the engine's torque from its inertia and the
estimated clutch torque; its C2 and C4 are retired):

- the car's torque plan T_c_plan: up at the slipping car's jerk-sized rate (S-shaped) to the
  driver's torque plus T_hump_nm (below T_e_max - T_room_min: the engine must end above it),
  mapped to the bearing from this shift's kiss point, which starts at the band's near end and
  moves to where the disks are felt (`controller.kiss`); the bearing leads the actuator's lag;
- the landing: the slip s must reach zero with zero slip rate (the no-lurch condition, eq. 16).
  The deceleration that still lands it is r(s) (`references.landing_decel`: a square-root law
  at the slip jerk T_land_rate_nm_s / J_e, the last s_final_rad_s an exponential at
  k_final_1_s to s_end_rad_s just below zero); the engine, whose torque the car does not feel
  while the clutch slips, is asked for T_c_plan - J_e (r(s) - a_car) - i_land, at least
  T_e_min: cut while the clutch pulls it down, back to meet the clutch's torque as the slip
  lands. The slip lands on s_hold until the plan is steady and the engine follows its request
  (released at a_hold_release), on s_unfelt until the disks are felt; a learned engine lag
  (controller.engine_lag) moves the landing earlier and slower;
- i_land integrates the slip rate's error within +-T_c_band_nm (the ECU estimate's bias, the
  clutch characteristic's error) and moves into the bearing's map at 1 / t_offload_s.

A launch (from standstill, until the clutch shaft is at w_lock_min) holds the engine at
w_e_launch with the clutch instead, the engine's torque going to the driver's (a hill start
raises it while the car rolls back), then lands the same way; `launch_hopeless` lets go of a
launch the car cannot make.
"""
import math

from blocks.jit import njit
from controller.clutch_model import nominal_torque_nm, offset_mm
from controller.kiss import kiss_watch
from controller.laws import (
    approach_start_mm,
    engine_tracking,
    governed_torque_nm,
    launch_hopeless,
    loop_info,
    park_mm,
    torque_ramp,
)
from controller.precision import bound, lit
from controller.references import landing_decel, track
from controller.saturation import clamp, rate_limit
from controller.status import ST_LOCKUP_TIMEOUT, ST_NOKILL


@njit
def law_approach(p, dw, u, entry):
    if entry:
        dw["felt"] = 0
    x_fast = approach_start_mm(p, dw)
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], clamp(x_fast, lit(x_fast, 0.0), p["x_full_mm"]), p["x_step_mm"])
    if u["x_c_meas_mm"] <= x_fast:
        dw["kiss_base_nm"] = dw["T_c_hat_nm"]  # below the band the clutch is surely open
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["gear_cmd"] = dw["target_gear"]
    dw["w_c_ref_rad_s"] = dw["w_c_obs_rad_s"]
    engine_tracking(p, dw, u, entry)
    return 0


@njit
def _plan(p, dw, g, goal):
    """The car's torque plan one tick on toward `goal`, at the slipping car's jerk-sized rate."""
    T, v = track(dw["T_c_plan_nm"], dw["T_c_plan_slope_nm"], goal, p["k_T_smooth"],
                 p["T_rate_nm_s"][g] * p["dt_s"], p["T_rate_nm_s"][g] * p["dt_s"], p["T_slope_step"][g])
    dw["T_c_plan_nm"] = T
    dw["T_c_plan_slope_nm"] = v
    return T


@njit
def _landing_torques(p, dw, u, g, T_hat, s):
    """Gearshift (and the end of a launch): the plan, the engine's request, and the clutch's
    torque before its rate limit."""
    T_d = governed_torque_nm(p, dw["w_e_obs_rad_s"], u["pedal"])
    if T_d < dw["T_hill_nm"]:
        T_d = dw["T_hill_nm"]  # a hill start's torque holds the car after the launch too
    # the engine must end above the clutch's torque to land the slip: the plan leaves it room
    top = p["T_e_max_nm"] - p["T_room_min_nm"]
    goal = T_d + p["T_hump_nm"]
    T_plan = _plan(p, dw, g, goal if goal < top else top)
    # the clutch's torque rate reaches the clutch shaft through the halfshaft's damping (i^2 /
    # beta of slip acceleration per N m/s): while the plan still moves the slip lands on s_hold,
    # and on zero once it is steady
    settled = dw["felt"] != 0 and abs(dw["T_c_plan_slope_nm"]) <= p["T_slope_step"][g]
    T_c = T_plan if dw["felt"] != 0 else dw["T_c_hat_nm"]  # until felt the plan runs ahead of the clutch
    # the clutch shaft's acceleration through the car, the wheels' observed: the clutch shaft's
    # own observer still carries the synchronizer's deceleration for a while after the gear is in
    a_car = p["i_tot"][g] * dw["a_w_obs_rad_s2"]
    s_land, rho = _lagging_engine(p, dw, s, T_c, a_car)
    # the hold comes off (and back on) at a_hold_release: the law's input never steps
    hold = lit(s, 0.0) if settled and _engine_there(p, dw, T_hat) else p["s_hold_rad_s"]
    dw["s_hold_now_rad_s"] = rate_limit(dw["s_hold_now_rad_s"], hold, p["s_hold_step"])
    # until the disks are felt the slip lands no lower than s_unfelt: the clutch's first torque,
    # which the estimate does not see yet, must not find the engine cut on a small slip
    h = dw["s_hold_now_rad_s"]
    if dw["felt"] == 0 and h < p["s_unfelt_rad_s"]:
        h = p["s_unfelt_rad_s"]
    r = landing_decel(s_land - h, p["s_final_rad_s"], rho, p["k_final_1_s"], p["s_end_rad_s"])
    # the engine lands the slip (the car does not feel its torque while the clutch slips): it
    # meets the clutch's torque as the plan has it, less the integral of the slip rate's error
    # (what the engine gives beyond the TCU's belief, the ECU estimate's bias, or the clutch's
    # characteristic's error: J_e (ds/dt + r) of torque too much)
    T_e = T_c - p["J_e"] * (r - a_car) - dw["i_land_nm"]
    if dw["felt"] != 0 and p["T_e_min_nm"] < T_e < p["T_e_max_nm"]:
        e_rate = dw["a_e_rad_s2"] - dw["a_c_rad_s2"] + r
        dw["i_land_nm"] = clamp(dw["i_land_nm"] + p["ki_land_dt"] * e_rate, -p["T_c_band_nm"], p["T_c_band_nm"])
        # what the integral holds, the clutch giving less than its plan (a kiss point off, a
        # capacity off), moves on into the bearing's map at 1 / t_offload: the clutch comes to
        # its plan and the integral keeps its band for what it must catch next
        move = dw["i_land_nm"] * p["k_offload_dt"]
        dw["i_land_nm"] -= move
        dw["x_shift_kiss_mm"] += move * p["inv_k_lin"]
    dw["T_e_ref_nm"] = clamp(T_e, p["T_e_min_nm"], p["T_e_max_nm"])
    return T_plan


@njit
def _lagging_engine(p, dw, s, T_c, a_car):
    """The slip the landing acts on and its slip jerk (rad/s^3), for an engine with a learned
    rising lag (controller.engine_lag): the slip as it will be when the led engine answers (its
    observed rate over min(lag, t_e_lead)), and a jerk within the rate the led engine still has
    at the landing's end, its headroom to T_e_max over its lag."""
    tau = dw["tau_e_hat_s"][1]
    rho = p["rho_land_rad_s3"]
    if tau <= lit(tau, 0.0):
        return s, rho
    t_eff = tau if tau < p["t_e_lead_s"] else p["t_e_lead_s"]
    s_pred = s + (dw["a_e_rad_s2"] - dw["a_c_rad_s2"]) * t_eff
    T_end = T_c + p["J_e"] * a_car
    room = p["T_e_max_nm"] - T_end
    least = p["T_room_min_nm"]
    rho_lag = (room if room > least else least) * p["inv_J_e"] / tau
    return s_pred, (rho_lag if rho_lag < rho else rho)


@njit
def _engine_there(p, dw, T_hat):
    """The engine gives what it is asked, so the last of the slip may land: its torque as the
    TCU believes it within T_there_nm of last tick's request, or (a biased belief) the slip's
    observed rate within a_there_rad_s2 of zero for n_there ticks on end (the engine has caught
    up with the clutch). A lagging engine leaves the slip on s_hold until then: landed by a
    request the engine has not followed, the slip would lock at the rate of the torque it lacks."""
    if abs(dw["a_e_rad_s2"] - dw["a_c_rad_s2"]) < p["a_there_rad_s2"]:
        dw["k_there"] += 1
    else:
        dw["k_there"] = 0
    return abs(T_hat - dw["T_e_ref_nm"]) < p["T_there_nm"] or dw["k_there"] >= p["n_there"]


@njit
def _launch_torques(p, dw, u, g, T_hat, s):
    """Launching: the engine's torque to the driver's (raised on a hill while the car rolls
    back), the clutch holding the engine at w_e_launch: J_e b_s (s - s_hold) beyond the
    engine's own torque."""
    zero = lit(s, 0.0)
    T_goal = governed_torque_nm(p, dw["w_e_obs_rad_s"], u["pedal"])
    if dw["w_c_obs_rad_s"] < -p["w_rollback_rad_s"]:
        dw["T_hill_nm"] = clamp(dw["T_hill_nm"] + p["T_rate_nm_s"][g] * p["dt_s"], zero, p["T_e_max_nm"])
    if T_goal < dw["T_hill_nm"]:
        T_goal = dw["T_hill_nm"]
    torque_ramp(p, dw, T_goal, p["T_rate_nm_s"][g], p["T_slope_step"][g])
    hold = p["w_e_launch_rad_s"] - dw["w_c_obs_rad_s"]
    s_hold = hold if hold > zero else zero
    T_c = T_hat + p["J_e"] * p["b_s_1_s"] * (s - s_hold)
    dw["T_c_plan_nm"] = dw["T_c_ref_nm"]  # the landing goes on from the clutch's torque
    dw["T_c_plan_slope_nm"] = zero
    return T_c


@njit
def _clutch_torque(p, dw, g, T_c):
    """The clutch torque reference: within the no-kill guard's limit, changing at most at the
    jerk-sized rate. Returns status bits."""
    zero, one = lit(T_c, 0.0), lit(T_c, 1.0)
    guard = (dw["w_e_obs_rad_s"] - p["w_e_min_rad_s"]) * p["inv_guard"]
    st = ST_NOKILL if guard < one else 0
    hi = p["T_c_ref_max_nm"] * clamp(guard, zero, one)
    step = p["T_rate_nm_s"][g] * p["dt_s"]
    lo = clamp(dw["T_c_ref_nm"] - step, zero, hi)
    T = clamp(T_c, lo, clamp(dw["T_c_ref_nm"] + step, lo, hi))
    # the plan as feedforward, the corrections as P, the limit flag where the rate limit holds
    loop_info(dw, 1, T_c - dw["T_c_plan_nm"], zero, dw["T_c_plan_nm"], T)
    dw["loop_info"][1, 1] = dw["i_land_nm"]  # the landing's integral, on the engine
    dw["T_c_ref_nm"] = T
    return st


@njit
def _bearing(p, dw, u, g, entry):
    """The bearing: the map of T_c_ref from this shift's kiss point, led by the actuator's lag."""
    x_prev = dw["x_c_ref_mm"]
    zero = lit(x_prev, 0.0)
    x = dw["x_shift_kiss_mm"] + offset_mm(p, dw["T_c_ref_nm"])
    # the bearing's plan, led by the actuator's time constant so that the clutch's torque comes
    # when the plan needs it (a first-order loop follows x + tau_x dx/dt without lag); the lead
    # before its 1/dt is held below 2^-3 mm (a lead of 125 mm is past either end of the travel)
    lead = bound(p["x_lead_gain"] * p["tau_x_s"] * (x - dw["x_slow_mm"]), -3) * p["inv_dt"]
    dw["x_slow_mm"] = clamp(x, zero, p["x_full_mm"])
    dw["x_c_ref_mm"] = rate_limit(x_prev, clamp(x + lead, zero, p["x_full_mm"]), p["x_step_mm"])


@njit
def _felt(p, dw):
    """Until the disks are felt, the plan is mapped from the earliest kiss point the belief's
    band allows (x_kiss_est - kiss_unc): wherever in the band the kiss point is, the torque then
    rises at most at the plan's jerk-sized rate. Felt (the estimate saw the torque start), the
    map moves to the kiss point found and the plan to the torque the bearing gives from it: the
    bearing goes on without a step. Not felt yet, the disks touch no earlier than the
    detection's travel short of the bearing as old as the estimate (x_c_lp): the map starts
    there at the earliest."""
    kiss_watch(p, dw)
    if dw["felt"] != 0:
        return
    g = dw["target_gear"]
    if dw["kiss_detected"] != 0:
        dw["felt"] = 1
        dw["c_model_on"] = 1  # the observers take the clutch's torque reference as known
        dw["kiss_sample_mm"] -= p["x_creep_step_mm"][g] * p["inv_dt"] * p["t_kiss_lag_s"]
        _anchor(p, dw, dw["kiss_sample_mm"])
        return
    x_min = dw["x_c_lp_mm"] - p["x_off_detect_mm"]  # the bearing as old as the estimate
    if x_min > dw["x_shift_kiss_mm"]:
        _anchor(p, dw, x_min)


@njit
def _anchor(p, dw, x_kiss):
    """This shift's map from kiss point `x_kiss` (mm): the plan becomes the torque the bearing's
    plan gives from there, so that the bearing moves on without a step (and, from a later
    kiss point, the torque rises no faster)."""
    zero = lit(x_kiss, 0.0)
    dw["x_shift_kiss_mm"] = x_kiss
    T = clamp(nominal_torque_nm(p, dw["x_slow_mm"] - x_kiss), zero, p["T_c_ref_max_nm"])
    dw["T_c_plan_nm"] = T
    dw["T_c_ref_nm"] = T


@njit
def law_closing(p, dw, u, entry):
    st = 0
    g = dw["target_gear"]
    zero = lit(dw["w_e_obs_rad_s"], 0.0)
    if entry:
        dw["x_slow_mm"] = dw["x_c_ref_mm"]
        dw["x_shift_kiss_mm"] = dw["x_kiss_est_mm"] - dw["kiss_unc_mm"]
        dw["T_c_ref_nm"] = zero
        dw["T_c_plan_nm"] = zero
        dw["T_c_plan_slope_nm"] = zero
        dw["T_hill_nm"] = zero
        dw["i_land_nm"] = zero
        dw["s_hold_now_rad_s"] = p["s_hold_rad_s"]
        dw["k_there"] = 0
    launching = dw["launch"] != 0 and dw["w_c_obs_rad_s"] < p["w_lock_min_rad_s"]
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    s = dw["w_e_obs_rad_s"] - dw["w_c_obs_rad_s"]
    _felt(p, dw)
    if launching:
        T_c = _launch_torques(p, dw, u, g, T_hat, s)
    else:
        T_c = _landing_torques(p, dw, u, g, T_hat, s)
    st |= _clutch_torque(p, dw, g, T_c)
    if launching and dw["launch_giveup_k"] < 0 and launch_hopeless(p, dw):
        dw["launch_giveup_k"] = dw["k_phase"]
    x_prev = dw["x_c_ref_mm"]
    if launching and dw["launch_giveup_k"] >= 0:
        # a launch the car cannot make: let go of the car at the jerk-sized rate before neutral
        st |= ST_LOCKUP_TIMEOUT
        dw["x_c_ref_mm"] = rate_limit(x_prev, park_mm(p, dw), p["T_rate_nm_s"][g] * p["inv_k_lin"] * p["dt_s"])
    elif dw["k_phase"] > (p["n_launch_max"] if dw["launch"] != 0 else p["n_sc_max"]) and not launching:
        st |= ST_LOCKUP_TIMEOUT
        if (st & ST_NOKILL) == 0:
            dw["x_c_ref_mm"] = rate_limit(x_prev, p["x_full_mm"], p["x_lock_step_mm"])
    else:
        _bearing(p, dw, u, g, entry)
    dw["T_s_ref_nm"] = 0.0
    dw["gear_cmd"] = g
    dw["w_e_ref_rad_s"] = dw["w_c_obs_rad_s"] + (s if s > zero else zero)
    dw["w_c_ref_rad_s"] = dw["w_c_obs_rad_s"]
    return st
