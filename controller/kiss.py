"""Kiss-point learning (Section IV-F): where did the torque estimator first see torque?

During go-to-slipping and slipping-closing, the first run of `n_kiss_detect` ticks with
|Tc_hat| >= T_kiss_detect marks the start of transmission; the low-passed bearing position at
the run's first tick (same filter age as Tc_hat), minus the nominal curve's travel for that
torque (`x_off_detect_mm`, from the toe), is this shift's kiss sample. At lock-up the sample
joins a ring buffer; the estimate moves toward the mean of the last `n_kiss_avg` samples by at
most `x_kiss_step_max_mm` per shift and stays within [x_kiss_min_mm, x_kiss_max_mm].
"""
from blocks.jit import njit
from controller.params import KISS_BUF
from controller.precision import bound, lit
from controller.saturation import clamp


@njit
def kiss_reset(p, dw, x_kiss_mm):
    dw["x_kiss_est_mm"] = clamp(x_kiss_mm, p["x_kiss_min_mm"], p["x_kiss_max_mm"])
    dw["kiss_unc_mm"] = p["x_kiss_unc_mm"]  # nothing learned yet: the whole band
    dw["kiss_n"] = 0
    dw["kiss_head"] = 0
    for i in range(KISS_BUF):
        dw["kiss_buf"][i] = 0.0
    kiss_arm(dw)


@njit
def kiss_arm(dw):
    """Start looking for this shift's sample."""
    dw["kiss_base_nm"] = dw["T_c_hat_nm"]
    dw["kiss_detected"] = 0
    dw["kiss_run"] = 0
    dw["kiss_cand_mm"] = 0.0


@njit
def kiss_watch(p, dw):
    """One tick of detection; call while the clutch closes from open."""
    if dw["kiss_detected"] != 0:
        return
    # against the estimate's level while the clutch was surely open: what is left of the ECU
    # estimate's bias is no touch
    if dw["T_c_hat_nm"] - dw["kiss_base_nm"] >= p["T_kiss_detect_nm"]:
        if dw["kiss_run"] == 0:
            dw["kiss_cand_mm"] = dw["x_c_lp_mm"]
        dw["kiss_run"] += 1
        if dw["kiss_run"] >= p["n_kiss_detect"]:
            dw["kiss_detected"] = 1
            dw["kiss_sample_mm"] = dw["kiss_cand_mm"] - p["x_off_detect_mm"]
    else:
        dw["kiss_run"] = 0


@njit
def kiss_learn(p, dw):
    """At the end of a shift: fold this shift's sample into the estimate. Returns 1 if it moved."""
    if dw["kiss_detected"] == 0:
        return 0
    # how far off the belief was says how far to search next time: the band shrinks toward
    # x_kiss_unc_min while the samples agree with the estimate and grows when they do not
    miss = abs(dw["kiss_sample_mm"] - dw["x_kiss_est_mm"])
    unc = lit(miss, 0.5) * dw["kiss_unc_mm"] + lit(miss, 2.0) * miss
    dw["kiss_unc_mm"] = clamp(unc, p["x_kiss_unc_min_mm"], p["x_kiss_unc_max_mm"])
    dw["kiss_buf"][dw["kiss_head"]] = dw["kiss_sample_mm"]
    dw["kiss_head"] = (dw["kiss_head"] + 1) % KISS_BUF
    if dw["kiss_n"] < KISS_BUF:
        dw["kiss_n"] += 1
    m = dw["kiss_n"] if dw["kiss_n"] < p["n_kiss_avg"] else p["n_kiss_avg"]
    acc = lit(miss, 0.0)
    for j in range(m):
        acc = bound(acc + dw["kiss_buf"][(dw["kiss_head"] - 1 - j + KISS_BUF) % KISS_BUF], 8)  # < KISS_BUF x 16 mm
    mean = acc * p["inv_count"][m]
    old = dw["x_kiss_est_mm"]
    step = clamp(mean - old, -p["x_kiss_step_max_mm"], p["x_kiss_step_max_mm"])
    dw["x_kiss_est_mm"] = clamp(old + step, p["x_kiss_min_mm"], p["x_kiss_max_mm"])
    kiss_arm(dw)
    return 1 if dw["x_kiss_est_mm"] != old else 0
