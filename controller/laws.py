"""The control laws of each phase: from measurements and references to the four commands.

Each law writes the commands (`T_e_ref_nm`, `x_c_ref_mm`, `T_s_ref_nm`, `gear_cmd`) and the
references it used into the TCU's state record and returns status bits. `entry` is 1 on the
first tick of a phase: every PI then starts from the integrator value that reproduces the
previous tick's command (bumpless transfer); every bearing command moves at most
x_rate_max * dt per tick, every engaged torque command at most T_e_rate * dt.

C1 + C3 (engine speed):  Te_ref = Je dw_e_ref/dt + C3(w_e_ref - w_e) + Tc_hat
C2 (clutch speed):       Tc_ref = Jv (a_ref - a0) + C2(w_c_ref - w_c)     (feedforward: ours)
C4 (clutch torque):      x_c_ref = x_kiss_est + offset(Tc_ref) + C4(Tc_ref - |Tc_hat|)
C5 (synchronizer, ours): T_s_ref = Jc |dw_c_ref/dt| + C5(|w_c_ref - w_c| toward the target)
"""
from blocks.jit import njit
from controller.clutch_model import nominal_torque_nm, offset_mm
from controller.kiss import kiss_watch
from controller.pi import pi_bumpless, pi_step
from controller.precision import bound, lit, within
from controller.references import (
    slip_decel,
    sync_ramp,
    track,
)
from controller.saturation import clamp, rate_limit
from controller.status import ST_LOCKUP_TIMEOUT, ST_NOKILL, ST_OPEN_TIMEOUT

LOOPS = ("c3", "slip", "sync")  # loop_info rows: engine speed (C1 + C3), slip (clutch), synchronizer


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
        goal = p["i_tot"][tg] * dw["obs_ww"] + p["w_slip_sync_rad_s"]
    return clamp(goal, nokill_floor(p), p["w_e_limit_rad_s"])


@njit
def _engine_tracking(p, dw, u, entry):
    w_ref, v = track(dw["w_e_ref_rad_s"], dw["w_e_slope"], engine_goal_rad_s(p, dw, u), p["k_track"],
                     p["w_e_up_step"], p["w_e_dn_step"], p["w_e_jerk_step"])
    dw["w_e_ref_rad_s"] = w_ref
    dw["w_e_slope"] = v
    dw["T_e_ref_nm"] = engine_speed_law(p, dw, dw["obs_we"], w_ref, v * p["inv_dt"], entry)


@njit
def law_engaged(p, dw, u, entry):
    """Clutch closed: torque request follows the driver (rate-limited), clutch to full travel."""
    w_e = dw["obs_we"]
    T = governed_torque_nm(p, w_e, u["pedal"])
    # right after a lock-up the torque goes on at the shift's jerk-sized rate and the clamp rises
    # gently: what slip is left is taken up softly
    soft = dw["k_locked"] < p["n_lock_soft"]
    if soft:
        torque_ramp(p, dw, T, dw["gear"])
    else:
        dw["T_e_ref_nm"] = rate_limit(dw["T_e_ref_nm"], T, p["T_e_step_nm"])
    step = p["x_lock_step_mm"] if soft else p["x_close_step_mm"]
    dw["k_locked"] += 1
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], p["x_full_mm"], step)
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = dw["T_c_hat_nm"]
    dw["gear_cmd"] = dw["gear"]
    dw["w_e_ref_rad_s"] = w_e
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    return 0


@njit
def park_mm(p, dw):
    x = dw["x_kiss_est_mm"] - p["x_open_depth_mm"]
    zero = lit(x, 0.0)
    return x if x > zero else zero


