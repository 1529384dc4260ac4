"""Clutch torque estimator, eq. (7) of the paper, and the wheel acceleration estimate.

    Tc_hat = LP(Te) - Je * d/dt LP(w_e),   LP(s) = 1 / (tau s + 1)

The paper's dirty derivative of w_e is d/dt LP(w_e); we low-pass the ECU's torque through the
same filter so that, for the engine model (1), Je dw_e/dt = Te - Tc, the estimate is LP(Tc):
a lag of tau and no bias when Te moves (a raw Te minus a filtered derivative would be off by
Je (dw_e/dt - LP(dw_e/dt)) during every torque step). With the discretisations of
`controller.filters` (ZOH for the held torque, FOH for the speed) this holds exactly for the
sampled engine: the torque reported at tick k acted over the tick before it, so its low-pass
includes this tick's sample, and

    Tc_hat[k] = LP(Tc_avg)[k]   (Tc_avg: the clutch torque averaged over each tick).

The bearing position is filtered by the same low-pass (`x_c_lp_mm`), so kiss-point learning
pairs a torque and a position of the same age; the clutch speed's dirty derivative (same
filter) is the C1 feedforward while the engine tracks the slip on top of w_c. The wheel acceleration (dirty derivative of the
wheel speed, longer tau against its 0.01 rad/s quantisation) tells the slipping-closing planner
the road load before the clutch closes.
"""
from blocks.jit import njit
from controller.filters import dirty_derivative, lowpass_step


@njit
def estimator_reset(p, dw, w_e, w_c, T_e, x_c, w_w):
    """Start the filters in steady state at the given measurements."""
    dw["est_we"] = w_e
    dw["est_te"] = T_e
    dw["est_xc"] = x_c
    dw["est_ww"] = w_w
    dw["est_wc"] = w_c
    dw["T_c_hat_nm"] = T_e
    dw["x_c_lp_mm"] = x_c
    dw["a_w_rad_s2"] = 0.0
    dw["a_c_rad_s2"] = 0.0


@njit
def estimator_step(p, dw, w_e, w_c, T_e, x_c, w_w):
    """Update the estimates from this tick's measurements."""
    a = p["est_a"]
    b = p["est_b"]
    dwe, xn = dirty_derivative(dw["est_we"], w_e, a, b, p["est_g"])
    dw["est_we"] = xn
    dw["est_te"] = lowpass_step(dw["est_te"], T_e, a, b)
    dw["T_c_hat_nm"] = dw["est_te"] - p["J_e"] * dwe
    dwc, xc = dirty_derivative(dw["est_wc"], w_c, a, b, p["est_g"])
    dw["est_wc"] = xc
    dw["a_c_rad_s2"] = dwc
    dw["est_xc"] = lowpass_step(dw["est_xc"], x_c, a, b)
    dw["x_c_lp_mm"] = dw["est_xc"]
    aw, xw = dirty_derivative(dw["est_ww"], w_w, p["acc_a"], p["acc_b"], p["acc_g"])
    dw["est_ww"] = xw
    dw["a_w_rad_s2"] = aw
