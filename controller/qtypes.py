"""The fixed-point TCU's numba types (controller.qtype's), as inert classes: a Q value, a
deferred quotient, a constant of lit(), a record with Q fields and its nested arrays.

Apart from controller.qtype, which registers their data models, lowering and typing (and a
numba rewrite and a typeof for numpy void), because numba's cache index of a function holds
every signature it was compiled for: a float run that loads a function also compiled for the
fixed-point TCU unpickles these types, and must find them without loading that machinery.
Nothing here registers anything.
"""
from __future__ import annotations

import functools
import re

import numpy as np
from numba import types
from numba.core.typeconv import Conversion
from numba.np import numpy_support

WIDTH = 62  # magnitude bits an intermediate may use: int64 less its sign bit and one spare
OVERFLOW_FIELD = "q_overflow"
_TITLE = re.compile(r"^(\w+) (Q-?\d+\.-?\d+(?:\|Q-?\d+\.-?\d+)*)$")
_FORMAT = re.compile(r"Q(-?\d+)\.(-?\d+)")


class QType(types.Type):
    """A fixed-point value Qm.f: int64 raw, |value| < 2^m, f fraction bits."""

    def __init__(self, m: int, f: int):
        self.m, self.f = int(m), int(f)
        super().__init__(name=f"Q{self.m}.{self.f}{self._suffix}")

    _suffix = ""

    def unify(self, typingctx, other):
        if isinstance(other, QType):
            return joined(self, other)
        return None

    def can_convert_to(self, typingctx, other):
        if isinstance(other, QType):
            return Conversion.unsafe  # a store or a merge may round
        return None

    def can_convert_from(self, typingctx, other):
        if isinstance(other, (types.Integer, types.Float)):
            return Conversion.unsafe  # `r["x"] = 0.0`: a constant into a Q field
        return None


class QDiv(types.Type):
    """A quotient a / b not yet divided: its format is the one it meets (a store's, the
    variable's it merges with at a branch, the other operand's), so that `q_div` divides once,
    into that format. A quotient's range is not in its operands' types (|b| may be one LSB)."""

    def __init__(self, a: QType, b: QType):
        self.a, self.b = QType(a.m, a.f), QType(b.m, b.f)
        super().__init__(name=f"QDiv({self.a}/{self.b})")

    def unify(self, typingctx, other):
        if isinstance(other, QType):
            return narrow31(other)
        return None

    def can_convert_to(self, typingctx, other):
        if isinstance(other, QType):
            return Conversion.unsafe
        return None


def narrow31(q: QType) -> QType:
    """q with at most 31 significant bits (a quotient from q_div is an int32)."""
    return QType(q.m, min(q.f, 31 - q.m))


def joined(a: QType, b: QType) -> QType:
    """The format that holds both: the wider integer part, the finer fraction (within WIDTH)."""
    m = max(a.m, b.m)
    return QType(m, min(max(a.f, b.f), WIDTH - m))


class FloatConstType(types.Dummy):
    def __init__(self, value: float):
        self.value = float(value)
        super().__init__(f"lit_const({self.value!r})")


class QRecord(types.Record):
    """A record whose titled int32 fields are Q raws (formats from the titles)."""

    def __init__(self, fields, size, aligned, qfields):
        self.qfields = dict(qfields)  # name -> (m, f, overflow slot, element formats or None)
        super().__init__(fields, size, aligned)
        self.plain = types.Record(fields, size, aligned)  # the same memory as numba types it: int32s
        self.name = self.name.replace("Record(", "QRecord(", 1)

    @classmethod
    def from_dtype(cls, dtype: np.dtype):
        rec = numpy_support.from_struct_dtype(dtype)
        fields = [(k, {"type": fd.type, "offset": fd.offset, "title": fd.title}) for k, fd in rec.fields.items()]
        return cls(fields, rec.size, rec.aligned, qfields_of(dtype))

    def typeof(self, key):
        q = self.qfields.get(key)
        if q is None:
            return super().typeof(key)
        t = super().typeof(key)
        if isinstance(t, types.NestedArray):
            ovf = super().typeof(OVERFLOW_FIELD)
            if q[3] is not None:
                return QVec(q[3], t, ovf, q[2])
            return QArray(QType(q[0], q[1]), t, ovf, q[2])
        return QType(q[0], q[1])


def qfields_of(dtype: np.dtype) -> dict:
    """{field: (m, f, overflow slot, element formats)} of a fixed-point dtype: one slot of
    `q_overflow` per Q field (an array's elements share theirs); element formats a tuple of
    (m, f) for an array whose elements have formats of their own (a title "bias_acc
    Q9.22|Q16.15|..."), else None (m, f: the first's). Read only: cached per dtype, because
    numba's typeof asks it for every record argument of every call from Python."""
    return _qfields_of(dtype)


@functools.lru_cache(maxsize=256)
def _qfields_of(dtype: np.dtype) -> dict:
    out, slot = {}, 0
    for name in dtype.names:
        title = dtype.fields[name][2] if len(dtype.fields[name]) == 3 else None
        hit = _TITLE.match(title) if title else None
        if hit and hit.group(1) == name:
            fmts = tuple((int(a), int(b)) for a, b in _FORMAT.findall(hit.group(2)))
            out[name] = (*fmts[0], slot, fmts if len(fmts) > 1 else None)
            slot += 1
    return out


class _QElements(types.Type):
    """A nested array field of Q elements: the int32 (or int64) array in the record and the record's
    `q_overflow`, so that a store into an element saturates and counts in the field's slot as
    a store into a scalar field does."""

    def __init__(self, name, data: types.NestedArray, ovf: types.NestedArray, slot: int):
        self.data, self.ovf, self.slot = data, ovf, int(slot)
        super().__init__(name=f"{name}@{slot}{data.shape}")


class QArray(_QElements):
    """A nested array whose elements share one format: `a[i]` / `a[i, j]` a QType."""

    def __init__(self, q: QType, data, ovf, slot):
        self.q = q
        super().__init__(f"QArray({q})", data, ovf, slot)


class QVec(_QElements):
    """A 1-d nested array whose elements have formats of their own (the bias fit's five means: a
    count, a torque sum, a sum of squares ...), indexed by a constant (each element read in
    its format), or set by a run-time int (a ladder over the elements)."""

    def __init__(self, elems, data, ovf, slot):
        self.elems = tuple((int(m), int(f)) for m, f in elems)
        super().__init__("QVec(" + ",".join(f"Q{m}.{f}" for m, f in self.elems) + ")", data, ovf, slot)