@njit
def law_synchronization(p, dw, u, entry):
    """Gearbox in neutral toward the target: synchronizer loop on the clutch speed ramp,
    engine speed toward the new gear's speed, clutch parked open."""
    tg = dw["target_gear"]
    w_c = dw["obs_wc"]
    w_tgt = p["i_tot"][tg] * dw["obs_ww"]
    w_ref, dw_ref = sync_ramp(dw["w_c0_sync_rad_s"], w_tgt, dw["k_phase"], p["inv_n_sync"], p["inv_t_sync"])
    # the synchronizer's torque is a magnitude: it always pulls the shaft toward the gear's
    # speed. Which way that is can change within the phase (a car rolling on a grade at the
    # start of a launch moves the target across the shaft's speed), so it is taken every tick
    d = lit(w_tgt, 1.0) if w_tgt >= u["w_c_meas_rad_s"] else lit(w_tgt, -1.0)
    dw["sync_dir"] = d
    e = d * (w_ref - w_c)
    ff = p["J_c"] * d * dw_ref
    if entry:
        dw["i5"] = 0.0
    # the synchronizer's torque comes down with the speed difference still to go, so that the
    # gear goes in (within the plant's w_sync_tol) with next to no torque to drop: the car
    # feels the synchronizer's reaction, and a clutch shaft that runs ahead of the reference
    # (drag, a lighter shaft) must not end on a torque step
    # on the measured speed: the observer lags a shaft decelerating at thousands of rad/s^2,
    # and sensor noise through this gain is a fraction of a newton metre
    to_go = d * (w_tgt - u["w_c_meas_rad_s"])
    zero = lit(to_go, 0.0)
    ts_hi = p["k_sync_land_nm_s"] * (to_go if to_go > zero else zero)
    if ts_hi > p["T_s_max_nm"]:
        ts_hi = p["T_s_max_nm"]
    ts_hi = within(ts_hi, zero, p["T_s_max_nm"])  # a gain >= 0 times a distance >= 0, capped
    ts, i = pi_step(p["kp5"], p["ki5_dt"], e, ff, dw["i5"], zero, ts_hi, p["i5_lim"])
    loop_info(dw, 2, p["kp5"] * e, dw["i5"], ff, ts)
    dw["i5"] = i
    dw["T_s_ref_nm"] = ts
    dw["w_c_ref_rad_s"] = w_ref
    dw["gear_cmd"] = tg
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], park_mm(p, dw), p["x_step_mm"])
    dw["T_c_ref_nm"] = 0.0
    _engine_tracking(p, dw, u, entry)
    return 0


@njit
def law_neutral(p, dw, u, entry):
    """No gear, clutch parked open, engine at idle."""
    dw["gear_cmd"] = 0
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], park_mm(p, dw), p["x_step_mm"])
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    _engine_tracking(p, dw, u, entry)
    return 0


# -- robust opening, approach and closing (docs/controller.md section 3) ------------------------

@njit
def torque_ramp(p, dw, T_goal, g):
    """One tick of the engine torque request toward T_goal: slope at most the jerk-sized clutch
    torque rate of gear g, changing smoothly (within t_T_smooth), so the driveline sees an
    S-shaped torque change and never a step."""
    T, v = track(dw["T_e_ref_nm"], dw["T_slope"], T_goal, p["k_T_smooth"],
                 p["T_rate_nm_s"][g] * p["dt_s"], p["T_rate_nm_s"][g] * p["dt_s"], p["T_slope_step"][g])
    dw["T_slope"] = v
    dw["T_e_ref_nm"] = clamp(T, p["T_e_min_nm"], p["T_e_max_nm"])


@njit
def law_opening(p, dw, u, entry):
    """Engine-led torque fade (ours; the paper fades through the clutch): with the clutch still
    holding, the engine torque ramps to T_open_target at the jerk-sized rate, so the driveline
    torque falls as smoothly as the engine's (fast) torque cut can make it, whatever the clutch
    map or the kiss belief; the bearing meanwhile comes down to where the clutch just holds
    that torque. Once the engine's torque (its estimate less the learned bias) is small, the
    clutch capacity fades at the same rate to nothing, then the bearing parks and the gear
    comes out (stage 2). Completes on position and time: `t_open_max` parks it anyway."""
    g = dw["gear"]
    if entry:
        dw["open_stage"] = 0
        dw["T_slope"] = 0.0
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    torque_ramp(p, dw, p["T_open_target_nm"], g)
    x = u["x_c_meas_mm"]
    stage = dw["open_stage"]
    if stage == 0 and (abs(T_hat) < p["T_open_th_nm"] or dw["k_phase"] >= p["n_open_max"]):
        stage = 1
    if stage == 1 and (x <= park_mm(p, dw) + p["x_gts_tol_mm"] or dw["k_phase"] >= p["n_open_max"]):
        stage = 2
    dw["open_stage"] = stage
    if stage == 0:
        # hold what the engine still gives, with margin: the clutch stays locked
        goal = dw["x_kiss_est_mm"] + offset_mm(p, abs(T_hat) + p["T_open_margin_nm"])
        step = p["x_step_mm"]
    elif stage == 1:
        goal = park_mm(p, dw)
        # capacity fades at the jerk-sized torque rate through the nominal slope, down to the
        # kiss belief; what torque is left below it (a wrong belief, the estimate's bias) is
        # small by now, and the rest is travel
        step = p["T_rate_nm_s"][g] * p["inv_k_lin"] * p["dt_s"]
        if x < dw["x_kiss_est_mm"] - p["x_open_margin_mm"]:
            step = p["x_step_mm"]
    else:
        goal = park_mm(p, dw)
        step = p["x_step_mm"]
    dw["x_c_ref_mm"] = rate_limit(dw["x_c_ref_mm"], clamp(goal, lit(goal, 0.0), p["x_full_mm"]), step)
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["w_e_ref_rad_s"] = dw["obs_we"]
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    dw["gear_cmd"] = 0 if stage == 2 else dw["gear"]
    return ST_OPEN_TIMEOUT if dw["k_phase"] == p["n_open_max"] else 0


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
    return dw["obs_wc"] + a * lit(a, p["n_launch_max"]) * p["dt_s"] < p["w_lock_min_rad_s"]


