"""A numba number type for fixed point (feasibility prototype of issue 9's route 1): the TCU's
step compiled from its one source on records whose float fields are int32 Q-format raws.

`QType(m, f)` ("Qm.f") is a value v held as the int64 raw round(v 2^f), |v| < 2^m; m and f are
compile-time parameters of the type, so every shift below is a constant and no format is looked
up at run time. The type carries m as well as f: with f alone a product's format cannot be
chosen (two 31-bit raws make a 62-bit product; a second product in int64 would wrap silently).

Arithmetic (typing picks the result's format from the operands'; the raws are int64 throughout):
- `+ -`: exact, at the finer of the two fractions, one more integer bit (m + f kept <= 62,
  else fraction bits are dropped, rounded; m stops at M_CAP, see there).
- `*`: each operand first rounded to at most 31 significant bits, then one exact int64 product
  in Q(ma + mb).(fa + fb): the project's int64 products of int32 operands (fixedpoint.q_mul).
- `< <= > >= == !=`: on the coarser of the two grids (the finer operand rounded to it);
  `min`, `max`: on both raws brought to the finer fraction (exact).
- unary `-`, `abs`: the same format; `int(x)`: toward zero; `math.sqrt`: fixedpoint.q_sqrt.
- `/`: a deferred quotient (`QDiv`), divided by fixedpoint.q_div (no divide instruction) into
  the format it meets: the field it is stored in, the variable it merges with, the other
  operand. A quotient's range is not in its operands' types (the divisor may be one LSB).
- `//`, and a float operand: refused at typing, naming the operation.
Dropped bits are rounded by `fixedpoint.round_shift` (to nearest, ties toward +inf).

Where two branches give one variable different formats (numba unifies them at the merge), the
variable takes the wider integer part and the finer fraction of the two (`QType.unify`).

Constants: `lit(x, value)` (controller.precision). numba types a float literal as float64 (int,
bool and str are its only literal types), so typing would not see the value; a rewrite before
type inference (`LitFloatLiterals`) hands lit's float literal over as a `FloatConst`, and the
constant gets its own format (`const_format`: its integer bits, the rest of 31 as fraction).
Not x's format: x's may not hold the value (3.0 beside a fraction in [0, 1), 1e9 beside a slip)
or may round it to nothing (1e-9). An int value (a tick count) is a Q16.0, saturated (an int
literal: its own bits). A run-time float value (no literal to see) takes x's format, converted
in float; the step has none left once LLVM has folded its constants (its IR is tested).

Ranges: the integer bits are a bound derived through every operation, and through a chain of
sums, products and merges it grows far past the value's range (law_closing's bearing target
came out Q29.33, its lead term Q41.21): the next product then rounds away the fraction. Where
that happens the source says the range: `precision.bound(x, int_bits)` (identity in float).

Records: a fixed-point record is a numpy structured record whose float fields are int32 raws
(or int64 raws: a state that accumulates its own increments keeps guard bits past what its
range leaves in an int32, `fixed_dtype`'s `guard`, read and stored whole, saturated to its
format's range and counted alike); each such field's numpy title says its format ("i3 Q9.22":
a title is part of the dtype, so numba's dispatcher, which caches a record's type by its dtype, tells two formats apart; dtype
metadata is not compared and would not). numba types the record as a `QRecord`: a read
`r["i3"]` is a QType(9, 22) (the int32 loaded, sign-extended); a write `r["i3"] = v` rescales v
to the field's format (rounded), saturates it to int32 with `fixedpoint.sat32` and counts each
clamp in the record's own `q_overflow` counters (one per scalar Q field, `overflow_slots`). A
nested array field is a `QArray` (one format for all its elements) or a `QVec` (a format per
element): the int32 array (int64 with guard bits) and the record's counters together, so that a write to an element
rounds, saturates and counts in the field's one slot as a scalar field's store does.
"""
from __future__ import annotations

import math
import operator

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core import ir as nir
from numba.core.errors import ConstantInferenceError, NumbaTypeError
from numba.core.imputils import lower_constant
from numba.core.rewrites import Rewrite, register_rewrite
from numba.core.typing.typeof import _typeof_numpy_scalar
from numba.extending import (
    box,
    intrinsic,
    lower_cast,
    lower_getattr_generic,
    lower_setattr_generic,
    models,
    overload,
    register_model,
    typeof_impl,
)
from numba.np import numpy_support
from numba.np.arrayobj import record_getattr, record_setattr

from blocks.fixedpoint import INT32_MAX, INT32_MIN, q_clamp, q_div, q_sqrt, round_shift, sat32, sat_range, to_q
from blocks.jit import njit
# the types themselves are inert and live apart (controller.qtypes: numba's cache index
# unpickles them in float runs too); this module registers what makes them work
from controller.qtypes import (OVERFLOW_FIELD, WIDTH, FloatConstType, QArray, QDiv, QRecord, QType, QVec, _QElements,  # noqa: F401
                               joined, narrow31, qfields_of)

