"""Number formats of the TCU: one source of logic, compiled per record dtype.

The TCU's step functions are generic over the float type of their records. numba compiles
one specialisation per record dtype (its type dispatch), so the float64 reference and the
float32 variant (`controller.variants`) run the same phase machine and laws, written once.

What would silently break float32 is the promotion rule numba shares with numpy: a Python
float literal is float64, an int64 times a float32 is float64. In the step, every constant
and every int that meets a float is therefore written `lit(x, value)`: `value` as a number
of the float type of `x` (a record field or a local of the step). For float64 records it is
the literal itself; for float32 records a float32 constant (LLVM folds the conversion).
`tests/controller/test_controller_float32.py` proves on the compiled code that no double
arithmetic is left in the float32 step.

Plain Python (NUMBA_DISABLE_JIT=1): `lit` returns `value` in the numpy type of `x`.

The fixed-point TCU's types (controller.qtype) exist only once a fixed-point variant has
imported that module; these overloads never import it, so a float run compiles and runs
without the fixed-point machinery (its numba rewrite and its typeof for numpy void) loaded.
"""
import sys

import numpy as np
from numba import types
from numba.extending import overload


def loaded_qtype():
    """controller.qtype if a fixed-point TCU has loaded it, else None: until then no value,
    record or dtype is fixed-point (they are all made by that module)."""
    return sys.modules.get("controller.qtype")


def q_fields(dtype) -> dict:
    """controller.qtype.qfields_of(dtype) for a fixed-point dtype; {} for any other, without
    loading the fixed-point machinery."""
    q = loaded_qtype()
    return q.qfields_of(dtype) if q is not None else {}


def lit(like, value):
    """`value` as a float of the type of `like` (float32 for a float32, float64 otherwise)."""
    if isinstance(like, np.float32):
        return np.float32(value)
    return np.float64(value)


@overload(lit, inline="always")
def _lit_typed(like, value):
    q = loaded_qtype()
    if q is not None and isinstance(like, q.QType):
        return q.q_constant(like, value)
    if q is not None and isinstance(value, q.FloatConstType):  # a literal, handed over by qtype's rewrite
        v = value.value
        if isinstance(like, types.Float) and like.bitwidth == 32:
            return lambda like, value: np.float32(v)
        return lambda like, value: np.float64(v)
    if isinstance(like, types.Float) and like.bitwidth == 32:
        return lambda like, value: np.float32(value)
    return lambda like, value: np.float64(value)


def bound(x, int_bits):
    """`x`, declared below 2^int_bits in magnitude (int_bits: an int literal). Identity for a
    float; in fixed point (controller.qtype) the format x is carried in from here on, saturated
    to it: where the bound numba's typing derives through a chain of operations is far wider
    than the value's range and would cost the next product its fraction bits."""
    return x


@overload(bound, inline="always", prefer_literal=True)
def _bound_typed(x, int_bits):
    q = loaded_qtype()
    if q is not None and isinstance(x, q.QType):
        return q.q_bound(x, int_bits)
    return lambda x, int_bits: x


def within(x, a, b):
    """`x`, which lies between `a` and `b` (either order: a clamp's or a rate limit's result,
    a blend of the two). Identity for a float; in fixed point (controller.qtype) x is carried
    in the wider of a's and b's integer parts from here on, saturated to it: typing joins the
    formats of every branch a clamp may return, so its result would keep the integer bits of
    the value it clamped (governed_torque_nm's came out Q20.42 for a torque below 2^10) and
    the next product would round its fraction away."""
    return x


@overload(within, inline="always")
def _within_typed(x, a, b):
    q = loaded_qtype()
    if q is not None and isinstance(x, q.QType):
        return q.q_within(x, a, b)
    return lambda x, a, b: x


def as_float(x):
    """`x` as a float64: the rig's glue between a TCU of any variant and float64 records (the
    plant's commands, the signals); a float is converted as a store would, a fixed-point value
    (controller.qtype) is its raw times 2^-f. Never inside the step."""
    return np.float64(x)


@overload(as_float, inline="always")
def _as_float_typed(x):
    q = loaded_qtype()
    if q is not None and isinstance(x, q.QType):
        return q.q_as_float(x)
    return lambda x: np.float64(x)


def nested_record(r):
    """`r`, a TCU record held inside another record (a HIL node's state), typed in its number
    format: itself for a float record; a fixed-point record's QRecord (controller.qtype types
    a nested field as plain int32s otherwise). Jitted code only; no run-time cost."""
    return r


@overload(nested_record, inline="always")
def _nested_record_typed(r):
    from numba.np.numpy_support import as_struct_dtype

    q = loaded_qtype()
    if q is not None and isinstance(r, types.Record) and q.qfields_of(as_struct_dtype(r)):
        q_record = q.q_record
        return lambda r: q_record(r)
    return lambda r: r
