"""Per-gear rates and gains (our replacement for the paper's lost Table II) and the other
derived constants of the TCU's parameter record.

- The jerk-sized torque rates: a torque T at the gearbox input drives the car through the
  total ratio i = ig id, so the car's jerk is r_w i dT/dt / J with J the inertia it drives at
  the wheels: J_w + J_c i^2 while the clutch slips (`T_rate_nm_s`: the clutch's torque, the
  synchronizer's reaction), J_w + (J_e + J_c) i^2 while it is locked (`T_fade_rate_nm_s`: the
  engine's torque through the locked clutch). Both give j_max_m_s3 on the TCU's nominal car,
  the locked one less the overshoot of the driveline's first mode (`mode_overshoot`); slipping,
  the clutch side is tiny and the halfshaft's mode overdamped.
- C3, engine speed -> Te - Tc, on (5): Je dw_e/dt = Te - Tc, in series form
  C3(s) = KP3 (1 + KI3/s): KP3 = b3 Je, KI3 = 25 1/s (the paper's). Je does not depend on the
  gear, so neither does KP3.

Everything here runs once, in init: exp, sqrt and division are allowed here and nowhere in
the step.
"""
import numpy as np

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
def mode_overshoot(p, it):
    """How far the car's jerk overshoots a torque ramp's through the locked driveline's first
    mode, at total ratio `it`: the engine and clutch side J1 = (J_e + J_c) it^2 against the car
    J_w on the halfshaft (k_tw, beta_tw) passes a torque step through
    G(s) = (beta s + k) / (J_red s^2 + beta s + k), J_red = J1 J_w / (J1 + J_w), whose zero
    overshoots even where the mode is nearly critically damped. Returns the peak of G's step
    response, averaged over the metrics' 10 ms window, less 1 (integrated here, in init: about
    0.3 in 1st, 0.2 in 4th)."""
    j1 = (p["J_e"] + p["J_c"]) * it * it
    j_red = j1 * p["J_w"] / (j1 + p["J_w"])
    c = p["beta_tw"] / j_red
    w2 = p["k_tw"] / j_red
    h = 1e-4
    n_win = 100  # 10 ms of steps
    z = 0.0
    v = 0.0
    hist = np.zeros(n_win)
    acc = 0.0
    peak = 0.0
    for k in range(20000):  # 2 s: the slowest mode has long settled
        y = z + c / w2 * v if w2 > 0.0 else 1.0
        acc += y - hist[k % n_win]
        hist[k % n_win] = y
        if k >= n_win:
            if acc / n_win > peak:
                peak = acc / n_win
            elif acc / n_win < peak:
                # past the first maximum: a damped second-order response's later maxima are
                # lower (its oscillation decays), so this one is the peak; stopping here
                # makes init 10x cheaper (a campaign inits every variant's TCU)
                break
        a = w2 * (1.0 - z) - c * v
        v += h * a
        z += h * v
    return peak - 1.0 if peak > 1.0 else 0.0


@njit
def _rates(p, dt):
    """The jerk-sized torque rates per gear (index 0: neutral, the ratio taken as 1), their
    S-curves' slope steps and the creep that meets them through the nominal slope."""
    for g in range(N_GEARS + 1):
        it = p["i_tot"][g] if g > 0 else 1.0
        p["T_rate_nm_s"][g] = p["j_max_m_s3"] * (p["J_w"] + p["J_c"] * it * it) / (p["r_w_m"] * it)
        over = 1.0 + (mode_overshoot(p, it) if g > 0 else 0.0)
        p["T_fade_rate_nm_s"][g] = p["j_max_m_s3"] * (p["J_w"] + (p["J_e"] + p["J_c"]) * it * it) / (p["r_w_m"] * it * over)
        p["T_slope_step"][g] = p["T_rate_nm_s"][g] * dt * dt / p["t_T_smooth_s"]
        p["T_fade_slope_step"][g] = p["T_fade_rate_nm_s"][g] * dt * dt / p["t_T_smooth_s"]
        p["kc_accel"][g] = it * it / (p["J_w"] + p["J_c"] * it * it) if g > 0 else 0.0
        p["phi_ratio_max_rad"][g] = it * it * p["T_ratio_wind_nm"] / p["k_tw"] if g > 0 else 0.0
        creep = p["T_rate_nm_s"][g] / p["k_lin_nm_mm"]
        p["x_creep_step_mm"][g] = creep * dt