# a sum's integer bits stop growing here: a loop accumulator (`acc += x[j]`) otherwise widens on
# every pass and numba's type inference, which iterates to a fixpoint, never ends (measured:
# kiss_learn's loop hangs the compiler). Past 2^M_CAP the type no longer proves the range.
M_CAP = 40


# -- the types' models ------------------------------------------------------------------------

@register_model(QType)
class _QModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, ir.IntType(64))


@register_model(QDiv)
class _QDivModel(models.StructModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, [("n", types.int64), ("d", types.int64)])


def _operand(t):
    """The Q format of an operand type, or None (an int is exact with no fraction bits)."""
    if isinstance(t, QType):
        return t
    if isinstance(t, types.IntegerLiteral):
        return QType(max(1, abs(int(t.literal_value)).bit_length()), 0)
    if isinstance(t, (types.Integer, types.Boolean)):
        return QType(31, 0)  # the TCU's ints are int32 counters, gears and flags
    return None


# -- raw access -------------------------------------------------------------------------------

@intrinsic
def _raw(typingctx, q):
    """The int64 raw of a Q value."""
    if not isinstance(q, QType):
        return None

    def codegen(context, builder, sig, args):
        return args[0]

    return types.int64(q), codegen


_MAKERS: dict = {}


def _maker(qt: QType):
    """An intrinsic that makes the int64 raw a value of type `qt` (one per format)."""
    if qt not in _MAKERS:
        @intrinsic
        def mk(typingctx, raw):
            def codegen(context, builder, sig, args):
                return context.cast(builder, args[0], sig.args[0], types.int64)

            return qt(raw), codegen

        _MAKERS[qt] = mk
    return _MAKERS[qt]


@njit
def _int_raw(x):
    return np.int64(x)


def _rawfn(t, like=None):
    """The raw accessor of an operand type (a quotient: divided into `like`'s format)."""
    if isinstance(t, QDiv):
        return _divider(t, narrow31(like))
    return _raw if isinstance(t, QType) else _int_raw


@njit
def _rescale(x, d):
    """The raw x with d fewer fraction bits: rounded when bits are dropped (round_shift), exact
    when they are added (the type bounds the result within int64). d is a compile-time
    constant at every call, so LLVM keeps one branch."""
    if d > 0:
        return round_shift(x, d)
    return x << -d


# -- operators --------------------------------------------------------------------------------

def _pair(a, b, what):
    """(Qa, Qb) when at least one operand is Q and neither is a float, else None; a float with
    a Q is refused naming the operation. A quotient takes the other operand's format."""
    if not (isinstance(a, (QType, QDiv)) or isinstance(b, (QType, QDiv))):
        return None
    if isinstance(a, QDiv) and isinstance(b, QDiv):
        raise NumbaTypeError(f"fixed point: {a} {what} {b}: two quotients meet, neither has a format")
    qa = narrow31(_operand(b)) if isinstance(a, QDiv) and _operand(b) else _operand(a)
    qb = narrow31(_operand(a)) if isinstance(b, QDiv) and _operand(a) else _operand(b)
    if qa is None or qb is None:
        raise NumbaTypeError(f"fixed point: {a} {what} {b}: a float in the fixed-point step "
                             "(write the constant as lit(x, value))")
    return qa, qb


def _sum(a, b, sign):
    ops = _pair(a, b, "+" if sign > 0 else "-")
    if ops is None:
        return None
    qa, qb = ops
    m = max(min(max(qa.m, qb.m) + 1, M_CAP), qa.m, qb.m)
    r = QType(m, min(max(qa.f, qb.f), WIDTH - m))
    da, db, ra, rb, mk = qa.f - r.f, qb.f - r.f, _rawfn(a, qa), _rawfn(b, qb), _maker(r)
    if sign > 0:
        return lambda a, b: mk(_rescale(ra(a), da) + _rescale(rb(b), db))
    return lambda a, b: mk(_rescale(ra(a), da) - _rescale(rb(b), db))


def _narrowed(q: QType) -> int:
    """Fraction bits of q rounded to at most 31 significant bits (an int32-sized factor)."""
    return min(q.f, 31 - q.m)


def _product(a, b):
    ops = _pair(a, b, "*")
    if ops is None:
        return None
    qa, qb = ops
    fa, fb = _narrowed(qa), _narrowed(qb)
    r = QType(qa.m + qb.m, fa + fb)
    da, db, ra, rb, mk = qa.f - fa, qb.f - fb, _rawfn(a, qa), _rawfn(b, qb), _maker(r)
    return lambda a, b: mk(_rescale(ra(a), da) * _rescale(rb(b), db))


