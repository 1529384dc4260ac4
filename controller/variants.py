"""The TCU's number-format variants and their records.

- ``float64``: the reference (controller.tcu's records as they are).
- ``float32``: the same step on float32 records: parameters (derived constants computed in
  float64 by `tcu_init`, then stored in float32, as a calibration tool would flash them),
  states, inputs and outputs; integer fields stay as they are. numba compiles `tcu_step` once
  per record dtype, so the logic is the float64 TCU's, written once (controller.precision).
- ``fixed``: the integer TCU: the same step compiled on fixed-point records (controller.qtype;
  records from controller.fixedrecords, made by `to_variant` from reset float64 ones). In the
  HIL's TCU node it reads and writes the DBC's raw integers (hil.nodes.tcuio).

Which variant ran is a run's `tcu_variant` (metrics.json, `amt-hil sim/run --tcu`).

A float64 TCU whose parameters alone are rounded into a variant's storage (`round_parameters`,
`amt-hil sweep --round-params`) is no number format: it measures the float64 closed loop's own
conditioning, the differences any arithmetic that rounds as finely would make
(docs/controller.md section 10.2).
"""
from __future__ import annotations

import numpy as np

from blocks.params import cast_record, retyped, state_record
from controller.params import TCU, ParamError

VARIANTS = ("float64", "float32", "fixed")
DEFAULT_VARIANT = "float64"
FLOAT_TYPES = {"float64": np.float64, "float32": np.float32}
ROUNDINGS = ("float32", "fixed")  # the storages a float64 TCU's parameters can be rounded into


def check_variant(variant: str, where: str = "") -> str:
    """`variant` if it is one of VARIANTS, else ParamError naming the choices."""
    if variant not in VARIANTS:
        raise ParamError(f"{where}tcu variant {variant!r}: use one of {', '.join(VARIANTS)}")
    return variant


def check_rounding(rounding: str, variant: str, where: str = "") -> str:
    """`variant` if a float64 TCU's parameters can be rounded into `rounding`, else ParamError."""
    if rounding not in ROUNDINGS:
        raise ParamError(f"{where}parameter rounding {rounding!r}: use one of {', '.join(ROUNDINGS)}")
    if variant != DEFAULT_VARIANT:
        raise ParamError(f"{where}parameter rounding {rounding!r} with tcu variant {variant!r}: it rounds the "
                         f"{DEFAULT_VARIANT} TCU's parameters (the {variant} TCU rounds its own)")
    return variant


def round_parameters(p, rounding: str) -> None:
    """Round a float64 parameter record's float fields in place into `rounding`'s storage:
    through float32, or onto the fixed-point TCU's format grid (controller.fixedrecords), as
    that TCU holds them (a value beyond its format saturates: the callers check the formats
    first, controller.fixedrecords.check_fits); the record stays float64. An array of records
    is rounded alike."""
    from controller.fixedrecords import fixed_dtypes
    from controller.qtype import to_fixed, value_of

    names = [n for n in p.dtype.names if p.dtype.fields[n][0].base == np.float64]
    if rounding == "float32":
        for n in names:
            p[n] = np.asarray(p[n]).astype(np.float32).astype(np.float64)
        return
    q = to_fixed(p, fixed_dtypes(p)[0])
    for n in names:
        p[n] = value_of(q, n)


def variant_dtypes(variant: str):
    """(parameter, state, input, output) dtypes of a float `variant`."""
    from controller.tcu import TCU_DW, TCU_U, TCU_Y

    f = FLOAT_TYPES[check_variant(variant)]
    return tuple(retyped(d, f) for d in (TCU.dtype, TCU_DW, TCU_U, TCU_Y))


def make_variant_records(variant: str, overrides: dict | None = None, where: str = "", p64=None):
    """(p, dw, u, y) of a float `variant`: validated parameters with derived constants (those of
    `p64`, a float64 record already made from the same overrides, if given), zeroed records.
    (The fixed-point records are made from reset float64 ones: `to_variant`.)"""
    from controller.tcu import make_tcu_params

    p_dt, dw_dt, u_dt, y_dt = variant_dtypes(variant)
    p = make_tcu_params(overrides, where) if p64 is None else p64
    if p_dt != p.dtype:
        p = cast_record(p, p_dt)
    return p, state_record(dw_dt), state_record(u_dt), state_record(y_dt)


def to_variant(variant: str, p, dw, u, y, where: str = ""):
    """Float64 records, reset, in `variant`: themselves for float64, rounded into float32, or
    rounded and saturated into the fixed-point formats (controller.fixedrecords), as a
    calibration tool computes in double precision and flashes the ECU's format. `where`: the
    file, for a parameter the fixed-point formats refuse (ParamError)."""
    if variant == DEFAULT_VARIANT:
        return p, dw, u, y
    if variant in FLOAT_TYPES:
        return tuple(cast_record(r, dt) for r, dt in zip((p, dw, u, y), variant_dtypes(variant)))
    from controller.fixedrecords import to_fixed_records

    return to_fixed_records(p, dw, u, y, where)


def variant_of(p) -> str:
    """The variant a TCU parameter record belongs to."""
    for name, f in FLOAT_TYPES.items():
        if p.dtype == retyped(TCU.dtype, f):
            return name
    if "q_overflow" in p.dtype.names:
        return "fixed"
    raise ValueError("not a TCU parameter record")
