"""The fixed-point TCU's records and the rule that sizes their Q formats.

A fixed-point record is the float64 TCU record with every float field an int32 Q-format raw
(an int64 with GUARD more fraction bits for a state that accumulates its increments:
`guard_bits`), its format in the field's numpy title (controller.qtype.fixed_dtype). The
fraction bits come from the generated table (controller.qformats, made by hil.formats.ranges with
the rule below):

- a field the table has: its format (every parameter, the derived ones included: their
  ranges are measured over the sample's parameter sets, hil.formats.ranges);
- the bias fit's five weighted means (`bias_acc`, ranges 1 to 3e4 apart): one format per
  element, in an int64 with guard bits as the other filters' states;
- a nested array (loop telemetry): the finest format that holds all its elements' entries.

So every parameter set gets the same formats, and a campaign's fixed-point variants share one
compiled step. A parameter set with a value its format cannot hold (a calibration beyond the
table's range, a derived constant beyond the sample's) is refused when its records are made
(`to_fixed_records`), not saturated.

The rule (`int_bits`, MARGIN, FRAC_MAX) is defined here, in the controller, so that both the
generator (hil.formats.ranges) and the records use the one rule.
"""
from __future__ import annotations

import functools
import math

import numpy as np

MARGIN = 2.0       # measured ranges are widened by this factor (one bit of headroom)
FRAC_MAX = 40      # a signal whose range is tiny still gets no more than this many fraction bits
# controller.estimator's bias_acc, in order: the count and four weighted means (the names are
# the table's and the docs', from when they were sums)
BIAS_SUMS = ("n", "sum_T", "sum_T2", "sum_d", "sum_Td")


def int_bits(a: float) -> int:
    """Integer bits (sign excluded) that hold magnitudes up to `a` in an int32's 31 bits."""
    return 0 if a <= 0 else max(-(FRAC_MAX - 31), math.ceil(math.log2(a * (1 + 1e-12))))


def fixed_fracs(dtype, prefixes) -> dict:
    """{float field of `dtype`: fraction bits (a list for per-element formats)}, looked up in the
    generated table under `prefixes` ("p", "dw", "u", "y"), by the rules of the module doc."""
    from controller.qformats import FORMATS

    out = {}
    for name in dtype.names:
        sub = dtype.fields[name][0]
        base = sub.subdtype[0] if sub.subdtype else sub
        if base.kind != "f":
            continue
        keys = [f"{p}.{name}" for p in prefixes if f"{p}.{name}" in FORMATS]
        if keys:
            out[name] = FORMATS[keys[0]][3]
            continue
        if name == "bias_acc":
            out[name] = [FORMATS[f"dw.bias_acc.{s}"][3] for s in BIAS_SUMS]
            continue
        subs = [v for p in prefixes for k, v in FORMATS.items() if k.startswith(f"{p}.{name}.")]
        wide = [v for v in subs if v[0] != v[1]]  # a measured [0, 0] says nothing about the range
        if wide:
            out[name] = 31 - max(int_bits(max(abs(v[0]), abs(v[1]))) for v in wide)
        else:
            raise RuntimeError(f"controller/qformats.py has no format for {'/'.join(prefixes)}.{name}: "
                           "regenerate it (python -m hil.formats.ranges --write)")
    return out


# the states that accumulate their own increment every tick: the PI integrators, the observers'
# and filters' states (the table's INTEGRATORS and FILTERS), the references the trackers
# integrate (controller.references.track's value and slope: the engine's speed and torque, the
# closing's torque plan, the bearing's plan) and the commands a rate limit steps from their
# last value (bearing, clutch torque, synchronizer torque, hill torque).
# Each tick's increment is rounded into the state, and with a constant increment (a ramp) the
# rounding is the same every tick: stored at the int32 their range leaves, w_e_ref_rad_s
# (Q11.20) drifts 0.16 LSB a tick along the -0.09 rad/s a tick of a go-to-slipping ramp, which
# the engine speed loop turns into torque. Measured on the float64 TCU with its states stored on
# their grids after every step (hil.formats.qcheck's rounding): w_e_ref_rad_s's alone moves
# robust-estimate's lock-up 2 ticks (slip acceleration 42 rad/s^2 off), robust-lag-noise's 6,
# as the fixed-point step did; with GUARD more bits on the integrators, the filters and the
# trackers' references all ten distinct built-ins meet issue 9's bounds. These states are int64
# in the fixed-point records (fixedpoint.GUARD past the table's format; docs/controller.md 10.3).
GUARDED = ("T_e_ref_nm", "T_e_slope_nm", "w_e_ref_rad_s", "w_e_slope_rad_s", "T_c_plan_nm", "T_c_plan_slope_nm", "x_slow_mm",
           "x_c_ref_mm", "T_c_ref_nm", "T_s_ref_nm", "T_hill_nm")