def _compare(op, sym):
    def typer(a, b):
        ops = _pair(a, b, sym)
        if ops is None:
            return None
        # decided on the coarser grid (the finer operand rounded to it): a state stored in its
        # field's format meets a value just computed at a finer one, and must compare equal
        # to it where float64 has them equal (go-to-slipping's `x_prev < x_fast` after the
        # rate limit reached x_fast; measured: robust-launch-hill waited for its timeout)
        qa, qb = ops
        f = min(qa.f, qb.f, WIDTH - max(qa.m, qb.m))
        da, db, ra, rb = qa.f - f, qb.f - f, _rawfn(a, qa), _rawfn(b, qb)
        return lambda a, b: op(_rescale(ra(a), da), _rescale(rb(b), db))
    return typer


@intrinsic
def _pack(typingctx, qdiv, n, d):
    """A quotient's value: the two raws."""
    ty = qdiv.instance_type

    def codegen(context, builder, sig, args):
        st = cgutils.create_struct_proxy(ty)(context, builder)
        st.n, st.d = args[1], args[2]
        return st._getvalue()

    return ty(qdiv, n, d), codegen


@intrinsic
def _parts(typingctx, x):
    def codegen(context, builder, sig, args):
        st = cgutils.create_struct_proxy(sig.args[0])(context, builder, value=args[0])
        return context.make_tuple(builder, sig.return_type, (st.n, st.d))

    return types.UniTuple(types.int64, 2)(x), codegen


def _true_divide(a, b):
    """a / b: a deferred quotient (QDiv); an int divisor or dividend is a Q(31).0."""
    ops = _pair(a, b, "/")
    if ops is None:
        return None
    if isinstance(a, QDiv) or isinstance(b, QDiv):
        raise NumbaTypeError(f"fixed point: {a} / {b}: a quotient of a quotient")
    qa, qb = ops
    ty, ra, rb = QDiv(qa, qb), _rawfn(a), _rawfn(b)
    return lambda a, b: _pack(ty, ra(a), rb(b))


def _floor_division(a, b):
    if isinstance(a, (QType, QDiv)) or isinstance(b, (QType, QDiv)):
        raise NumbaTypeError(f"fixed point: {a} // {b}: no floor division of fixed-point values")
    return None


_DIVIDERS: dict = {}


def _divider(t: QDiv, to: QType):
    """The function that divides quotient `t` into format `to` with fixedpoint.q_div: both
    raws rounded to 31 significant bits, the sign moved to the numerator, the numerator shifted
    into the quotient's format (|n| <= 2^61, as q_div needs: correctly rounded while the shift
    is at most 30; past that the divisor is shifted right, rounded, instead). A zero divisor
    gives one past the int32 range (counted by the store, as an overflow)."""
    key = (t, to)
    if key not in _DIVIDERS:
        fa, fb = _narrowed(t.a), _narrowed(t.b)
        da, db = t.a.f - fa, t.b.f - fb
        s = to.f - fa + fb
        sn = min(max(s, 0), 30)  # numerator shift (left)
        sd = s - sn  # > 0: divisor shifted right (rounded); < 0: divisor shifted left
        sd = max(sd, -30)
        sn2 = s - sn - sd  # what is left: numerator rounded right (s < -30)

        @numba.njit
        def divide(x):
            n, d = _parts(x)
            n, d = _rescale(n, da), _rescale(d, db)
            if d < 0:
                n, d = -n, -d
            n = _rescale(n << sn, -sn2) if sn2 < 0 else n << sn
            d = _rescale(d, sd)
            if d == 0:
                return INT32_MAX + 1 if n >= 0 else INT32_MIN - 1
            return q_div(n, d)

        _DIVIDERS[key] = divide
    return _DIVIDERS[key]


for _op in (operator.add, operator.iadd):
    overload(_op)(lambda a, b: _sum(a, b, 1))
for _op in (operator.sub, operator.isub):
    overload(_op)(lambda a, b: _sum(a, b, -1))
for _op in (operator.mul, operator.imul):
    overload(_op)(_product)
for _op in (operator.truediv, operator.itruediv):
    overload(_op)(_true_divide)
for _op in (operator.floordiv, operator.ifloordiv):
    overload(_op)(_floor_division)
for _op, _sym in ((operator.lt, "<"), (operator.le, "<="), (operator.gt, ">"), (operator.ge, ">="),
                  (operator.eq, "=="), (operator.ne, "!=")):
    overload(_op)(_compare(_op, _sym))


@overload(operator.neg)
def _q_neg(a):
    if isinstance(a, QType):
        mk = _maker(QType(a.m, a.f))
        return lambda a: mk(-_raw(a))
    return None


@overload(operator.pos)
def _q_pos(a):
    if isinstance(a, QType):
        return lambda a: a
    return None


@overload(abs)
def _q_abs(a):
    if isinstance(a, QType):
        mk = _maker(QType(a.m, a.f))
        return lambda a: mk(abs(_raw(a)))
    return None


@overload(int)
def _q_int(a):
    """int(x): toward zero, as Python's."""
    if isinstance(a, QType):
        f = a.f

        def impl(a):
            r = _raw(a)
            if f <= 0:
                return r << -f
            return r >> f if r >= 0 else -((-r) >> f)
        return impl
    return None


