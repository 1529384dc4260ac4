"""First-order filters of the TCU, discretised exactly (zero-order hold) at the tick period.

Low-pass      H(s) = 1 / (tau s + 1):   x[k+1] = a x[k] + b e[k],  y[k] = x[k]
Dirty deriv.  H(s) = s / (tau s + 1):   y[k] = (e[k] - x[k]) / tau, same state update

with a = exp(-dt/tau), b = 1 - a: the state-space realisations (A, B, C, D) = (-1/tau, 1/tau,
1, 0) and (-1/tau, 1/tau, -1/tau, 1/tau) through `scipy.signal.cont2discrete(..., "zoh")`.
The dirty derivative shares its state with the low-pass of the same signal, so the estimator
(7) gets LP(w_e) and d/dt LP(w_e) from one state. `a`, `b`, 1/tau are computed once in init.
"""
import math

from blocks.jit import njit


@njit
def lowpass_coeffs(tau_s, dt_s):
    """(a, b) of the zoh low-pass; init-time only (uses exp)."""
    a = math.exp(-dt_s / tau_s)
    return a, 1.0 - a


@njit
def lowpass_step(x, e, a, b):
    """Next low-pass state; the output of this tick is the state before the update."""
    return a * x + b * e


@njit
def dirty_derivative(x, e, a, b, inv_tau):
    """(derivative estimate of this tick, next state)."""
    return (e - x) * inv_tau, a * x + b * e
