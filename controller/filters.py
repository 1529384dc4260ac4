"""The TCU's first-order low-pass, discretised exactly for a piecewise-constant input (zero-order
hold, a value held over each tick):

    H(s) = 1 / (tau s + 1):   x[k+1] = a x[k] + b e[k],   a = exp(-dt/tau), b = 1 - a

a and b come from init (`lowpass_coeffs`, exp is allowed there and nowhere in the step).
"""
import math

from blocks.jit import njit


@njit
def lowpass_coeffs(tau_s, dt_s):
    """(a, b) of the low-pass; init-time only (uses exp)."""
    a = math.exp(-dt_s / tau_s)
    return a, 1.0 - a


@njit
def lowpass_step(x, e, a, b):
    """Next low-pass state."""
    return a * x + b * e


