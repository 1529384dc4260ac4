"""Saturations: the bounds every TCU output and integrator passes through.

Comparisons only (no min/max of arrays, no branches on NaN semantics): a NaN input maps to the
lower bound, so a corrupted value can never leave a block unbounded.
"""
from blocks.jit import njit


@njit
def clamp(v, lo, hi):
    """`v` limited to [lo, hi]; NaN gives `lo`."""
    if v > hi:
        return hi
    if v >= lo:
        return v
    return lo


@njit
def rate_limit(prev, target, step):
    """Move from `prev` toward `target` by at most `step` (>= 0) per call."""
    d = target - prev
    if d > step:
        return prev + step
    if d >= -step:
        return target
    return prev - step