def guard_bits(dtype) -> dict:
    """{float state of `dtype`: GUARD} for the states that accumulate their increments
    (GUARDED, and the table's INTEGRATORS and FILTERS, the bias fit's five means among them:
    controller.qtype.fixed_dtype guards a scalar, or an array with a format per element)."""
    from blocks.fixedpoint import GUARD
    from controller.qformats import FILTERS, INTEGRATORS

    names = set(GUARDED) | set(INTEGRATORS) | set(FILTERS)
    out = {}
    for n in dtype.names:
        sub = dtype.fields[n][0]
        if n in names and (sub.subdtype[0] if sub.subdtype else sub).kind == "f":
            out[n] = GUARD
    return out


def fixed_dtypes(p64):
    """(parameter, state, input, output) dtypes of the fixed-point TCU whose float64 parameter
    record is `p64` (the same for every parameter set); the states that accumulate their
    increments carry GUARD more fraction bits, in an int64 (`guard_bits`)."""
    return _fixed_dtypes(p64.dtype)


@functools.lru_cache(maxsize=8)
def _fixed_dtypes(p_dtype: np.dtype):
    from controller.qtype import fixed_dtype
    from controller.tcu import TCU_DW, TCU_U, TCU_Y

    return (fixed_dtype(p_dtype, fixed_fracs(p_dtype, ("p",))),
            fixed_dtype(TCU_DW, fixed_fracs(TCU_DW, ("dw", "y")), guard_bits(TCU_DW)),
            fixed_dtype(TCU_U, fixed_fracs(TCU_U, ("u",))),
            fixed_dtype(TCU_Y, fixed_fracs(TCU_Y, ("y",))))


def to_fixed_records(p64, dw, u, y, where: str = ""):
    """The fixed-point records holding float64 records' values (rounded to nearest, saturated):
    a TCU reset in float64 and converted, as a calibration tool flashes an integer ECU. A
    parameter its format cannot hold is a ParamError naming it (`where`: the file)."""
    from controller.qtype import to_fixed

    dts = fixed_dtypes(p64)
    check_fits(p64, dts[0], where)
    return tuple(to_fixed(r, dt) for r, dt in zip((p64, dw, u, y), dts))


def check_fits(p64, p_dtype, where: str = "") -> None:
    """ParamError if a float parameter of `p64` is beyond its fixed-point format's range (its
    rounded raw outside int32: a value within half an LSB of 2^m rounds out too)."""
    from blocks.fixedpoint import INT32_MAX, INT32_MIN
    from controller.qtype import q_floats, qfields_of

    for name, (m, f, _, elems) in qfields_of(p_dtype).items():
        vals = np.ravel(np.asarray(p64[name], dtype=np.float64))
        fmts = elems or [(m, f)] * len(vals)
        raw = q_floats(vals, np.array([fe for _, fe in fmts], dtype=np.int64))
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(raw) & (raw >= INT32_MIN) & (raw <= INT32_MAX)
        for j in np.flatnonzero(~ok)[:1]:  # the element check names the first bad one
            _check_value(name, float(vals[j]), *fmts[j], where)


def check_fits_all(p64s, where: str, label) -> None:
    """check_fits over an array of float64 parameter records at once (a campaign's variants,
    derived constants filled in); the ParamError names a failing variant through `label(i)`.
    Rounding is monotone, so each element's smallest and largest value over the variants (and
    any non-finite one) decide."""
    from controller.qtype import qfields_of

    if not len(p64s):
        return
    for name, (m, f, _, elems) in qfields_of(fixed_dtypes(p64s[0])[0]).items():
        vals = np.asarray(p64s[name], dtype=np.float64).reshape(len(p64s), -1)
        for j, (me, fe) in enumerate(elems or [(m, f)] * vals.shape[1]):
            col = vals[:, j]
            odd = np.flatnonzero(~np.isfinite(col))
            finite = np.where(np.isfinite(col), col, 0.0)
            for i in (*odd[:1], int(np.argmin(finite)), int(np.argmax(finite))):
                _check_value(name, float(col[i]), me, fe, f"{where}{label(int(i))}: ")


