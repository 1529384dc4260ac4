"""Parameter tables: every tunable in one place with value, unit, range and description.

A block declares its parameters as a `ParamTable`; `table.record(**overrides)` validates the
values and returns a numpy record (a view into a one-element structured array) that jitted code
reads as ``p["name"]``. Derived constants (reciprocals, products) are computed by the block's
``init`` into its parameter record, so the 1 kHz step only multiplies and adds.

`source` says where a value comes from: ``"paper"`` (Glielmo et al. 2006, Section II) or
``"ours"`` (the project's choice: the paper's Tables I-III and Fig. 2 were lost). The tables
are generated into docs/controller.md section 9 (the TCU's) and docs/plant.md (the plant's), and
a test keeps each one the generated one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from blocks.errors import InputError


class ParamError(InputError):
    """A parameter value is missing, unknown, of the wrong shape or out of its range."""


# The tick is the rig's, not a block's (blocks.codes.TICK_S): every table carries it as a
# derived field that its init fills, and refuses it as an override with this reason.
TICK_FIELD = ("dt_s", np.float64, ())
TICK_FIXED = {"dt_s": "the tick is fixed at 1 ms for the whole rig (blocks.codes.TICK_S), not a parameter"}


@dataclass(frozen=True)
class Param:
    name: str
    value: float | int | tuple
    unit: str
    lo: float
    hi: float
    desc: str
    source: str = "ours"
    dtype: type = np.float64
    shape: tuple = ()

    def check(self, value, where: str):
        if not self.shape and isinstance(value, (int, float, np.integer, np.floating)):
            self._check_scalar(float(value), value, where)
            return
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != self.shape:
            raise ParamError(f"{where}{self.name}: expected shape {self.shape or 'scalar'}, got {arr.shape or 'scalar'}")
        if not np.all(np.isfinite(arr)):
            raise ParamError(f"{where}{self.name} = {value!r} is not finite")
        if np.any(arr < self.lo) or np.any(arr > self.hi):
            raise ParamError(
                f"{where}{self.name} = {value!r} {self.unit} is out of range [{self.lo:g}, {self.hi:g}] ({self.desc})"
            )
        if self.dtype is np.int64 and np.any(arr != np.round(arr)):
            raise ParamError(f"{where}{self.name} = {value!r} must be an integer")

    def _check_scalar(self, v: float, value, where: str):
        # check's tests on a number, in plain floats: numpy's reductions cost a parameter set
        # of ~200 scalars several ms, which a campaign's variant-by-variant path pays per variant
        if not math.isfinite(v):
            raise ParamError(f"{where}{self.name} = {value!r} is not finite")
        if v < self.lo or v > self.hi:
            raise ParamError(
                f"{where}{self.name} = {value!r} {self.unit} is out of range [{self.lo:g}, {self.hi:g}] ({self.desc})"
            )
        if self.dtype is np.int64 and not v.is_integer():
            raise ParamError(f"{where}{self.name} = {value!r} must be an integer")


@dataclass
class ParamTable:
    """A named list of `Param` plus derived fields that `init` functions fill in."""

    name: str
    params: list[Param]
    derived: list[tuple[str, type, tuple]] = field(default_factory=list)
    # names that look like parameters but may not be set, with the reason (e.g. the tick)
    fixed: dict[str, str] = field(default_factory=dict)
    # former parameters: accepted in overrides (old files still load) and ignored, with the reason
    retired: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        names = [p.name for p in self.params] + [d[0] for d in self.derived]
        if len(set(names)) != len(names):
            raise ParamError(f"{self.name}: duplicate parameter names")
        self.by_name = {p.name: p for p in self.params}
        self.dtype = np.dtype(
            [(p.name, p.dtype, p.shape) for p in self.params] + [(n, t, s) for n, t, s in self.derived]
        )

    def defaults(self) -> dict:
        return {p.name: p.value for p in self.params}

    def record(self, overrides: dict | None = None, where: str = ""):
        """A validated parameter record; `where` prefixes error messages (e.g. a file name)."""
        values = self.defaults()
        for key, value in (overrides or {}).items():
            if key in self.retired:
                continue
            if key in self.fixed:
                raise ParamError(f"{where}{self.name}.{key}: {self.fixed[key]}")
            if key not in self.by_name:
                raise ParamError(f"{where}{self.name}: unknown parameter '{key}' (known: {', '.join(self.by_name)})")
            values[key] = value
        prefix = f"{where}{self.name}."
        arr = np.zeros(1, dtype=self.dtype)
        rec = arr[0]
        for p in self.params:
            p.check(values[p.name], prefix)
            rec[p.name] = values[p.name]
        return rec

    def retired_in(self, overrides: dict | None) -> list[str]:
        """One note per retired name that `overrides` sets."""
        return [f"{self.name}.{k} is retired and has no effect ({self.retired[k]})" for k in (overrides or {}) if k in self.retired]

    def markdown(self) -> str:
        rows = [f"### `{self.name}`", "", "| name | value | unit | range | source | description |", "|---|---|---|---|---|---|"]
        for p in self.params:
            val = ", ".join(f"{v:g}" for v in p.value) if isinstance(p.value, tuple) else f"{p.value:g}"
            rows.append(f"| `{p.name}` | {val} | {p.unit} | [{p.lo:g}, {p.hi:g}] | {p.source} | {p.desc} |")
        if self.retired:
            rows += ["", "Retired (accepted in scenario files, no effect): " + "; ".join(f"`{k}` ({v})" for k, v in self.retired.items()) + "."]
        return "\n".join(rows) + "\n"


def state_record(dtype: np.dtype):
    """A zeroed record (view into a one-element array) for states, inputs or outputs."""
    return np.zeros(1, dtype=dtype)[0]


def copy_record(record):
    """An independent copy of a record (a view into a new one-element array)."""
    a = np.empty(1, record.dtype)
    a[0] = record
    return a[0]


def retyped(dtype: np.dtype, float_type) -> np.dtype:
    """`dtype` with every float64 field (subarrays too) stored as `float_type`, the rest kept:
    the records of a block's float32 variant, field for field the float64 block's."""
    fields = []
    for name in dtype.names:
        sub = dtype.fields[name][0]
        base, shape = (sub.subdtype if sub.subdtype else (sub, ()))
        fields.append((name, float_type if base == np.float64 else base, shape))
    return np.dtype(fields)


def cast_record(record, dtype: np.dtype):
    """A new record of `dtype` with `record`'s values, field by field (same names); for an
    array of records, the array of them."""
    src = np.asarray(record)
    out = np.zeros(src.shape, dtype)
    for name in dtype.names:
        out[name] = src[name]
    return out[()] if out.ndim == 0 else out