@overload(math.sqrt)
def _q_sqrt(a):
    """sqrt(x) by fixedpoint.q_sqrt (0 for x < 0, where float gives nan): |x| < 2^m gives a
    root below 2^ceil(m/2), in the int32 format of that range."""
    if isinstance(a, QType):
        m = (a.m + 1) // 2
        fx = a.f
        r = QType(m, 31 - m)
        fr, mk = r.f, _maker(r)
        return lambda a: mk(q_sqrt(_raw(a), fx, fr))
    return None


def _pick(smaller):
    def typer(a, b):
        ops = _pair(a, b, "min" if smaller else "max")
        if ops is None:
            return None
        r = joined(*ops)
        qa, qb = ops
        da, db, ra, rb, mk = qa.f - r.f, qb.f - r.f, _rawfn(a, qa), _rawfn(b, qb), _maker(r)

        def impl(a, b):
            x, y = _rescale(ra(a), da), _rescale(rb(b), db)
            return mk(x if (x < y) == smaller else y)  # min(a, a) and max: either is the answer
        return impl
    return typer


overload(min)(_pick(True))
overload(max)(_pick(False))


# -- the float literals of lit() --------------------------------------------------------------

class FloatConst:
    """A float literal of `lit(x, 3.0)`, handed to typing (numba types a float literal as
    float64: its value would be unknown where the constant's format is chosen)."""

    __slots__ = ("value",)

    def __init__(self, value: float):
        self.value = float(value)


register_model(FloatConstType)(models.OpaqueModel)


@typeof_impl.register(FloatConst)
def _typeof_float_const(val, c):
    return FloatConstType(val.value)


@lower_constant(FloatConstType)
def _lower_float_const(context, builder, ty, pyval):
    return context.get_dummy_value()


@register_rewrite("before-inference")
class LitFloatLiterals(Rewrite):
    """`lit(x, <float literal>)` -> `lit(x, FloatConst(value))`, before type inference, so
    that lit's typing sees the value (every variant: controller.precision gives a float x the
    same constant either way)."""

    def match(self, func_ir, block, typemap, calltypes):
        from controller.precision import lit

        self.func_ir, self.block, self.hits = func_ir, block, {}
        for inst in block.body:
            if not (isinstance(inst, nir.Assign) and isinstance(inst.value, nir.Expr)
                    and inst.value.op == "call" and len(inst.value.args) == 2):
                continue
            try:
                if func_ir.infer_constant(inst.value.func) is not lit:
                    continue
                v = func_ir.infer_constant(inst.value.args[1])
            except ConstantInferenceError:
                continue
            if isinstance(v, float):
                self.hits[id(inst)] = v
        return bool(self.hits)

    def apply(self):
        new = self.block.copy()
        new.clear()
        for inst in self.block.body:
            v = self.hits.get(id(inst))
            if v is not None:
                loc = inst.loc
                var = self.block.scope.redefine("$lit_const", loc)
                g = nir.Global("lit_const", FloatConst(v), loc)
                new.append(nir.Assign(g, var, loc))
                self.func_ir._definitions[var.name] = [g]
                call = inst.value
                inst = nir.Assign(nir.Expr.call(call.func, [call.args[0], var], call.kws, loc, target=call.target),
                                 inst.target, loc)
            new.append(inst)
        return new


def const_format(v: float) -> QType:
    """The int32 format of a constant: its own integer bits (the tightest bound a product can
    use), the rest of 31 as fraction (exact for 0.5, 3.0, ...; 1e-9 and 1e9 both representable)."""
    if v == 0.0:
        return QType(0, 31)
    m = max(-31, math.frexp(abs(v))[1])  # |v| < 2^m
    if math.floor(abs(v) * 2.0 ** (31 - m) + 0.5) >= 2 ** 31:
        m += 1
    return QType(m, 31 - m)


# -- conversions ------------------------------------------------------------------------------

@njit
def _float_raw(v, scale, lo, hi):
    """round(v scale) within [lo, hi] as int64 (folded by LLVM when v is a literal)."""
    y = v * scale + 0.5
    if y >= hi:
        return np.int64(hi)
    if y <= lo:
        return np.int64(lo)
    return np.int64(math.floor(y))


def _bounds(q: QType):
    """The raws of q's range."""
    big = float((1 << min(q.m + q.f, WIDTH)) - 1)
    return -big, big


# lit(x, n) of a run-time int n: a Q16.0, n saturated to it. The ints the step turns into
# numbers are tick counts and indices (below 65 536: 65 s at 1 kHz); typed Q31.0, a product
# with one spends 31 of its 62 bits on an int that uses 13, and the other factor is then
# rounded to nothing (measured: plausibility's lit(dt, age) dt came out 0, every speed step
# a "jump", the TCU in SAFE on its 10th tick). The saturation keeps the bound a proof.
INT_BITS = 16


