"""The control laws shared by the phases, and those of the two resting phases.

Each law writes the commands (`T_e_ref_nm`, `x_c_ref_mm`, `T_s_ref_nm`, `gear_cmd`) and the
references it used into the TCU's state record and returns status bits. `entry` is 1 on the
first tick of a phase: every PI then starts from the integrator value that reproduces the
previous tick's command (bumpless transfer); every bearing command moves at most
x_rate_max * dt per tick, every engaged torque command at most T_e_rate * dt.

C1 + C3 (engine speed, clutch open):  Te_ref = Je dw_e_ref/dt + C3(w_e_ref - w_e) + Tc_hat
The shift phases' laws: controller.opening (slipping-opening), controller.synchro
(synchronization), controller.closing (go-to-slipping, slipping-closing: the torque plan and the landing).
"""
from blocks.jit import njit
from controller.pi import pi_bumpless, pi_step
from controller.precision import lit
from controller.references import track
from controller.saturation import clamp, rate_limit

LOOPS = ("c3", "slip", "sync")  # loop_info rows: engine speed (C1 + C3), clutch torque (closing), synchronizer


@njit
def loop_info(dw, loop, p_term, i_term, ff, u):
    """What a loop did this tick, for the run's signals (ArduPilot's AP_PIDInfo): its P, I and
    feedforward parts and whether its output sat on a limit (u differs from their sum)."""
    info = dw["loop_info"]
    info[loop, 0] = p_term
    info[loop, 1] = i_term
    info[loop, 2] = ff
    info[loop, 3] = lit(u, 1.0) if abs(ff + p_term + i_term - u) > lit(u, 1e-9) else lit(u, 0.0)


@njit
def pedal_torque_nm(p, pedal):
    """Driver's torque demand: linear pedal map from T_e_pedal0 (pedal 0) to T_e_max (pedal 1)."""
    return p["T_e_pedal0_nm"] + clamp(pedal, lit(pedal, 0.0), lit(pedal, 1.0)) * (p["T_e_max_nm"] - p["T_e_pedal0_nm"])


@njit
def governed_torque_nm(p, w_e, pedal):
    """Pedal demand with the idle governor below w_e_idle and the over-speed cut above w_e_limit."""
    T = pedal_torque_nm(p, pedal)
    if w_e < p["w_e_idle_rad_s"]:
        T += p["kp_gov_nm_rad_s"] * (p["w_e_idle_rad_s"] - w_e)
    elif w_e > p["w_e_limit_rad_s"]:
        T -= p["kp_gov_nm_rad_s"] * (w_e - p["w_e_limit_rad_s"])
    return clamp(T, p["T_e_min_nm"], p["T_e_max_nm"])


@njit
def nokill_floor(p):
    return p["w_e_min_rad_s"] + p["w_e_guard_rad_s"]


@njit
def engine_speed_law(p, dw, w_e, w_e_ref, dw_e_ref, entry):
    """C1 + C3 + the estimated clutch torque; returns the saturated torque request."""
    ff = p["J_e"] * dw_e_ref + dw["T_c_hat_nm"]
    e = w_e_ref - w_e
    if entry:
        dw["i3"] = pi_bumpless(dw["T_e_ref_nm"], ff, p["kp3"], e, p["i3_lim"])
    u, i = pi_step(p["kp3"], p["ki3_dt"], e, ff, dw["i3"], p["T_e_min_nm"], p["T_e_max_nm"], p["i3_lim"])
    loop_info(dw, 0, p["kp3"] * e, dw["i3"], ff, u)
    dw["i3"] = i
    dw["dw_e_ref_rad_s2"] = dw_e_ref
    return u


@njit
def engine_goal_rad_s(p, dw, u):
    """Where the engine speed should be while the clutch is open."""
    tg = dw["target_gear"]
    if tg == 0:
        goal = p["w_e_idle_rad_s"]
    elif dw["launch"] != 0:
        goal = p["w_e_launch_rad_s"] if u["pedal"] >= p["pedal_launch_min"] else p["w_e_idle_rad_s"]
    else:
        goal = p["i_tot"][tg] * dw["w_w_obs_rad_s"] + p["w_slip_sync_rad_s"]
    return clamp(goal, nokill_floor(p), p["w_e_limit_rad_s"])


