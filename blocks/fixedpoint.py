"""Fixed-point arithmetic for the integer TCU: int32 storage, int64 products, round to
nearest, saturating stores that count their overflows.

A value v with `frac` fraction bits (Q format Qm.frac, m + frac = 31 plus the sign) is stored
as the int32 round(v * 2^frac); the formats of the TCU's signals are in controller.qformats.
The helpers take and return int64 (numba widens int32 arithmetic to int64 anyway, and wraps int64
silently): a product of two int32 fits in int64 with room for the rounding constant, and the
store into an int32 field goes through `sat32`, which clamps instead of truncating and counts.

Rounding: to nearest, ties toward +infinity (TI IQmath's convention: add half an LSB, then an
arithmetic shift right, which floors on negative numbers too). numba's `>>` on a signed int is
arithmetic (floor), as Python's is, so the jitted helpers and the Python-integer oracles of
`tests/blocks/test_fixedpoint.py` agree bit for bit.

Integrators and filter states keep `GUARD` extra fraction bits (Infineon's fixed-point PI):
without them an increment below half an LSB rounds to nothing, and a low-pass or integrator
stops short of its input by up to (1 - a)^-1 / 2 LSB (a dead band; the test shows it).

No division at run time: a quotient of two run-time values (the bias fit's b1 = cov / var)
comes from a Newton-Raphson reciprocal and an exact correction (`q_div`), a square root (the
landing's, the cone's, the tracker's stopping distance) from the bit-by-bit integer square
root (`q_sqrt`): shifts, multiplies, adds and compares only, as an ECU without a divider runs
them, and each result correctly rounded (tested against Python's integers); a table's index
is a multiply by the precomputed reciprocal of its spacing (controller.clutch_model).

CMSIS-DSP's q31 functions wrap on overflow and have no anti-windup; these saturate and count.
"""
from blocks.jit import njit

INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
GUARD = 8  # extra fraction bits of integrator and filter states


@njit
def round_shift(x, s):
    """x / 2^s rounded to nearest, ties toward +inf (s >= 1); x / 2^0 = x. s < 0 shifts left,
    and a result beyond int32 comes out as INT32_MAX + 1 or INT32_MIN - 1 (int64 would wrap
    silently), which the store's `sat32` then clamps and counts."""
    if s >= 1:
        return (x + (1 << (s - 1))) >> s
    if s == 0:
        return x
    k = -s
    if x > (INT32_MAX >> k):
        return INT32_MAX + 1
    if x < (INT32_MIN >> k):
        return INT32_MIN - 1
    return x << k


@njit
def sat32(x, overflows, i):
    """`x` clamped to int32; `overflows[i]` counts each clamp."""
    return sat_range(x, INT32_MIN, INT32_MAX, overflows, i)


@njit
def sat_range(x, lo, hi, overflows, i):
    """`x` clamped to [lo, hi] (an int64 field's format, or int32's); `overflows[i]` counts
    each clamp."""
    if x > hi:
        overflows[i] += 1
        return hi
    if x < lo:
        overflows[i] += 1
        return lo
    return x


@njit
def q_mul(a, fa, b, fb, fr):
    """a (fa fraction bits) times b (fb) in the format with fr fraction bits: one int64
    product, one rounding shift. Not saturated (the caller stores through `sat32`)."""
    return round_shift(a * b, fa + fb - fr)


@njit
def q_clamp(x, lo, hi):
    """x within [lo, hi] (same format)."""
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


def to_q(v: float, frac: int) -> int:
    """A float as the nearest integer of `frac` fraction bits (init and tools, not the step)."""
    import math

    return int(math.floor(v * (1 << frac) + 0.5)) if frac >= 0 else int(math.floor(v / (1 << -frac) + 0.5))


# the Newton-Raphson reciprocal's first guess 48/17 - 32/17 d for d in [1/2, 1) (relative error
# at most 1/17), in Q30; three iterations square the error each time (1/17^8 < 2^-32)
_NR_C1 = 3031741621  # round(48/17 2^30)
_NR_C2 = 2021161081  # round(32/17 2^30)
_TWO61 = 1 << 61


@njit
def bit_length(x):
    """The number of bits of x >= 0 (0 for 0), by a binary search of six shifts."""
    n = 0
    for s in (32, 16, 8, 4, 2, 1):
        if x >= (1 << s):
            x >>= s
            n += s
    return n + (1 if x > 0 else 0)


@njit
def _shr(x, s):
    """x >> s for x >= 0 and any s >= 0 (a shift of 64 or more is undefined in LLVM)."""
    return x >> s if s < 63 else 0


@njit
def q_div(n, d):
    """n / d rounded to nearest, ties toward +inf, for |n| <= 2^61 and 1 <= d <= 2^61, without a
    division; the caller puts n in the format it wants the quotient in (n = a << shift). A
    quotient beyond int32 comes out as INT32_MAX + 1 or INT32_MIN - 1 (for sat32 to count).

    The reciprocal of d normalised to [1/2, 1) by Newton-Raphson in Q30, the quotient estimate
    from two partial products (int64 throughout), then the floor quotient made exact by
    comparing q d with |n| (a few steps: the estimate is within 8 of it), then the rounding
    from the remainder."""
    a = n if n >= 0 else -n
    L = bit_length(d)
    dn = d << (31 - L) if L <= 31 else d >> (L - 31)  # in [2^30, 2^31): d / 2^L in Q31
    y = _NR_C1 - ((_NR_C2 * dn) >> 31)  # ~ 2^61 / dn, Q30
    for _ in range(3):
        e = _TWO61 - dn * y  # the residual 1 - dn y in Q61
        y += (y * (e >> 31)) >> 30
    # a / d ~ a y / 2^(30 + L) (y ~ 2^(30 + L) / d), with a = ah 2^30 + al
    ah = a >> 30
    al = a - (ah << 30)
    q = _shr(ah * y, L) + _shr(al * y, 30 + L)
    if q > INT32_MAX + 2:
        q = INT32_MAX + 2  # past int32 either way: no need to be exact
    else:
        while q * d > a:
            q -= 1
        while (q + 1) * d <= a:
            q += 1
    r2 = 2 * (a - q * d)  # twice the remainder, 0 <= r2 < 2 d
    if n >= 0:
        q += 1 if r2 >= d else 0
        return q if q <= INT32_MAX else INT32_MAX + 1
    q += 1 if r2 > d else 0
    return -q if q <= INT32_MAX + 1 else INT32_MIN - 1


@njit
def isqrt_floor(x):
    """floor(sqrt(x)) for 0 <= x < 2^62, bit by bit (the restoring method: shifts, adds and
    compares only)."""
    r = 0
    bit = 1 << 60
    while bit > x:
        bit >>= 2
    while bit != 0:
        if x >= r + bit:
            x -= r + bit
            r = (r >> 1) + bit
        else:
            r >>= 1
        bit >>= 2
    return r


@njit
def q_sqrt(x, fx, fr):
    """sqrt(x) for x >= 0 with fx fraction bits, in the format with fr fraction bits, rounded to
    nearest (x is first brought to 2 fr fraction bits: exact when 2 fr >= fx, else rounded
    once by round_shift); x < 0 gives 0. The brought-up x must stay below 2^62."""
    if x <= 0:
        return 0
    v = round_shift(x, fx - 2 * fr) if fx > 2 * fr else x << (2 * fr - fx)
    q = isqrt_floor(v)
    # round half up: sqrt(v) >= q + 1/2 exactly when v - q^2 > q (integers)
    return q + 1 if v - q * q > q else q