@njit
def _int_sat(v, hi):
    x = np.int64(v)
    return hi if x > hi else (-hi if x < -hi else x)


def q_constant(q: QType, value_type):
    """The implementation of lit(like: q, value): a float literal in its own format
    (const_format: it is not x's, which may not hold it, 3.0 beside a fraction in [0, 1), or
    may round it to nothing, 1e-9); an int exact, as a Q16.0 (an int literal: in its own
    bits); a run-time float (no literal to see) in q's format."""
    if isinstance(value_type, FloatConstType):
        qt = const_format(value_type.value)
        raw = min(max(to_q(value_type.value, qt.f), -(1 << 31) + 1), (1 << 31) - 1)
        mk = _maker(qt)
        return lambda like, value: mk(np.int64(raw))
    if isinstance(value_type, types.IntegerLiteral):
        mk = _maker(_operand(value_type))
        return lambda like, value: mk(np.int64(value))
    if isinstance(value_type, types.Integer):
        mk, hi = _maker(QType(INT_BITS, 0)), (1 << INT_BITS) - 1
        return lambda like, value: mk(_int_sat(value, hi))
    qt = QType(q.m, q.f)
    scale, (lo, hi), mk = 2.0 ** q.f, _bounds(qt), _maker(qt)
    return lambda like, value: mk(_float_raw(value, scale, lo, hi))


def q_bound(q: QType, int_bits):
    """The implementation of precision.bound(x: q, m): x in Qm.(its fraction within WIDTH),
    saturated to +-2^m (fixedpoint.q_clamp; no counter: no record at hand)."""
    if not isinstance(int_bits, types.IntegerLiteral):
        raise NumbaTypeError("bound(x, int_bits): int_bits must be an int literal")
    m = min(int(int_bits.literal_value), q.m)
    r = QType(m, min(q.f, WIDTH - m))
    d, mk, big = q.f - r.f, _maker(r), (1 << (m + r.f)) - 1
    return lambda x, int_bits: mk(q_clamp(_rescale(_raw(x), d), -big, big))


def q_within(q: QType, a, b):
    """The implementation of precision.within(x: q, a, b): x in the wider of a's and b's
    integer parts (no wider than q's), its fraction kept within WIDTH, saturated to that range
    (fixedpoint.q_clamp, no counter). A clamp returns one of its bounds or a value its
    comparisons put between them, and those compare on the coarser grid, so x may pass a bound
    by half an LSB of that bound's grid: still inside the bound's format, which holds the bound
    with a whole LSB to spare. An int bound counts as its own bits (`_operand`)."""
    qa, qb = _operand(a), _operand(b)
    if qa is None or qb is None:
        raise NumbaTypeError(f"fixed point: within({q}, {a}, {b}): a float bound in the fixed-point step")
    m = min(max(qa.m, qb.m), q.m)
    r = QType(m, min(q.f, WIDTH - m))
    d, mk, big = q.f - r.f, _maker(r), (1 << (m + r.f)) - 1
    return lambda x, a, b: mk(q_clamp(_rescale(_raw(x), d), -big, big))


@lower_cast(QType, QType)
def _cast_q_q(context, builder, fromty, toty, val):
    d = fromty.f - toty.f

    def impl(x):
        return _rescale(x, d)
    return context.compile_internal(builder, impl, types.int64(types.int64), [val])


@lower_cast(QDiv, QType)
def _cast_div_q(context, builder, fromty, toty, val):
    n = narrow31(toty)
    divide, d = _divider(fromty, n), n.f - toty.f

    def impl(x):
        return _rescale(divide(x), d)
    return context.compile_internal(builder, impl, types.int64(fromty), [val])


@lower_cast(types.Float, QType)
def _cast_float_q(context, builder, fromty, toty, val):
    scale, (lo, hi) = 2.0 ** toty.f, _bounds(toty)

    def impl(v):
        return _float_raw(v, scale, lo, hi)
    return context.compile_internal(builder, impl, types.int64(fromty), [val])


@lower_cast(types.Integer, QType)
def _cast_int_q(context, builder, fromty, toty, val):
    f = toty.f

    def impl(v):
        return _rescale(np.int64(v), -f)
    return context.compile_internal(builder, impl, types.int64(fromty), [val])


def q_as_float(q: QType):
    """The implementation of controller.precision.as_float for a Q value: raw 2^-f (the rig's
    glue between a fixed-point TCU and float records, never inside the step)."""
    scale = 2.0 ** -q.f
    return lambda x: np.float64(_raw(x)) * scale


@box(QType)
def _box_q(typ, val, c):
    """To Python as the float it stands for (tests and tools; not in a step)."""
    f = c.builder.sitofp(val, ir.DoubleType())
    f = c.builder.fmul(f, ir.Constant(ir.DoubleType(), 2.0 ** -typ.f))
    return c.pyapi.float_from_double(f)


# -- records ----------------------------------------------------------------------------------


register_model(QRecord)(models.RecordModel)


