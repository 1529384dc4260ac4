"""Discrete PI with feedforward, output saturation, anti-windup and bumpless initialisation.

Form: u[k] = ff[k] + kp e[k] + I[k],  I[k+1] = I[k] + ki_dt e[k]   (ki_dt = KI_parallel * dt)

which is the zero-order-hold discretisation of KP + KI/s (the integrator's state-space
(0, KI, 1, KP) through `cont2discrete(..., "zoh")`). Anti-windup by conditional integration
(ArduPilot's `limit` flag): while the output sits on a bound the integrator may only move away
from it; the integrator itself is clamped to +-i_lim. The bounds (lo, hi) may change every tick,
so a rate limit on the output is handled as a moving saturation and cannot wind up the loop.
"""
from blocks.jit import njit
from controller.precision import lit, within
from controller.saturation import clamp


@njit
def _saturate(u_raw, d, integ, lo, hi, i_lim):
    """Clamp the output to [lo, hi] and keep the integrator increment `d` only where it does not
    push further into the saturation (conditional integration: anti-windup)."""
    zero = lit(d, 0.0)
    if u_raw > hi:
        u = hi
        if d > zero:
            d = zero
    elif u_raw >= lo:
        u = u_raw
    else:
        u = lo
        if d < zero:
            d = zero
    return within(u, lo, hi), clamp(integ + d, -i_lim, i_lim)  # u is a clamp of u_raw


@njit
def pi_step(kp, ki_dt, e, ff, integ, lo, hi, i_lim):
    """(u, next integrator): u within [lo, hi]; lo <= hi is the caller's promise."""
    return _saturate(ff + kp * e + integ, ki_dt * e, integ, lo, hi, i_lim)


@njit
def pi_bumpless(u_prev, ff, kp, e, i_lim):
    """Integrator value that makes this tick's output equal `u_prev` (bumpless transfer)."""
    return clamp(u_prev - ff - kp * e, -i_lim, i_lim)
