"""Per-gear gain design (our replacement for the paper's lost Table II) and derived constants.

C2, clutch speed -> Tc_ref, on the reduced model (6): Jv[g] dw_c/dt = Tc - TL. With
C2(s) = KP2 (1 + KI2/s) the closed loop (ideal torque loop) is

    w_c / w_c_ref = b2 (s + KI2) / (s^2 + b2 s + b2 KI2),   b2 = KP2[g] / Jv[g],

so KP2[g] = b2 Jv[g] gives every gear the same closed loop, and the paper's single KI = 1.9
(constant over the gears while KP changes) is read as the integral rate KI2 in 1/s of this
series form. C3, engine speed -> Te - Tc, on (5): Je dw_e/dt = Te - Tc, in the same form:
KP3 = b3 Je, KI3 = 25 1/s; Je does not depend on the gear, so neither does KP3. C4 keeps the
paper's parallel-form numbers with x in mm and T in N m. The synchronizer loop (ours) acts on
the clutch-side inertia Jc alone (gearbox in neutral): KP5 = b5 Jc, series KI5.

Everything here runs once, in init: exp, sqrt and division are allowed here and nowhere in
the step.
"""
from blocks.codes import TICK_S
from blocks.jit import njit
from controller.clutch_model import clutch_model_init
from controller.estimator import observer_gains
from controller.filters import lowpass_coeffs
from controller.params import KISS_BUF, N_GEARS


@njit
def _ticks(t_s, dt_s):
    n = int(t_s / dt_s + 0.5)
    return n if n > 0 else 1


@njit
def tcu_design(p):
    """Fill every derived field of the TCU parameter record `p`."""
    p["dt_s"] = TICK_S
    dt = TICK_S
    p["i_tot"][0] = 0.0
    p["jv"][0] = p["J_c"]
    for g in range(1, N_GEARS + 1):
        it = p["i_g"][g - 1] * p["i_d"]
        p["i_tot"][g] = it
        p["jv"][g] = p["J_c"] + p["J_w"] / (it * it)
    p["inv_dt"] = 1.0 / dt
    for g in range(N_GEARS + 1):
        p["inv_jv"][g] = 1.0 / p["jv"][g]
        p["inv_jev"][g] = 1.0 / (p["J_e"] + p["jv"][g])
    for g in range(N_GEARS + 1):
        # slip loop: the slip responds to the clutch torque through Je Jv / (Je + Jv)
        p["kps"][g] = p["b_s_1_s"] * p["J_e"] * p["jv"][g] / (p["J_e"] + p["jv"][g])
        p["kis_dt"][g] = p["kps"][g] * p["KIs_1_s"] * dt
    p["kp3"] = p["b3_1_s"] * p["J_e"]
    p["ki3_dt"] = p["kp3"] * p["KI3_1_s"] * dt
    p["kp5"] = p["b5_1_s"] * p["J_c"]
    p["ki5_dt"] = p["kp5"] * p["KI5_1_s"] * dt
    p["i3_lim"] = p["T_e_max_nm"] - p["T_e_min_nm"]
    p["i2_lim"] = p["T_c_ref_max_nm"]
    p["i5_lim"] = p["T_s_max_nm"]

    p["inv_J_e"] = 1.0 / p["J_e"]
    p["inv_t_tail"] = 1.0 / p["t_land_tail_s"]
    p["a_lock"], p["b_lock"], _ = lowpass_coeffs(p["tau_lock_s"], dt)
    a, b, _ = lowpass_coeffs(p["tau_est_s"], dt)
    p["est_a"] = a
    p["est_b"] = b
    g1, g2 = observer_gains(2.0 / p["tau_est_s"], dt)
    p["obs_e_g1"] = g1
    p["obs_e_g2"] = g2
    p["obs_c_g1"] = g1
    p["obs_c_g2"] = g2
    g1, g2 = observer_gains(2.0 / p["tau_acc_s"], dt)
    p["obs_w_g1"] = g1
    p["obs_w_g2"] = g2
    p["bias_forget"] = 1.0 - dt / p["tau_bias_s"]
    p["bias_spread_nm2"] = p["bias_spread_nm"] * p["bias_spread_nm"]

    p["x_step_mm"] = p["x_rate_max_mm_s"] * dt
    # jerk = r_w * i_tot * dTc/dt / J_w (rigid car): the torque rate that gives j_max per gear
    p["T_rate_nm_s"][0] = p["j_max_m_s3"] * p["J_w"] / p["r_w_m"]
    for g in range(1, N_GEARS + 1):
        p["T_rate_nm_s"][g] = p["j_max_m_s3"] * p["J_w"] / (p["r_w_m"] * p["i_tot"][g])
    for g in range(N_GEARS + 1):
        p["T_slope_step"][g] = p["T_rate_nm_s"][g] * dt * dt / p["t_T_smooth_s"]
    p["n_open_max"] = _ticks(p["t_open_max_s"], dt)
    p["n_handover_max"] = _ticks(p["t_handover_max_s"], dt)
    p["n_launch_max"] = _ticks(p["t_launch_max_s"], dt)
    p["n_pull_max"] = _ticks(p["t_pull_max_s"], dt)
    p["x_creep_step_mm"] = p["x_creep_rate_mm_s"] * dt
    p["x_lock_step_mm"] = p["x_lock_rate_mm_s"] * dt
    p["n_lock_soft"] = _ticks(p["t_lock_soft_s"], dt) if p["t_lock_soft_s"] > 0.0 else 0
    p["x_close_step_mm"] = p["x_close_rate_mm_s"] * dt
    p["T_e_step_nm"] = p["T_e_rate_nm_s"] * dt
    p["w_e_up_step"] = p["a_e_up_rad_s2"] * dt
    p["w_e_dn_step"] = p["a_e_dn_rad_s2"] * dt
    p["w_e_jerk_step"] = p["j_e_ref_rad_s3"] * dt * dt
    p["k_track"] = dt / p["tau_track_s"]
    p["k_T_smooth"] = 10.0 * dt / p["t_T_smooth_s"]

    p["n_sync"] = _ticks(p["t_sync_s"], dt)
    p["inv_n_sync"] = 1.0 / p["n_sync"]
    p["inv_t_sync"] = 1.0 / (p["n_sync"] * dt)
    p["n_sync_max"] = _ticks(p["t_sync_max_s"], dt)
    p["n_gts_max"] = _ticks(p["t_gts_max_s"], dt)
    p["n_sc_max"] = _ticks(p["t_sc_max_s"], dt)
    p["n_safe_open"] = _ticks(p["t_safe_open_s"], dt)
    # slip reference: Je * rate <= frac * (engine torque at lock-up - T_e_min)
    p["inv_guard"] = 1.0 / p["w_e_guard_rad_s"]
    clutch_model_init(p)
    p["inv_count"][0] = 0.0
    for n in range(1, KISS_BUF + 1):
        p["inv_count"][n] = 1.0 / n
