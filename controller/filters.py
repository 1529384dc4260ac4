"""First-order filters of the TCU, discretised exactly for the signal each one sees.

Low-pass     H(s) = 1 / (tau s + 1), zero-order hold (exact for a piecewise-constant input such
             as the ECU's torque, held over each tick):
                 x[k+1] = a x[k] + b e[k],   a = exp(-dt/tau), b = 1 - a
Dirty deriv. H(s) = s / (tau s + 1), first-order (triangle) hold (exact for a piecewise-linear
             input such as a speed that integrates a held torque):
                 y[k] = g (e[k] - x[k]),  g = b / dt,  then the low-pass state update above
             i.e. H(z) = g (1 - z^-1) / (1 - a z^-1), which is what
             `scipy.signal.cont2discrete(([1, 0], [tau, 1]), dt, method="foh")` returns.

The ZOH version of the dirty derivative (gain 1/tau) would read a ramp's slope
dt / (tau (1 - a)) ~ 1 + dt/(2 tau) too high: 6 % at tau = 8 ms, dt = 1 ms, which in eq. (7)
is 6 N m of clutch torque bias while the engine decelerates at 500 rad/s^2.
The derivative shares its state with the low-pass of the same signal. a, b, g come from init.
"""
import math

from blocks.jit import njit


@njit
def lowpass_coeffs(tau_s, dt_s):
    """(a, b, g) of the low-pass and the dirty derivative; init-time only (uses exp)."""
    a = math.exp(-dt_s / tau_s)
    b = 1.0 - a
    return a, b, b / dt_s


@njit
def lowpass_step(x, e, a, b):
    """Next low-pass state."""
    return a * x + b * e


@njit
def dirty_derivative(x, e, a, b, g):
    """(derivative estimate of this tick, next state)."""
    return g * (e - x), a * x + b * e