@njit
def creep_end_mm(p, dw):
    """Where the creep stops: the far end of the belief's band, plus the travel into the
    toe that the detection threshold needs, plus what the creep makes while the torque
    estimate catches up (its delay, tau_est_s)."""
    return (dw["x_kiss_est_mm"] + dw["kiss_unc_mm"] + p["x_off_detect_mm"] + p["x_gts_tol_mm"]
            + p["x_creep_rate_mm_s"] * p["tau_est_s"])


@njit
def law_approach(p, dw, u, entry):
    """Go-to-slipping (Section IV-D) under an uncertain kiss point: fast to x_kiss_unc below
    the belief, then, once the engine runs faster than the clutch, creep at x_creep_rate until
    the estimated clutch torque says the disks touch (`kiss_watch`); the found point, less the
    creep made during the estimate's lag, is this shift's kiss point for the closing map."""
    if entry:
        dw["felt"] = 0
    x_fast = dw["x_kiss_est_mm"] - dw["kiss_unc_mm"] - p["x_gts_margin_mm"]
    x_end = creep_end_mm(p, dw)
    # a launch without pedal waits below the band: the car must not creep off by itself
    waiting = dw["launch"] != 0 and u["pedal"] < p["pedal_launch_min"]
    slip_ok = dw["obs_we"] - dw["obs_wc"] >= p["w_slip_gts_rad_s"] and not waiting
    x_prev = dw["x_c_ref_mm"]
    if waiting:
        x = rate_limit(x_prev, x_fast, p["x_step_mm"])
    elif not slip_ok:
        x = rate_limit(x_prev, min(x_prev, x_fast) if x_prev > x_fast else park_mm(p, dw), p["x_step_mm"])
    elif x_prev < x_fast:
        x = rate_limit(x_prev, x_fast, p["x_step_mm"])
    else:
        x = rate_limit(x_prev, x_end, p["x_creep_step_mm"])
    dw["x_c_ref_mm"] = clamp(x, lit(x, 0.0), p["x_full_mm"])
    if u["x_c_meas_mm"] <= x_fast:
        dw["kiss_base_nm"] = dw["T_c_hat_nm"]  # below the band the clutch is surely open
    kiss_watch(p, dw)
    if dw["kiss_detected"] != 0 and dw["felt"] == 0:
        dw["felt"] = 1
        dw["x_shift_kiss_mm"] = dw["kiss_sample_mm"] - p["x_creep_rate_mm_s"] * p["t_kiss_lag_s"]
        dw["kiss_sample_mm"] = dw["x_shift_kiss_mm"]  # what is learned is what this shift used
    dw["T_s_ref_nm"] = 0.0
    dw["T_c_ref_nm"] = 0.0
    dw["gear_cmd"] = dw["target_gear"]
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    _engine_tracking(p, dw, u, entry)
    return 0