@typeof_impl.register(np.void)
def _typeof_record(val, c):
    if val.dtype.names and qfields_of(val.dtype):
        return QRecord.from_dtype(val.dtype)
    return _typeof_numpy_scalar(val, c)


_I32 = ir.IntType(32)
_I64 = ir.IntType(64)


def _wide(typ, attr) -> bool:
    """Whether a scalar Q field of record type `typ` is stored in an int64 (`fixed_dtype`'s
    guarded states) rather than an int32."""
    return types.Record.typeof(typ, attr).bitwidth == 64


@register_model(QArray)
@register_model(QVec)
class _QElementsModel(models.StructModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, [("data", fe_type.data), ("ovf", fe_type.ovf)])


def _member(name: str):
    """An intrinsic that reads member `name` ("data": the int32 or int64 array, "ovf": the record's
    counters) of a QArray or QVec."""
    @intrinsic
    def get(typingctx, v):
        if not isinstance(v, _QElements):
            return None

        def codegen(context, builder, sig, args):
            return getattr(cgutils.create_struct_proxy(sig.args[0])(context, builder, value=args[0]), name)

        return getattr(v, name)(v), codegen
    return get


_data, _overflows = _member("data"), _member("ovf")


@lower_getattr_generic(QRecord)
def _qrecord_getattr(context, builder, typ, val, attr):
    q = typ.qfields.get(attr)
    if q is None:
        return record_getattr(context, builder, typ, val, attr)  # numba's
    elem = typ.typeof(attr)
    if isinstance(elem, _QElements):  # the raws' array and the counters, as numba reads them
        out = cgutils.create_struct_proxy(elem)(context, builder)
        out.data = record_getattr(context, builder, typ.plain, val, attr)
        out.ovf = record_getattr(context, builder, typ.plain, val, OVERFLOW_FIELD)
        return out._getvalue()
    if _wide(typ, attr):  # an int64 field: the raw as it is
        ptr = cgutils.get_record_member(builder, val, typ.offset(attr), _I64)
        return builder.load(ptr, align=None if typ.aligned else 1)
    ptr = cgutils.get_record_member(builder, val, typ.offset(attr), _I32)
    raw = builder.load(ptr, align=None if typ.aligned else 1)
    return builder.sext(raw, ir.IntType(64))


@lower_setattr_generic(QRecord)
def _qrecord_setattr(context, builder, sig, args, attr):
    typ, valty = sig.args
    q = typ.qfields.get(attr)
    if q is None or isinstance(typ.typeof(attr), _QElements):
        return record_setattr(context, builder, sig, args, attr)
    target, val = args
    v = context.cast(builder, val, valty, typ.typeof(attr))  # to the field's format, rounded
    ovf_ty = types.Record.typeof(typ, OVERFLOW_FIELD)
    ovf = record_getattr(context, builder, typ, target, OVERFLOW_FIELD)
    slot = q[2]
    if _wide(typ, attr):  # an int64 field: saturated to its format's range, counted alike
        big = (1 << (q[0] + q[1])) - 1

        def store_wide(x, overflows):
            return sat_range(x, -big, big, overflows, slot)
        s = context.compile_internal(builder, store_wide, types.int64(types.int64, ovf_ty), [v, ovf])
        ptr = cgutils.get_record_member(builder, target, typ.offset(attr), _I64)
        builder.store(s, ptr, align=None if typ.aligned else 1)
        return

    def store(x, overflows):
        return sat32(x, overflows, slot)
    s = context.compile_internal(builder, store, types.int64(types.int64, ovf_ty), [v, ovf])
    ptr = cgutils.get_record_member(builder, target, typ.offset(attr), _I32)
    builder.store(builder.trunc(s, _I32), ptr, align=None if typ.aligned else 1)


_WIDE = float(2 ** WIDTH)
_CONVERTERS: dict = {}


def _converter(t, to: QType):
    """A jitted function: a value of type t as the raw of format `to`, int64, not yet
    saturated (the element store saturates and counts)."""
    key = (t, to)
    if key in _CONVERTERS:
        return _CONVERTERS[key]
    if isinstance(t, QType):
        d = t.f - to.f

        def conv(x):
            return _rescale(_raw(x), d)
    elif isinstance(t, QDiv):
        n = narrow31(to)
        divide, d = _divider(t, n), n.f - to.f

        def conv(x):
            return _rescale(divide(x), d)
    elif isinstance(t, types.Float):
        scale = 2.0 ** to.f

        def conv(x):
            return _float_raw(x, scale, -_WIDE, _WIDE)
    elif isinstance(t, types.Integer):
        f = to.f

        def conv(x):
            return _rescale(np.int64(x), -f)
    else:
        raise NumbaTypeError(f"fixed point: {t} stored into a {to} element")
    _CONVERTERS[key] = numba.njit(conv)
    return _CONVERTERS[key]


def _is_index(i):
    return isinstance(i, types.Integer) or (isinstance(i, types.BaseTuple) and all(isinstance(x, types.Integer) for x in i))


