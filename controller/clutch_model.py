"""The TCU's own belief of the clutch characteristic and its inverse (the closing's bearing map).

Nominal shape (our choice, the paper's Fig. 2 is lost): zero up to the kiss estimate, a
quadratic toe of length x_toe, then linear with slope k_lin; C1 at the joint, so
c_toe = k_lin / (2 x_toe). Only the kiss point is learned (`controller.kiss`); within a shift
the landing's integral moves the map for the rest of the mismatch with the true curve
(controller.closing).

The inverse x(T) - x_kiss is a calibration table, uniform in torque: a lookup is one multiply,
one truncation and one interpolation, and the square root of the toe is taken in init only.
"""
import math

from blocks.jit import njit
from controller.params import N_INV_TAB
from controller.precision import bound, lit


@njit
def nominal_torque_nm(p, d_mm):
    """Torque of the nominal curve at `d_mm` past the kiss point (init and tests)."""
    zero = lit(d_mm, 0.0)
    if d_mm <= zero:
        return zero
    if d_mm < p["x_toe_mm"]:
        return p["c_toe_nm_mm2"] * d_mm * d_mm
    return p["k_lin_nm_mm"] * (d_mm - lit(d_mm, 0.5) * p["x_toe_mm"])


@njit
def nominal_offset_exact_mm(p, T_nm):
    """Exact inverse of `nominal_torque_nm` (init only: square root)."""
    if T_nm <= 0.0:
        return 0.0
    if T_nm < p["T_toe_nm"]:
        return math.sqrt(T_nm / p["c_toe_nm_mm2"])
    return T_nm * p["inv_k_lin"] + 0.5 * p["x_toe_mm"]


@njit
def clutch_model_init(p):
    """Fill the toe constants and the inverse table (needs k_lin, x_toe, T_c_ref_max)."""
    p["c_toe_nm_mm2"] = p["k_lin_nm_mm"] / (2.0 * p["x_toe_mm"])
    p["T_toe_nm"] = 0.5 * p["k_lin_nm_mm"] * p["x_toe_mm"]
    p["inv_k_lin"] = 1.0 / p["k_lin_nm_mm"]
    dT = p["T_c_ref_max_nm"] / N_INV_TAB
    p["inv_dT_tab"] = 1.0 / dT
    for i in range(N_INV_TAB + 1):
        p["inv_tab_mm"][i] = nominal_offset_exact_mm(p, i * dT)
    p["x_off_detect_mm"] = nominal_offset_exact_mm(p, p["T_kiss_detect_nm"])


@njit
def offset_mm(p, T_nm):
    """Bearing travel past the kiss point that the nominal curve needs for `T_nm` (table)."""
    q = T_nm * p["inv_dT_tab"]
    if q >= lit(q, N_INV_TAB):
        return p["inv_tab_mm"][N_INV_TAB]
    if not q > lit(q, 0.0):  # also NaN
        return lit(q, 0.0)
    i = int(q)
    f = q - lit(q, i)
    return bound(p["inv_tab_mm"][i] + f * (p["inv_tab_mm"][i + 1] - p["inv_tab_mm"][i]), 5)  # a travel, < 32 mm

