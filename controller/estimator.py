"""The TCU's estimates: engine and clutch speed observers, the clutch torque (eq. 7 as an
observer), the ECU torque estimate's bias, and the accelerations the references need.

Speed sensors are noisy (up to 1 rad/s standard deviation on each speed in the envelope of
docs/controller.md) and the ECU's torque estimate is off by several N m and per cent. A
derivative of a measured speed (the paper's eq. 7 with a dirty derivative) turns 1 rad/s of
noise into tens of N m of torque noise; so every speed the control laws use comes out of a
model-based observer, and the clutch torque is the observer's disturbance estimate:

Engine side, Je dw_e/dt = T_e - T_c, with the ECU's estimate T_e_est = T_e + b (b: its bias)
as the known input and d = T_c + b as the unknown:

    w_pred = w_hat + dt (T_e_est / Je + v_hat)                v_hat = -d_hat / Je
    e = w_e_meas - w_pred
    w_hat <- w_pred + g1 e,   v_hat <- v_hat + g2 e

(the standard disturbance observer in current-estimator form; both error poles at
z = exp(-bw dt), g1 = 1 - z^2, g2 = (1 - z)^2 / dt, computed in init; bw = 2 / tau_est_s,
so that tau_est_s is the estimate's mean delay, as the low-pass of the paper's eq. 7 was).
Tc_hat = d_hat - b_hat.

The bias b_hat = b0 + b1 T_e_est is learned whenever the clutch is open for sure (the measured
bearing position at least `x_bias_open_mm` below the kiss estimate: more than the belief can be
wrong, so T_c = 0 and d = b), by least squares with forgetting (`_learn_bias`); otherwise it is
held. So an ECU that reports 10 N m or 10 % too much no longer reads as clutch torque that
never vanishes, and the approach can feel the clutch touch.

Clutch and wheel sides: the same observer (a speed and its acceleration), bandwidths
2 / tau_est_s and 2 / tau_acc_s, the clutch side with the synchronizer's cone torque as its
known input (J_c is tiny: the cone decelerates it at thousands of rad/s^2); the clutch's
acceleration enters the closing's landing (the engine must follow it at lock-up), the wheel's
the launch's give-up test. The slip and its rate come from the engine and clutch observers.

The bearing position is low-passed with the engine observer's delay (tau_est_s), so
kiss-point learning pairs a torque and a position of the same age.
"""
import math

from blocks.jit import njit
from controller.filters import lowpass_step
from controller.precision import lit


@njit
def observer_gains(bw_1_s, dt):
    """(g1, g2) of a speed + acceleration observer in current-estimator form with both error
    poles at z = exp(-bw dt): (I - L C) A has the characteristic z^2 - (2 - g1 - g2 dt) z
    + (1 - g1), so g1 = 1 - z^2 and g2 = (1 - z)^2 / dt. Init-time only (exp)."""
    z = math.exp(-bw_1_s * dt)
    return 1.0 - z * z, (1.0 - z) * (1.0 - z) / dt


@njit
def _observe(x, v, y, a_known, g1, g2, dt):
    """(x, v) after one tick: speed x, unknown acceleration v, measurement y, known
    acceleration a_known (rad/s^2) over the tick that ends with y. Predict, then correct with
    y (current-estimator form): the engine's reported torque acted over the tick just ended,
    so the prediction uses this tick's torque and the estimate has no lag from it."""
    x_pred = x + dt * (a_known + v)
    e = y - x_pred
    return x_pred + g1 * e, v + g2 * e


@njit
def _learn_bias(p, dw, T, d):
    """With the clutch surely open d = b, the estimate's bias; fit b = b0 + b1 T_e_est by least
    squares with forgetting (tau_bias): an ECU's error has a gain and an offset part, and the
    engine's torque swings through a wide range in every synchronization (cut, blip), which
    tells them apart. With too little spread in T only the offset moves. The five sums are
    weighted means (weights (1 - f) f^j, j ticks back, over the k ticks learnt so far): n =
    1 - f^k, then the means of T, T^2, d and T d. One division per tick while open (the fit's
    determinant): a fixed-point port divides without a divide (blocks.fixedpoint.q_div)."""
    acc = dw["bias_acc"]
    f = p["bias_forget"]
    # weighted means, not sums: each stays within what it averages whatever tau_bias (a sum
    # with forgetting grows to tau_bias / dt samples' worth), which sizes its fixed-point
    # format; the fit below is the same, its ratios are homogeneous in the sums. Each mean
    # moves by w (x - mean): the state is summed, not multiplied, so a fixed-point state keeps
    # its guard bits (a product takes 31 significant bits of each factor)
    w = lit(f, 1.0) - f
    acc[0] = acc[0] + w * (lit(f, 1.0) - acc[0])
    acc[1] = acc[1] + w * (T - acc[1])
    acc[2] = acc[2] + w * (T * T - acc[2])
    acc[3] = acc[3] + w * (d - acc[3])
    acc[4] = acc[4] + w * (T * d - acc[4])
    n = acc[0]
    var = acc[2] * n - acc[1] * acc[1]  # n^2 times the variance of T
    if var > p["bias_spread_nm2"] * n * n:
        b1 = (n * acc[4] - acc[1] * acc[3]) / var
        if b1 > p["bias_gain_max"]:
            b1 = p["bias_gain_max"]
        elif b1 < -p["bias_gain_max"]:
            b1 = -p["bias_gain_max"]
        dw["bias1"] = b1
    dw["bias0_nm"] = (acc[3] - dw["bias1"] * acc[1]) / n