@overload(operator.getitem)
def _qarray_getitem(v, i):
    if isinstance(v, QArray) and _is_index(i):
        mk = _maker(v.q)
        return lambda v, i: mk(np.int64(_data(v)[i]))
    return None


@overload(operator.setitem)
def _qarray_setitem(v, i, x):
    if isinstance(v, QArray) and _is_index(i):
        conv, slot = _converter(x, v.q), v.slot
        return lambda v, i, x: _store(_data(v), i, sat32(conv(x), _overflows(v), slot))
    return None


@numba.njit(inline="always")
def _store(data, i, raw):
    data[i] = raw  # within the element's storage: the store saturated it


@overload(operator.getitem, prefer_literal=True)
def _qvec_getitem(v, i):
    if not isinstance(v, QVec):
        return None
    if isinstance(i, types.IntegerLiteral):
        mk = _maker(QType(*v.elems[i.literal_value]))
        return lambda v, i: mk(np.int64(_data(v)[i]))
    raise NumbaTypeError(f"fixed point: {v}[{i}]: elements of different formats need a constant index")


@overload(operator.setitem, prefer_literal=True)
def _qvec_setitem(v, i, x):
    if not isinstance(v, QVec):
        return None
    slot = v.slot
    # int32 elements saturate to int32, int64 ones (guard bits) to their format's m + f bits
    wide = v.data.dtype == types.int64
    bounds = [(-((1 << (m + f)) - 1), (1 << (m + f)) - 1) if wide else (INT32_MIN, INT32_MAX) for m, f in v.elems]
    if isinstance(i, types.IntegerLiteral):
        conv = _converter(x, QType(*v.elems[i.literal_value]))
        lo, hi = bounds[i.literal_value]
        return lambda v, i, x: _store(_data(v), i, sat_range(conv(x), lo, hi, _overflows(v), slot))
    # a ladder: each element's conversion under its index; an index past the elements stores
    # nothing (a step raises nothing; the one run-time index, the bias fit's reset, runs over them)
    if isinstance(i, types.Integer):
        ns = {"_store": _store, "_data": _data, "_overflows": _overflows, "sat_range": sat_range}
        lines = ["def impl(v, i, x):"]
        for k, e in enumerate(v.elems):
            ns[f"c{k}"] = _converter(x, QType(*e))
            lines += [f"    {'if' if k == 0 else 'elif'} i == {k}:",
                      f"        _store(_data(v), {k}, sat_range(c{k}(x), {bounds[k][0]}, {bounds[k][1]}, _overflows(v), {slot}))"]
        exec("\n".join(lines), ns)
        return ns["impl"]
    return None


# -- building fixed-point records (tools and tests, not the step) -----------------------------

def fixed_dtype(dtype: np.dtype, fracs: dict, guard: dict | None = None) -> np.dtype:
    """`dtype` with each float field named in `fracs` ({field: fraction bits}) stored as int32
    Q(31 - f).f raws (a nested array: one format for its elements, or a list: one per element),
    titled with its format; a scalar field named in `guard` ({field: g}) as an int64
    Q(31 - f).(f + g) raw instead (a state that accumulates its own increments: g guard bits
    past what its range leaves in an int32), and an array with a format per element alike,
    element by element; the other fields as they are; plus `q_overflow`,
    one int32 counter per Q field (an array's elements share theirs)."""
    guard = guard or {}
    names, formats, titles = [], [], []
    n_q = 0
    for name in dtype.names:
        sub = dtype.fields[name][0]
        base, shape = sub.subdtype if sub.subdtype else (sub, ())
        if name in fracs and base.kind == "f":
            fr = fracs[name]
            names.append(name)
            per_element = isinstance(fr, (list, tuple))
            # guard bits: a scalar state, or a 1-d array whose elements have formats of their own
            g = int(guard.get(name, 0)) if not shape or per_element else 0
            formats.append((np.int64 if g else np.int32, shape) if shape else (np.int64 if g else np.int32))
            if per_element:  # one format per element (flattened order)
                titles.append(f"{name} " + "|".join(f"Q{31 - int(f)}.{int(f) + g}" for f in fr))
            else:
                titles.append(f"{name} Q{31 - int(fr)}.{int(fr) + g}")
            n_q += 1
        else:
            names.append(name)
            formats.append(sub)
            titles.append(None)
    names.append(OVERFLOW_FIELD)
    formats.append((np.int32, (max(1, n_q),)))
    titles.append(None)
    return np.dtype({"names": names, "formats": formats, "titles": titles})


def overflow_slots(dtype: np.dtype) -> dict:
    """{field: index into the record's q_overflow}."""
    return {k: v[2] for k, v in qfields_of(dtype).items()}


