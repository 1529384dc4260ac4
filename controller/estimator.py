"""Clutch torque estimator, eq. (7) of the paper, and the wheel acceleration estimate.

    Tc_hat = LP(Te) - Je * d/dt LP(w_e),   LP(s) = 1 / (tau s + 1)

The paper's dirty derivative of w_e is d/dt LP(w_e); we low-pass the ECU's torque through the
same filter so that, for the engine model (1), Je dw_e/dt = Te - Tc, the estimate is exactly
LP(Tc): a lag of tau and no bias when Te moves (a raw Te minus a filtered derivative would be
off by Je (dw_e/dt - LP(dw_e/dt)) during every torque step). The bearing position is filtered
the same way (`x_c_lp_mm`), so kiss-point learning pairs a torque and a position of the same age.

The wheel acceleration (dirty derivative of the wheel speed, longer tau against its 0.01 rad/s
quantisation) tells the slipping-closing planner the road load before the clutch closes.
"""
from blocks.jit import njit
from controller.filters import dirty_derivative, lowpass_step


@njit
def estimator_reset(p, dw, w_e, T_e, x_c, w_w):
    """Start the filters in steady state at the given measurements."""
    dw["est_we"] = w_e
    dw["est_te"] = T_e
    dw["est_xc"] = x_c
    dw["est_ww"] = w_w
    dw["T_c_hat_nm"] = T_e
    dw["x_c_lp_mm"] = x_c
    dw["a_w_rad_s2"] = 0.0


@njit
def estimator_step(p, dw, w_e, T_e, x_c, w_w):
    """Update the estimates from this tick's measurements."""
    a = p["est_a"]
    b = p["est_b"]
    dwe, xn = dirty_derivative(dw["est_we"], w_e, a, b, p["inv_tau_est"])
    dw["est_we"] = xn
    T_lp = dw["est_te"]
    dw["est_te"] = lowpass_step(T_lp, T_e, a, b)
    dw["T_c_hat_nm"] = T_lp - p["J_e"] * dwe
    dw["x_c_lp_mm"] = dw["est_xc"]
    dw["est_xc"] = lowpass_step(dw["est_xc"], x_c, a, b)
    aw, xw = dirty_derivative(dw["est_ww"], w_w, p["acc_a"], p["acc_b"], p["inv_tau_acc"])
    dw["est_ww"] = xw
    dw["a_w_rad_s2"] = aw
