"""Dry clutch characteristic Tc(x): the torque capacity at bearing position x.

Our choice of shape (the paper's Fig. 2 is lost): zero up to the kiss point, a quadratic toe of
length x_toe (the cushion spring starts compressing), then linear up to the capacity at full
travel. The curve is C1 so that the torque loops see no kink. Wear (curves a, b, c) moves the
kiss point out and lowers the capacity; see plant.params.WEAR_CURVES.
"""
from blocks.jit import njit


@njit
def clutch_capacity_nm(p, x_mm):
    """Torque capacity in N m at bearing position `x_mm` (mm, 0 = fully open)."""
    d = x_mm - p["x_kiss_mm"]
    if d <= 0.0:
        return 0.0
    if x_mm > p["x_full_mm"]:
        d = p["x_full_mm"] - p["x_kiss_mm"]
    if d < p["x_toe_mm"]:
        return p["c_toe"] * d * d
    return p["k_lin"] * (d - 0.5 * p["x_toe_mm"])