@njit
def _estimation(p, dt):
    """The observers', the bias fit's, the engine lag's and the landing's per-tick constants."""
    a, b = lowpass_coeffs(p["tau_est_s"], dt)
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
    p["k_tau_e_dt"] = p["k_tau_e"] * dt
    p["inv_t_e_lead"] = 1.0 / p["t_e_lead_s"]
    p["k_offload_dt"] = dt / p["t_offload_s"]
    p["s_hold_step"] = p["a_hold_release_rad_s2"] * dt
    p["T_lag_step_nm"] = p["T_lag_rate_nm_s"] * dt
    p["n_bumpless"] = _ticks(p["t_bumpless_s"], dt)
    p["bias_spread_nm2"] = p["bias_spread_nm"] * p["bias_spread_nm"]


@njit
def tcu_design(p):
    """Fill every derived field of the TCU parameter record `p`."""
    p["dt_s"] = TICK_S
    dt = TICK_S
    p["i_tot"][0] = 0.0
    for g in range(1, N_GEARS + 1):
        p["i_tot"][g] = p["i_g"][g - 1] * p["i_d"]
    p["inv_dt"] = 1.0 / dt
    _rates(p, dt)
    p["kp3"] = p["b3_1_s"] * p["J_e"]
    p["ki3_dt"] = p["kp3"] * p["KI3_1_s"] * dt
    p["ki_land_dt"] = p["J_e"] * p["KI_land_1_s"] * dt
    p["i3_lim"] = p["T_e_max_nm"] - p["T_e_min_nm"]
    p["inv_J_e"] = 1.0 / p["J_e"]
    p["inv_J_c"] = 1.0 / p["J_c"]
    p["rho_land_rad_s3"] = p["T_land_rate_nm_s"] / p["J_e"]
    # the bearing's approach from park to the band: its travel at the actuator's rate, plus two
    # time constants of its loop
    p["t_approach_s"] = (p["x_open_depth_mm"] - p["x_kiss_unc_min_mm"]) / p["x_rate_max_mm_s"] + 2.0 * p["tau_x_s"]
    p["a_lock"], p["b_lock"] = lowpass_coeffs(p["tau_lock_s"], dt)
    _estimation(p, dt)

    p["x_step_mm"] = p["x_rate_max_mm_s"] * dt
    p["n_open_max"] = _ticks(p["t_open_max_s"], dt)
    p["n_T_smooth"] = _ticks(p["t_T_smooth_s"], dt)
    p["n_launch_max"] = _ticks(p["t_launch_max_s"], dt)
    p["n_pull_max"] = _ticks(p["t_pull_max_s"], dt)
    p["x_lock_step_mm"] = p["x_lock_rate_mm_s"] * dt
    p["n_lock_soft"] = _ticks(p["t_lock_soft_s"], dt) if p["t_lock_soft_s"] > 0.0 else 0
    p["x_close_step_mm"] = p["x_close_rate_mm_s"] * dt
    p["T_e_step_nm"] = p["T_e_rate_nm_s"] * dt
    p["w_e_up_step"] = p["a_e_up_rad_s2"] * dt
    p["w_e_dn_step"] = p["a_e_dn_rad_s2"] * dt
    p["w_e_jerk_step"] = p["j_e_ref_rad_s3"] * dt * dt
    p["k_track"] = dt / p["tau_track_s"]
    p["k_T_smooth"] = 10.0 * dt / p["t_T_smooth_s"]

    p["n_sync_max"] = _ticks(p["t_sync_max_s"], dt)
    p["n_gts_max"] = _ticks(p["t_gts_max_s"], dt)
    p["n_sc_max"] = _ticks(p["t_sc_max_s"], dt)
    p["n_safe_open"] = _ticks(p["t_safe_open_s"], dt)
    p["inv_guard"] = 1.0 / p["w_e_guard_rad_s"]
    clutch_model_init(p)
    p["inv_count"][0] = 0.0
    for n in range(1, KISS_BUF + 1):
        p["inv_count"][n] = 1.0 / n
