"""Sensor emulation: quantisation at the resolution of the CAN signal and optional noise.

Noise comes from a Park-Miller generator kept in the plant state, so that a run is the same
jitted and in pure Python and from one process to the next (numpy's generator is not shared
between the two). The Gaussian is approximated by the sum of four uniforms (Irwin-Hall), which
is plenty for sensor noise and keeps the step free of transcendental functions.
"""
import math

from blocks.jit import njit

_M = 2147483647  # 2^31 - 1: Park-Miller "minimal standard" generator, exact in int64


@njit
def _uniform(dw):
    """Uniform sample in (0, 1); advances the generator state `dw["rng"]`."""
    dw["rng"] = (48271 * dw["rng"]) % _M
    return dw["rng"] * (1.0 / _M)


@njit
def gaussian(dw):
    """Approximately standard-normal sample (zero mean, unit variance)."""
    acc = 0.0
    for _ in range(4):
        acc += _uniform(dw)
    # sum of 4 U(0,1): mean 2, variance 4/12
    return (acc - 2.0) * 1.7320508075688772


@njit
def quantise(x, inv_res, res):
    """Round `x` to the nearest multiple of `res` (half away from zero)."""
    q = x * inv_res
    if q >= 0.0:
        return math.floor(q + 0.5) * res
    return -math.floor(-q + 0.5) * res
