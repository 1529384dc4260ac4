"""A DBC signal's raw integer to a fixed-point (Q-format) raw and back, in integers only.

A CAN signal is physical = raw * scale + offset (the DBC's factor and offset; hil/amt.dbc's
are decimal: 0.02 rad/s, 0.01 N m, 0.001 mm). A fixed-point receiver of format Qm.f wants
round(physical 2^f); a sender has a Q raw q and sends round((q 2^-f - offset) / scale). Both
are one int64 product, one addition and one rounding shift with constants made here from the
frame table (hil.can.framecodec) and the consumer's fraction bits, so an ECU without an FPU
runs them (the fixed-point TCU's node: hil.nodes.tcuio):

    in:   q   = round_shift(raw * in_mul + in_add, in_shift)      in_mul  = round(scale 2^(f + in_shift))
    out:  raw = round_shift(q * out_mul - out_add, out_shift)     out_mul = round(2^(out_shift - f) / scale)

Each multiplier takes every bit the int64 product leaves it (62 less the signal's raw width on
the way in, less an int32 Q raw's 31 on the way out; with the offset term and the rounding's
half LSB the sum must stay below 2^63, else the DBC is refused), or is exact (a factor times 2^f that is
an integer, 1/factor times 2^-f an integer). Its rounding then moves a result by less than
2^-15 of one LSB for a 16-bit signal, so the conversion is round to nearest (ties toward +inf,
blocks.fixedpoint.round_shift) of the exact value but for a value that close to a tie, and
a decimal factor (a denominator of 2s and 5s) never comes that close without being one
(tests/can/test_qscale.py checks every raw).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from blocks.jit import njit
from blocks.fixedpoint import round_shift
from hil.can.codec import CodecError
from hil.can.framecodec import MAX_SIGNALS

PRODUCT_BITS = 62  # an int64 product's magnitude, less a spare bit
Q_BITS = 31       # a Q raw's magnitude bits (int32)

QSCALE = np.dtype([
    ("is_q", np.int64, (MAX_SIGNALS,)),  # 1: the signal is scaled to/from a Q format; 0: raw as is
    ("frac", np.int64, (MAX_SIGNALS,)),
    ("in_mul", np.int64, (MAX_SIGNALS,)), ("in_add", np.int64, (MAX_SIGNALS,)), ("in_shift", np.int64, (MAX_SIGNALS,)),
    ("out_mul", np.int64, (MAX_SIGNALS,)), ("out_add", np.int64, (MAX_SIGNALS,)),
    ("out_shift", np.int64, (MAX_SIGNALS,)),
])


def _exact(x: float) -> Fraction:
    """A DBC factor or offset as the decimal it is written as (0.02, not its binary float)."""
    return Fraction(repr(float(x)))


def _shift_for(value: Fraction, mul_bits: int) -> int:
    """The shift s >= 0 that makes value 2^s an integer of `mul_bits` bits (0 if value is an
    integer: exact as it is)."""
    if value.denominator == 1:
        return 0
    return max(0, mul_bits - 1 - math.floor(math.log2(value)))


def q_scaling(tab, fracs, names=()) -> np.void:
    """The scaling record of frame table `tab` for a consumer whose signal i has `fracs[i]`
    fraction bits (None: not a Q value, its raw passes as is); `names`: the signals' names,
    for the error a factor that cannot be scaled raises (CodecError, one line)."""
    out = np.zeros(1, QSCALE)[0]
    for i in range(int(tab["n_sig"])):
        f = fracs[i] if i < len(fracs) else None
        if f is None:
            continue
        name = names[i] if i < len(names) else f"signal {i}"
        scale, offset, bits = _exact(tab["scale"][i]), _exact(tab["offset"][i]), int(tab["bits"][i])
        if scale <= 0:
            raise CodecError(f"{name}: factor {float(scale)} (a Q scaling needs a positive one)")
        s_in = _shift_for(scale * Fraction(2) ** f, PRODUCT_BITS - bits)
        s_out = _shift_for(Fraction(2) ** -f / scale, PRODUCT_BITS - Q_BITS)
        two = Fraction(2)
        ints = {"in_mul": round(scale * two ** (f + s_in)), "in_add": round(offset * two ** (f + s_in)),
                "out_mul": round(two ** (s_out - f) / scale), "out_add": round(offset * two ** s_out / scale)}
        for what, width, s in (("in", bits, s_in), ("out", Q_BITS, s_out)):
            m, add = ints[f"{what}_mul"], ints[f"{what}_add"]
            # what round_shift adds up: the largest product, the offset term and the half LSB
            total = (abs(m) << width) + abs(add) + (1 << max(s - 1, 0))
            if m == 0 or total >= 1 << 63:
                raise CodecError(f"{name}: factor {float(scale)}, offset {float(offset)} and Q.{f}: the {what} "
                                 "conversion does not fit an int64 (product, offset and rounding below 2^63)")
        out["is_q"][i] = 1
        out["frac"][i] = f
        out["in_shift"][i] = s_in
        out["out_shift"][i] = s_out
        for k, v in ints.items():
            out[k][i] = v
    return out


@njit
def q_from_raw(sc, i, raw):
    """Signal i's raw integer as the consumer's Q raw (int64, not yet saturated)."""
    if sc["is_q"][i] == 0:
        return raw
    return round_shift(raw * sc["in_mul"][i] + sc["in_add"][i], sc["in_shift"][i])


@njit
def raw_from_q(sc, i, q):
    """The raw integer that sends Q raw `q` as signal i (the encoder clamps it to the range)."""
    if sc["is_q"][i] == 0:
        return q
    return round_shift(q * sc["out_mul"][i] - sc["out_add"][i], sc["out_shift"][i])