@njit
def estimator_reset(p, dw, w_e, w_c, T_e, x_c, w_w):
    """Start every observer in steady state at the given measurements (no clutch torque seen
    beyond what the torque estimate says, no bias)."""
    dw["w_e_obs_rad_s"] = w_e
    dw["a_e_dist_rad_s2"] = -T_e * p["inv_J_e"]  # steady: the clutch carries what the engine gives
    dw["w_c_obs_rad_s"] = w_c
    dw["a_c_dist_rad_s2"] = 0.0
    dw["w_w_obs_rad_s"] = w_w
    dw["a_w_obs_rad_s2"] = 0.0
    dw["c_model_on"] = 0
    dw["c_model_was"] = 0
    dw["T_c_model_nm"] = 0.0
    dw["bias_nm"] = 0.0
    dw["bias0_nm"] = 0.0
    dw["bias1"] = 0.0
    for i in range(5):
        dw["bias_acc"][i] = 0.0
    dw["T_c_hat_nm"] = T_e
    dw["x_c_lp_mm"] = x_c
    dw["a_c_rad_s2"] = 0.0
    dw["a_e_rad_s2"] = 0.0


@njit
def _model_switch(p, dw):
    """The clutch torque the laws expect (`T_c_model_nm`, on while `c_model_on`: the closing,
    once the disks are felt) is the observers' known input. Where it switches on or off, the
    disturbance states take over what it carried (or give it back), so no estimate jumps.
    Returns the known torque of this tick (N m) and its acceleration of the clutch shaft."""
    g = dw["target_gear"]
    on = dw["c_model_on"]
    T_k = dw["T_c_ref_nm"] if on != 0 else lit(dw["T_c_ref_nm"], 0.0)
    a_k = T_k * p["kc_accel"][g]
    if on != dw["c_model_was"]:
        if on != 0:
            dw["a_e_dist_rad_s2"] += T_k * p["inv_J_e"]
            dw["a_c_dist_rad_s2"] -= a_k
        else:
            dw["a_e_dist_rad_s2"] -= dw["T_c_model_nm"] * p["inv_J_e"]
            dw["a_c_dist_rad_s2"] += dw["T_c_model_nm"] * p["kc_accel"][dw["gear"]]
        dw["c_model_was"] = on
    dw["T_c_model_nm"] = T_k
    return T_k, a_k


@njit
def estimator_step(p, dw, w_e, w_c, T_e_est, x_c, w_w):
    """Update the estimates from this tick's measurements."""
    dt = p["dt_s"]
    inv_je = p["inv_J_e"]
    T_k, a_k = _model_switch(p, dw)
    we, ve = _observe(dw["w_e_obs_rad_s"], dw["a_e_dist_rad_s2"], w_e, (T_e_est - T_k) * inv_je, p["obs_e_g1"], p["obs_e_g2"], dt)
    dw["w_e_obs_rad_s"] = we
    dw["a_e_dist_rad_s2"] = ve
    d_hat = T_k - p["J_e"] * ve  # clutch torque plus the estimate's bias
    if x_c <= dw["x_kiss_est_mm"] - p["x_bias_open_mm"]:
        _learn_bias(p, dw, T_e_est, d_hat)
    dw["bias_nm"] = dw["bias0_nm"] + dw["bias1"] * T_e_est
    dw["T_c_hat_nm"] = d_hat - dw["bias_nm"]
    dw["a_e_rad_s2"] = (T_e_est - T_k) * inv_je + ve

    # the synchronizer's cone is the clutch shaft's known input: its last command, toward the
    # target (zero outside the synchronization), so the observer follows a shaft the cone
    # decelerates at thousands of rad/s^2 without lag; in the closing, the clutch's expected
    # torque through the car (kc_accel)
    a_cone = dw["sync_dir"] * dw["T_s_ref_nm"] * p["inv_J_c"] + a_k
    wc, ac = _observe(dw["w_c_obs_rad_s"], dw["a_c_dist_rad_s2"], w_c, a_cone, p["obs_c_g1"], p["obs_c_g2"], dt)
    dw["w_c_obs_rad_s"] = wc
    dw["a_c_dist_rad_s2"] = ac
    dw["a_c_rad_s2"] = ac + a_cone

    ww, aw = _observe(dw["w_w_obs_rad_s"], dw["a_w_obs_rad_s2"], w_w, lit(dt, 0.0), p["obs_w_g1"], p["obs_w_g2"], dt)
    dw["w_w_obs_rad_s"] = ww
    dw["a_w_obs_rad_s2"] = aw

    dw["x_c_lp_mm"] = lowpass_step(dw["x_c_lp_mm"], x_c, p["est_a"], p["est_b"])


@njit
def estimator_released(p, dw, w_e_meas):
    """The clutch has just been released for sure (the synchronizer may start): it carries no
    torque, so the disturbance estimate is the ECU estimate's learned bias alone. Setting it
    there spares the kiss detection and the bias fit the observer's settling from the torque
    the clutch carried before (a double pole at 2 / tau_est takes 2 to 3 tau_est)."""
    dw["w_e_obs_rad_s"] = w_e_meas
    dw["a_e_dist_rad_s2"] = -dw["bias_nm"] * p["inv_J_e"]
    dw["T_c_hat_nm"] = lit(dw["bias_nm"], 0.0)
