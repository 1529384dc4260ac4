"""Saturations: the bounds every TCU output and integrator passes through.

Comparisons only (no min/max of arrays, no branches on NaN semantics): a NaN input maps to the
lower bound, so a corrupted value can never leave a block unbounded.

Both results lie between two of their arguments, and say so (`precision.within`, identity in
float): in fixed point the result then carries those arguments' integer bits, not the wider
ones typing joins from every branch.
"""
from blocks.jit import njit
from controller.precision import within


@njit
def clamp(v, lo, hi):
    """`v` limited to [lo, hi]; NaN gives `lo`."""
    if v > hi:
        r = hi
    elif v >= lo:
        r = v
    else:
        r = lo
    return within(r, lo, hi)


@njit
def rate_limit(prev, target, step):
    """Move from `prev` toward `target` by at most `step` (>= 0) per call (the result lies
    between the two)."""
    d = target - prev
    if d > step:
        r = prev + step
    elif d >= -step:
        r = target
    else:
        r = prev - step
    return within(r, prev, target)
