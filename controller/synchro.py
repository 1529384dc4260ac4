"""Synchronization: the gearbox in neutral toward the target gear, the synchronizer's cone
bringing the clutch shaft to the new gear's speed, the engine toward it too, the bearing parked.

- The cone (ours): its torque T_s acts on the clutch shaft (J_c) and its reaction i T_s on the
  car, so it rises and falls at the rate that gives the shift program's jerk through the cone
  (`T_rate_nm_s` of the target gear), up to T_s_max, and comes down as the speed difference
  closes, T_s <= sqrt(T_s_end^2 + 2 rate J_c dw): at that rate it reaches T_s_end just as the
  difference does. It keeps T_s_end until the gear is in: the plant's sleeve goes through when
  the cone has closed the difference (plant.plant), and the car feels i T_s_end end. It starts
  only once the bearing is below the kiss belief by x_open_margin (the clutch released); the
  clutch-speed observer takes the cone's torque as a known input (controller.estimator), and
  what it sees beyond it dragging the shaft away from the target is added to the cone's torque.
- The engine tracks the new gear's speed plus w_slip_sync (C1 + C3): down at its least torque
  in an upshift, a blip up in a downshift.
- The bearing parks (the ECU torque's bias is learned there) and, once the cone has less than
  t_approach_s of work left, moves up to where the go-to-slipping starts, so that the clutch
  is at the band's near end when the gear goes in. If the torque estimate feels the disks
  there (a kiss point before the band: the belief is off), the bearing goes back to park and
  the band widens to x_kiss_unc_max for this shift's approach.

`t_sync_max_s` bounds the phase (controller.phases).
"""
import math

from blocks.jit import njit
from controller.estimator import estimator_released
from controller.laws import approach_start_mm, engine_tracking, loop_info, park_mm
from controller.precision import bound, lit
from controller.saturation import rate_limit


@njit
def cone_torque_nm(p, dw, tg, to_go, released):
    """This tick's cone torque (N m) toward the target gear tg with `to_go` (rad/s) left."""
    zero = lit(to_go, 0.0)
    rate = p["T_rate_nm_s"][tg]
    end = p["T_s_end_nm"]
    # below 2^14: a torque below 200 N m squared (parameter table) plus a rate below 2^17 times
    # J_c < 0.1 times a speed below 2^11
    goal = math.sqrt(bound(end * end + lit(to_go, 2.0) * rate * p["J_c"] * (to_go if to_go > zero else zero), 28))
    if goal > p["T_s_max_nm"]:
        goal = p["T_s_max_nm"]
    if not released:
        goal = zero
    ts = rate_limit(dw["T_s_ref_nm"], goal, rate * p["dt_s"])
    if released and ts < end:
        ts = end
    loop_info(dw, 2, zero, zero, goal, ts)  # the limit flag: the rate limit holds it off the landing law
    return ts


@njit
def law_synchronization(p, dw, u, entry):
    tg = dw["target_gear"]
    w_tgt = p["i_tot"][tg] * dw["w_w_obs_rad_s"]
    w_c = dw["w_c_obs_rad_s"]
    d = lit(w_tgt, 1.0) if w_tgt >= w_c else lit(w_tgt, -1.0)
    if entry:
        dw["T_s_ref_nm"] = 0.0
        dw["sync_approach"] = 0
        dw["sync_released"] = 0
    released = u["x_c_meas_mm"] <= dw["x_kiss_est_mm"] - p["x_open_margin_mm"]
    if released and dw["sync_released"] == 0:
        estimator_released(p, dw, u["w_e_meas_rad_s"])
        dw["sync_released"] = 1
    # the command acts over the next tick, on a difference the last tick's torque has closed by
    # then: the cone lands on the difference one and a half ticks ahead
    to_go = d * (w_tgt - w_c) - lit(w_c, 1.5) * p["dt_s"] * dw["T_s_ref_nm"] * p["inv_J_c"]
    ts = cone_torque_nm(p, dw, tg, to_go, released)
    dw["T_s_ref_nm"] = ts
    # what drags the clutch shaft away from the target beyond the cone (disks that touch before
    # the belief says, a dragging clutch: the observer's unexplained acceleration) is added on
    # top, so that the cone still closes the difference against it
    drag = -d * p["J_c"] * dw["a_c_dist_rad_s2"]
    zero = lit(drag, 0.0)
    if released and drag > zero and dw["launch"] == 0:
        ts_out = ts + drag
        dw["T_s_ref_nm"] = ts_out if ts_out < p["T_s_max_nm"] else p["T_s_max_nm"]
    dw["sync_dir"] = d
    # the cone's work left, J_c dw, against what it does in t_approach at its present torque
    if released and dw["sync_approach"] == 0 and p["J_c"] * d * (w_tgt - w_c) <= ts * p["t_approach_s"]:
        dw["sync_approach"] = 1
        dw["kiss_base_nm"] = dw["T_c_hat_nm"]
    if dw["sync_approach"] == 1 and dw["T_c_hat_nm"] - dw["kiss_base_nm"] >= p["T_kiss_detect_nm"]:
        # the disks touch where the belief's band says they cannot: back to park, and this
        # shift's approach searches the widest band
        dw["sync_approach"] = 2
        dw["kiss_unc_mm"] = p["x_kiss_unc_max_mm"]
    goal = approach_start_mm(p, dw) if dw["sync_approach"] == 1 else park_mm(p, dw)
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], goal, p["x_step_mm"])
    dw["w_c_ref_rad_s"] = w_tgt
    dw["gear_cmd"] = tg
    dw["T_c_ref_nm"] = 0.0
    engine_tracking(p, dw, u, entry)
    return 0