@njit
def law_closing(p, dw, u, entry):
    """Slipping-closing, clutch-led (ours), in two stages:

    - handover (`sc_stage` 0): the engine's torque goes to the driver's along a jerk-sized
      ramp and the clutch follows the engine's actual torque (its estimate less the bias), so
      the car's torque is the engine's and an engine that lags its request (air path) changes
      nothing on the clutch side; meanwhile the slip comes down to `s_hold_rad_s` (an upshift
      that enters with the engine still fast) and is held there. A launch holds the engine at
      its launch speed instead, the clutch governing it, until the car is at w_lock_min.
    - landing (`sc_stage` 1, once the engine's torque is there): the engine's request is held
      and the clutch lands the slip.

    Both with a PI on the observed slip (plus its observed rate) around the feedforward
    T_c = T_e_hat - Je (a_c + ds_ref/dt): the clutch is the fast actuator. The slip's
    deceleration r takes clutch torque Je r: it changes at rho = land_share T_rate / Je (the
    rest of the clutch's jerk-sized rate is its reserve to correct the plan), and the landing
    is planned with it, r <= sqrt(r_end^2 + 2 rho s), so that r comes down to r_end just as the
    slip reaches zero (the no-lurch condition, eq. 16, with a torque change the car does not
    feel)."""
    st = 0
    g = dw["target_gear"]
    s = dw["obs_we"] - dw["obs_wc"]
    zero, one = lit(s, 0.0), lit(s, 1.0)
    if entry:
        dw["s_ref_rad_s"] = s if s > zero else zero
        dw["T_slope"] = 0.0
        dw["sc_r0"] = 0.0
        dw["sc_stage"] = 0
        dw["T_hill_nm"] = 0.0
    T_goal = governed_torque_nm(p, dw["obs_we"], u["pedal"])
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    launching = dw["launch"] != 0 and dw["obs_wc"] < p["w_lock_min_rad_s"]
    if dw["sc_stage"] == 0 and not launching and not entry:
        there = abs(dw["T_e_ref_nm"] - T_goal) < p["T_there_nm"] and abs(T_hat - T_goal) < p["T_there_nm"] + abs(p["T_there_gain"] * T_goal)
        if (there and s < p["s_hold_rad_s"] + p["s_lead_rad_s"]) or dw["k_phase"] >= p["n_handover_max"]:
            dw["sc_stage"] = 1
    landing = dw["sc_stage"] == 1
    if landing:
        T_goal = dw["T_e_ref_nm"]  # held: the landing has the clutch's whole torque rate
    elif not launching:
        # while the slip comes down, the clutch carries Je r more than the engine gives: the
        # engine gives that much less, so the car gets the driver's torque all along
        T_goal -= p["J_e"] * dw["sc_r0"]
    if s > dw["s_ref_rad_s"] + p["s_flare_rad_s"]:
        # the clutch does not take what the engine gives (its map is off): the engine gives
        # no more than the clutch takes until the slip is back, instead of flaring
        # less the plan's Je r, so that the slip comes back down
        T_take = dw["T_c_hat_nm"] - p["J_e"] * dw["sc_r0"]
        if T_take < zero:
            T_take = zero
        if T_goal > T_take:
            T_goal = T_take
    if launching and dw["obs_wc"] < zero:
        # rolling back on a grade: the pedal's torque cannot hold the car; raise the launch
        # torque (hill start) until it does, never more than the engine has
        dw["T_hill_nm"] = clamp(dw["T_hill_nm"] + p["T_rate_nm_s"][g] * p["dt_s"], zero, p["T_e_max_nm"])
    if launching and T_goal < dw["T_hill_nm"]:
        T_goal = dw["T_hill_nm"]
    torque_ramp(p, dw, T_goal, g)

    rho = p["land_share"] * p["T_rate_nm_s"][g] * p["inv_J_e"]
    s_ref = dw["s_ref_rad_s"]
    if launching:
        # the clutch holds the engine at its launch speed while the car gathers speed
        hold = p["w_e_launch_rad_s"] - dw["obs_wc"]
        s_ref = hold if hold > zero else zero
        r = dw["a_c_rad_s2"]
        dw["sc_r0"] = r if r > zero else zero  # the landing goes on from the rate the car catches up at
        dw["s_ref_rad_s"] = s_ref
    else:
        target = zero if landing else p["s_hold_rad_s"]
        # planned on the observed slip: the reference never runs away from it
        r = slip_decel(dw["sc_r0"], s, target, rho, p["r_land_max_rad_s2"], p["r_end_rad_s2"] if landing else zero,
                       p["inv_t_tail"] if landing else lit(s, 1e9), p["dt_s"])
        dw["sc_r0"] = r
        if not entry:
            s_ref -= r * p["dt_s"]
            # within s_lead of the observed slip: what the clutch could not follow (its torque
            # is rate limited) is not piled up in the loop's integrator
            # never above where it was, though: a slip that runs away from the plan (the
            # clutch takes less than its map says) is the flare limiter's to catch, not hidden
            s_ref = min(clamp(s_ref, s - p["s_lead_rad_s"], s + p["s_lead_rad_s"]), dw["s_ref_rad_s"])
            if not landing and s_ref < target:
                s_ref = target
            if s_ref < p["s_ref_min_rad_s"]:
                s_ref = p["s_ref_min_rad_s"]
                r = zero
            dw["s_ref_rad_s"] = s_ref
    dw["w_e_ref_rad_s"] = dw["obs_wc"] + s_ref
    dw["w_c_ref_rad_s"] = dw["obs_wc"]
    # clutch torque: follow the engine's actual torque, land the slip
    T_hat = u["T_e_est_nm"] - dw["bias_nm"]
    ff = T_hat - p["J_e"] * (dw["a_c_rad_s2"] - r)
    guard = (dw["obs_we"] - p["w_e_min_rad_s"]) * p["inv_guard"]
    if guard < one:
        st |= ST_NOKILL
    Tc_hi = p["T_c_ref_max_nm"] * clamp(guard, zero, one)
    e = s - s_ref
    kp = p["kps"][g]
    if entry:
        # bumpless in position: the torque the map gives at the present bearing reference
        Tc0 = nominal_torque_nm(p, dw["x_c_ref_mm"] - dw["x_shift_kiss_mm"])
        dw["T_c_ref_nm"] = clamp(Tc0, zero, Tc_hi)
        dw["is_"] = pi_bumpless(dw["T_c_ref_nm"], ff, kp, e, p["i2_lim"])
    # the car feels the clutch torque: it moves at most at the jerk-sized rate
    step = p["T_rate_nm_s"][g] * p["dt_s"]
    lo = clamp(dw["T_c_ref_nm"] - step, zero, Tc_hi)
    hi = clamp(dw["T_c_ref_nm"] + step, lo, Tc_hi)
    # the slip's observed rate against the plan says the torque error at once: Je (ds/dt + r)
    ff += p["kd_s"] * p["J_e"] * (dw["a_e_rad_s2"] - dw["a_c_rad_s2"] + r)
    Tc_ref, i = pi_step(kp, p["kis_dt"][g], e, ff, dw["is_"], lo, hi, p["i2_lim"])
    loop_info(dw, 1, kp * e, dw["is_"], ff, Tc_ref)
    dw["is_"] = i
    dw["T_c_ref_nm"] = Tc_ref
    x_prev = dw["x_c_ref_mm"]
    if launching and dw["launch_giveup_k"] < 0 and launch_hopeless(p, dw):
        dw["launch_giveup_k"] = dw["k_phase"]
    if launching and dw["launch_giveup_k"] >= 0:
        # a launch the car cannot make: let go of the car at the jerk-sized rate before neutral
        st |= ST_LOCKUP_TIMEOUT
        dw["x_c_ref_mm"] = rate_limit(x_prev, park_mm(p, dw), p["T_rate_nm_s"][g] * p["inv_k_lin"] * p["dt_s"])
    elif dw["k_phase"] > (p["n_launch_max"] if dw["launch"] != 0 else p["n_sc_max"]) and not launching:
        st |= ST_LOCKUP_TIMEOUT
        if guard >= one:
            dw["x_c_ref_mm"] = rate_limit(x_prev, p["x_full_mm"], p["x_lock_step_mm"])
    else:
        # the bearing position for Tc_ref, led by the actuator's time constant so that the
        # clutch's torque arrives when the plan needs it (a first-order loop follows
        # x + tau_x dx/dt without lag)
        x = dw["x_shift_kiss_mm"] + offset_mm(p, Tc_ref)
        # the lead before its 1/dt is held below 2^-3 mm: a lead of 2^-3 / dt = 125 mm is past
        # either end of the travel (x < 44 mm: a kiss point <= 12 plus a travel < 32; x_full <= 12),
        # where x + lead is clamped alike;
        # typed with the 7 integer bits of a travel's difference, the next product would round it
        # to 2^-24 mm, which the 1/dt makes 6e-5 mm of bearing command
        lead = bound(p["x_lead_gain"] * p["tau_x_s"] * (x - dw["x_slow_mm"]), -3) * p["inv_dt"]
        dw["x_slow_mm"] = x
        if entry:
            lead = zero
        dw["x_c_ref_mm"] = rate_limit(x_prev, clamp(x + lead, zero, p["x_full_mm"]), p["x_step_mm"])
    dw["T_s_ref_nm"] = 0.0
    dw["gear_cmd"] = g
    kiss_watch(p, dw)
    return st