def to_q_raw(v: float, f: int, bits: int = 31) -> int:
    """The raw of v with f fraction bits: rounded to nearest (fixedpoint.to_q), saturated to
    int32 (`bits` 31), or to +-(2^bits - 1) (an int64 field: its format's m + f)."""
    if bits == 31:
        return min(max(to_q(float(v), f), INT32_MIN), INT32_MAX)
    big = (1 << bits) - 1
    return min(max(to_q(float(v), f), -big), big)


def _raw_bits(dtype: np.dtype, name: str) -> int:
    """The magnitude bits scalar Q field `name` of `dtype` saturates to: an int32's 31, or an
    int64 field's format m + f."""
    m, f = qfields_of(dtype)[name][:2]
    return m + f if dtype.fields[name][0] == np.int64 else 31


def raw_for(dtype: np.dtype, name: str, v: float) -> int:
    """The raw that scalar Q field `name` of fixed-point `dtype` stores for the value v: rounded
    to nearest, saturated to the field's int32, or to its format's range in an int64."""
    return to_q_raw(v, qfields_of(dtype)[name][1], _raw_bits(dtype, name))


def q_floats(vals, f) -> np.ndarray:
    """fixedpoint.to_q over an array, unsaturated, as float64s (`f` a fraction count or one per
    element): the same float operations, vectorised (a scaling by 2^f is exact either way);
    a non-finite value stays non-finite."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.floor(np.ldexp(np.asarray(vals, np.float64), f) + 0.5)


def to_q_raws(vals, f, bits: int = 31) -> np.ndarray:
    """to_q_raw over an array (int64), `f` a fraction count or one per element; a non-finite
    value is refused as to_q refuses it."""
    v = np.asarray(vals, np.float64)
    if not np.isfinite(v).all():
        return np.vectorize(to_q_raw)(v, f, bits).astype(np.int64)
    lo, hi = (INT32_MIN, INT32_MAX) if bits == 31 else (-((1 << bits) - 1), (1 << bits) - 1)
    return np.clip(q_floats(v, f), lo, hi).astype(np.int64)


def to_fixed(record, dtype: np.dtype):
    """A new fixed-point record of `dtype` holding `record`'s values (rounded to nearest,
    saturated to int32); for an array of records (a campaign's chunk), the array of them."""
    src = np.asarray(record)
    out = np.zeros(src.shape, dtype)
    q = qfields_of(dtype)
    for name in src.dtype.names:
        if name not in dtype.names:
            continue
        if name in q and q[name][3] is not None:
            fs = np.array([f for _, f in q[name][3]]).reshape(dtype.fields[name][0].shape)
            bits = {m + f for m, f in q[name][3]}  # an int64 array's elements saturate to their m + f
            if dtype.fields[name][0].base == np.int64 and len(bits) != 1:
                raise ValueError(f"{name}: int64 elements of different widths ({sorted(bits)}), which fixed_dtype never makes")
            out[name] = to_q_raws(src[name], fs, bits.pop() if dtype.fields[name][0].base == np.int64 else 31)
        elif name in q:
            out[name] = to_q_raws(src[name], q[name][1], _raw_bits(dtype, name))
        else:
            out[name] = src[name]
    return out[()] if out.ndim == 0 else out


def value_of(record, name: str):
    """A field of a fixed-point record (or of an array of them) as the float(s) it stands for."""
    q = qfields_of(record.dtype).get(name)
    if q is None:
        return record[name]
    if q[3] is not None:
        scale = np.array([2.0 ** -f for _, f in q[3]]).reshape(record.dtype.fields[name][0].shape)
        return np.asarray(record[name], dtype=np.float64) * scale
    return np.asarray(record[name], dtype=np.float64) * 2.0 ** -q[1]


# -- glue: fixed-point records inside other records, raws in and out (not in a step) -----------

@intrinsic
def q_record(typingctx, r):
    """A fixed-point record nested in another record (a HIL node's state) as its QRecord: numba
    types a nested field from its dtype as a plain Record (int32 fields), not through
    `typeof` as it does a record passed in. The same pointer; only the type changes."""
    if not isinstance(r, types.Record) or isinstance(r, QRecord):
        return None
    q = QRecord.from_dtype(numpy_support.as_struct_dtype(r))

    def codegen(context, builder, sig, args):
        return args[0]

    return q(r), codegen


def q_raw(x):
    """The int64 raw of a Q value (jitted code only)."""
    raise TypeError("q_raw: jitted code only")


@overload(q_raw, inline="always")
def _q_raw_typed(x):
    if isinstance(x, QType):
        return lambda x: _raw(x)
    return None


def q_of_raw(like, raw):
    """The Q value of `like`'s format whose raw is the int64 `raw` (jitted code only): a value
    scaled into that format in integers (hil.can.qscale)."""
    raise TypeError("q_of_raw: jitted code only")


@overload(q_of_raw, inline="always")
def _q_of_raw_typed(like, raw):
    if isinstance(like, QType) and isinstance(raw, types.Integer):
        mk = _maker(QType(like.m, like.f))
        return lambda like, raw: mk(raw)
    return None