def _check_value(name: str, v: float, m: int, f: int, where: str) -> None:
    from blocks.fixedpoint import INT32_MAX, INT32_MIN, to_q
    from controller.params import ParamError

    if not (np.isfinite(v) and INT32_MIN <= to_q(v, f) <= INT32_MAX):
        kind = "derived parameter" if name not in _table_params() else "parameter"
        raise ParamError(f"{where}tcu.{name} = {v:g}: the fixed-point TCU's {kind} holds |x| < 2^{m} "
                         f"(controller/qformats.py, sized on the range sample: hil.formats.ranges); "
                         "run it in float64 or float32, or widen the sample and regenerate the table")


def _table_params() -> set:
    from controller.params import TCU

    return {prm.name for prm in TCU.params}


def overflow_totals(records) -> np.ndarray:
    """The saturating stores of each of M TCUs at once: the sum of the `q_overflow` counters of
    its records (`records`: its states, inputs and outputs, an array of M each), int64 (M,);
    `overflow_counts(...)["total"]` of each one's."""
    return sum(np.asarray(r["q_overflow"], np.int64).reshape(len(r), -1).sum(axis=1) for r in records)


def overflow_counts(records: dict) -> dict:
    """What the fixed-point TCU's saturating stores clamped, from its records' `q_overflow`
    counters ({"dw": record, ...}): {"total": n, "by_signal": {"dw.i3": n, ...}} (nonzero only;
    an array field's elements count together, "dw.bias_acc")."""
    from controller.qtype import overflow_slots

    by = {}
    for prefix, rec in records.items():
        for name, slot in overflow_slots(rec.dtype).items():
            n = int(rec["q_overflow"][slot])
            if n:
                by[f"{prefix}.{name}"] = n
    return {"total": sum(by.values()), "by_signal": by}


def stored_formats() -> dict:
    """{signal of controller.qformats: (storage, m, f)}: the format the fixed-point records
    really store each signal in, read from their dtypes' titles: "int32", or "int64" for a
    state with guard bits (`guard_bits`), an element of a nested array in its array's format
    (loop_info's twelve share one, the bias fit's five have one each), "int" for an integer
    field; "typed" for an intermediate (int.), which no record stores and typing formats
    operation by operation (controller.qtype), with the format the table says its range needs."""
    from controller.params import check_tcu_params
    from controller.qformats import FORMATS
    from controller.qtype import qfields_of

    dts = dict(zip(("p", "dw", "u", "y"), fixed_dtypes(check_tcu_params(None))))  # the dtypes only
    out = {}
    for name, (_, _, storage, frac, _) in FORMATS.items():
        rec, field, *sub = name.split(".")
        q = qfields_of(dts[rec]).get(field) if rec in dts else None
        if q is None:  # an intermediate, or an integer field (stored as it is)
            if rec != "int" and storage != "int":
                raise KeyError(f"{name}: a Q format in controller.qformats that no fixed-point record has")
            out[name] = ("typed" if rec == "int" else storage, 31 - frac, frac)
            continue
        m, f, _, elems = q
        if field == "bias_acc":
            m, f = elems[BIAS_SUMS.index(sub[0])]
        wide = dts[rec].fields[field][0].base == np.int64
        out[name] = ("int64" if wide else "int32", m, f)
    return out


def signal_table() -> str:
    """docs/controller.md 10.4: every signal's range and where it came from (controller.qformats)
    beside the format its record stores it in (`stored_formats`)."""
    from controller.qformats import FORMATS, q_name

    rows = ["| signal | range | Q format | resolution | range from |", "|---|---|---|---|---|"]
    for name, (storage, m, f) in stored_formats().items():
        lo, hi, t_storage, t_frac, src = FORMATS[name]
        if storage == "int":
            q, res = q_name("int", 0), "1"
        elif storage == "typed":
            q, res = f"not stored: typed per operation (its range needs {q_name(t_storage, t_frac)})", "-"
        else:
            q, res = f"Q{m}.{f}", f"2^{-f} = {2.0 ** -f:.3g}"
            if storage == "int64":
                q += f" in an int64 (its range's {q_name(t_storage, t_frac)} and {f - t_frac} guard bits)"
            elif f != t_frac:
                q += f" (the array's one format; this element's range needs {q_name(t_storage, t_frac)})"
        rows.append(f"| `{name}` | [{lo:.6g}, {hi:.6g}] | {q} | {res} | {src} |")
    return "\n".join(rows) + "\n"