@njit
def engine_tracking(p, dw, u, entry):
    w_ref, v = track(dw["w_e_ref_rad_s"], dw["w_e_slope_rad_s"], engine_goal_rad_s(p, dw, u), p["k_track"],
                     p["w_e_up_step"], p["w_e_dn_step"], p["w_e_jerk_step"])
    dw["w_e_ref_rad_s"] = w_ref
    dw["w_e_slope_rad_s"] = v
    dw["T_e_ref_nm"] = engine_speed_law(p, dw, dw["w_e_obs_rad_s"], w_ref, v * p["inv_dt"], entry)


@njit
def law_engaged(p, dw, u, entry):
    """Clutch closed: torque request follows the driver (rate-limited), clutch to full travel."""
    w_e = dw["w_e_obs_rad_s"]
    T = governed_torque_nm(p, w_e, u["pedal"])
    # right after a lock-up the torque goes on (or, after a hill start, off to the driver's
    # request once the hold ends) at the shift's jerk-sized rate and the clamp rises gently:
    # what slip is left is taken up softly. The soft phase lasts n_lock_soft ticks and then
    # until the ramp is at the driver's request, so that it never ends with a step.
    k = dw["k_locked"]
    if k < p["n_lock_soft"] - 1 and T < dw["T_hill_nm"]:
        T = dw["T_hill_nm"]  # a hill start's car is held until the driver asks more
    soft = k < p["n_lock_soft"]
    if soft:
        torque_ramp(p, dw, T, p["T_fade_rate_nm_s"][dw["gear"]], p["T_fade_slope_step"][dw["gear"]])
        if k < p["n_lock_soft"] - 1 or abs(dw["T_e_ref_nm"] - T) <= p["T_e_step_nm"]:
            dw["k_locked"] = k + 1
    else:
        dw["T_e_ref_nm"] = rate_limit(dw["T_e_ref_nm"], T, p["T_e_step_nm"])
    step = p["x_lock_step_mm"] if soft else p["x_close_step_mm"]
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], p["x_full_mm"], step)
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = dw["T_c_hat_nm"]
    dw["gear_cmd"] = dw["gear"]
    dw["w_e_ref_rad_s"] = w_e
    dw["w_c_ref_rad_s"] = dw["w_c_obs_rad_s"]
    return 0


@njit
def park_mm(p, dw):
    x = dw["x_kiss_est_mm"] - p["x_open_depth_mm"]
    zero = lit(x, 0.0)
    return x if x > zero else zero


@njit
def law_neutral(p, dw, u, entry):
    """No gear, clutch parked open, engine at idle."""
    dw["gear_cmd"] = 0
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], park_mm(p, dw), p["x_step_mm"])
    dw["w_c_ref_rad_s"] = dw["w_c_obs_rad_s"]
    engine_tracking(p, dw, u, entry)
    return 0




@njit
def approach_start_mm(p, dw):
    """Where go-to-slipping starts: the near end of the kiss belief's band, less a margin; the
    clutch is surely open there."""
    x = dw["x_kiss_est_mm"] - dw["kiss_unc_mm"] - p["x_gts_margin_mm"]
    zero = lit(x, 0.0)
    return x if x > zero else zero


@njit
def torque_ramp(p, dw, T_goal, rate_nm_s, slope_step):
    """One tick of the engine torque request toward T_goal: slope at most rate_nm_s (N m/s),
    changing by at most slope_step per tick (within t_T_smooth), so the car sees an S-shaped
    torque change and never a step."""
    step = rate_nm_s * p["dt_s"]
    T, v = track(dw["T_e_ref_nm"], dw["T_e_slope_nm"], T_goal, p["k_T_smooth"], step, step, slope_step)
    dw["T_e_slope_nm"] = v
    dw["T_e_ref_nm"] = clamp(T, p["T_e_min_nm"], p["T_e_max_nm"])


@njit
def launch_hopeless(p, dw):
    """A launch past its bound t_launch_max (less the time to let go) whose car, at the
    clutch's present acceleration, would not reach w_lock_min within another t_launch_max
    (the grade against the engine, a car rolling back); any launch at twice the bound. A slow
    launch that is getting there (a light pedal) goes on: it has drive all along."""
    k = dw["k_phase"]
    if k <= p["n_launch_max"] - p["n_pull_max"]:
        return False
    if k >= 2 * p["n_launch_max"] - p["n_pull_max"]:
        return True
    a = dw["a_c_rad_s2"]
    zero = lit(a, 0.0)
    if a < zero:
        a = zero
    return dw["w_c_obs_rad_s"] + a * lit(a, p["n_launch_max"]) * p["dt_s"] < p["w_lock_min_rad_s"]
