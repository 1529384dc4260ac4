"""A campaign's rows: one per variant and shift, as a pyarrow table, with pass/fail per bound.

Columns, in this order:
- `variant` (index in the design), `base` (the base scenario's name), `noise_seed`;
- one column per factor, named by its key (`clutch.wear`, `plant.noise_w_rad_s`, ...);
- `shift` (0, 1, ... within the run; -1 for a run without any shift, so that no variant is
  lost), `kind` (launch, upshift, downshift, neutral), and every per-shift number of
  metrics.json: `from_gear`, `to_gear`, `outcome`, `completed`, `t_request`, `t_lockup`,
  `duration_s`, `energy_J`, `slip_accel_lockup_rad_s2`, `jerk_peak_m_s3`, `w_e_min_rad_s` and
  the phase times `t_slipping_opening` ... `t_slipping_closing` (s), the physical floor
  `duration_floor_s` (plant.floor; null for a launch the pedal cannot make, which
  `floor_hopeless` marks) and `floor_ratio` (duration / floor), null where undefined;
- the run's metrics: `run.w_e_min_rad_s`, `run.n_shifts`, `run.all_shifts_completed`,
  `run.all_requests_served`, `run.tcu_status_any`, `run.plant_status_any`, and
  `run.tcu_overflows`: the fixed-point TCU's saturating stores (null for a float TCU);
- `pass.<scope>.<metric>` per bound (null where it does not apply: another shift kind, or its
  `when` condition does not hold) and `pass`: every bound that applies holds.

Numbers are kept at full precision (metrics.json rounds them to 9 decimals).
"""
from __future__ import annotations

import numpy as np
import pyarrow as pa

from hil.runs.metrics import COMPLETED, OUTCOMES, PHASE_FIELDS, energy_bound_j, energy_ratio

SHIFT_NUMBERS = ("t_request", "t_lockup", "duration_s", "energy_J", "energy_min_J", "energy_ratio",
                 "slip_accel_lockup_rad_s2", "jerk_peak_m_s3", "w_e_min_rad_s", *PHASE_FIELDS,
                 "duration_floor_s", "floor_ratio")
RUN_COLUMNS = ("w_e_min_rad_s", "n_shifts", "all_shifts_completed", "all_requests_served", "tcu_status_any",
               "plant_status_any")


def shift_kind(from_gear, to_gear) -> np.ndarray:
    """launch (from neutral), upshift, downshift, neutral (to neutral) per shift."""
    f, t = np.asarray(from_gear), np.asarray(to_gear)
    return np.where(t == 0, "neutral", np.where(f == 0, "launch", np.where(t > f, "upshift", "downshift")))


def chunk_table(campaign, b: int, start: int, columns: dict, seeds: np.ndarray, result) -> pa.Table:
    """The rows of variants start.. of base b (`columns`: their factor values; `result`: a
    hil.campaigns.batch.BatchResult)."""
    run = result.run
    m = len(run)
    n_shifts = np.minimum(run["n_shifts"], result.shifts.shape[1])
    reps = np.maximum(n_shifts, 1)  # a run without shifts still gets a row
    vi = np.repeat(np.arange(m), reps)
    shift_idx = np.concatenate([np.arange(r) if n else np.array([-1]) for r, n in zip(reps, n_shifts)]) if m else np.zeros(0, int)
    has = shift_idx >= 0
    rows = result.shifts[vi, np.maximum(shift_idx, 0)]

    cols: dict[str, pa.Array] = {
        "variant": pa.array(start + vi, pa.int64()),
        "base": pa.array(np.full(len(vi), campaign.bases[b].name, dtype=object), pa.string()),
        "noise_seed": pa.array(seeds[vi], pa.int64()),
    }
    for f in campaign.factors:
        v = np.asarray(columns[f.key])[vi]
        cols[f.key] = pa.array(v, pa.string() if f.categorical else None)
    mask = ~has
    cols["shift"] = pa.array(shift_idx, pa.int64())
    cols["kind"] = pa.array(np.where(has, shift_kind(rows["from_gear"], rows["to_gear"]), None).astype(object), pa.string())
    cols["from_gear"] = pa.array(rows["from_gear"], pa.int64(), mask=mask)
    cols["to_gear"] = pa.array(rows["to_gear"], pa.int64(), mask=mask)
    outcome = np.array(OUTCOMES, dtype=object)[rows["outcome"]]
    cols["outcome"] = pa.array(np.where(has, outcome, "none").astype(object), pa.string())
    cols["completed"] = pa.array(has & (rows["outcome"] == COMPLETED), pa.bool_())
    e_min = energy_bound_j(rows["from_gear"], rows["to_gear"], rows["w_e_request"], rows["w_lockup"], rows["duration_s"])
    extra = {"energy_min_J": e_min, "energy_ratio": energy_ratio(rows["energy_J"], e_min)}
    for name in SHIFT_NUMBERS:
        x = rows[name] if name in rows.dtype.names else extra[name]
        cols[name] = pa.array(x, pa.float64(), mask=mask | ~np.isfinite(x))
    cols["floor_hopeless"] = pa.array(has & np.isinf(rows["duration_floor_s"]), pa.bool_())
    for name in RUN_COLUMNS:
        x = run[name][vi]
        kind = pa.bool_() if name.startswith("all_") else (pa.float64() if x.dtype.kind == "f" else pa.int64())
        cols[f"run.{name}"] = pa.array(x.astype(bool) if kind == pa.bool_() else x, kind)
    over = result.overflows
    cols["run.tcu_overflows"] = pa.array(np.zeros(len(vi), np.int64) if over is None else over[vi], pa.int64(),
                                         mask=np.full(len(vi), over is None))
    table = pa.table(cols)
    return add_pass_columns(campaign, table)


def _bound_holds(bound, x: np.ndarray) -> np.ndarray:
    """bool per row: the metric `x` (float, NaN = undefined: fails) within `bound`."""
    ok = ~np.isnan(x)
    with np.errstate(invalid="ignore"):
        if bound.min is not None:
            ok &= x >= bound.min
        if bound.max is not None:
            ok &= x <= bound.max
        if bound.abs_max is not None:
            ok &= np.abs(x) <= bound.abs_max
    return ok


def add_pass_columns(campaign, table: pa.Table) -> pa.Table:
    """`pass.<scope>.<metric>` per bound and `pass`, from the metric and factor columns."""
    n = table.num_rows
    kind = np.asarray(table.column("kind").to_pylist(), dtype=object)
    has_shift = np.asarray(table.column("shift").to_numpy()) >= 0
    all_ok = np.ones(n, bool)
    # a bound of a shift kind replaces the generic shift bound on the same metric for that kind
    specific = {(bd.scope, bd.metric) for bd in campaign.bounds if bd.scope not in ("shift", "run")}
    out = table
    for bd in campaign.bounds:
        if bd.scope == "run":
            applies = np.ones(n, bool)
            col = table.column(f"run.{bd.metric}")
        elif bd.scope == "shift":
            applies = has_shift.copy()
            for scope, metric in specific:
                if metric == bd.metric:
                    applies &= kind != scope
            col = table.column(bd.metric)
        else:
            applies = has_shift & (kind == bd.scope)
            col = table.column(bd.metric)
        for key, lo, hi in bd.when:
            v = table.column(key).to_numpy(zero_copy_only=False).astype(np.float64)
            applies &= (v >= lo) & (v <= hi)
        if bd.equals is not None:
            x = np.asarray(col.to_numpy(zero_copy_only=False), dtype=bool)
            ok = x == bd.equals
        else:
            x = col.to_numpy(zero_copy_only=False).astype(np.float64)  # nulls become NaN
            ok = _bound_holds(bd, x)
        all_ok &= ok | ~applies
        out = out.append_column(f"pass.{bd.name}", pa.array(ok, pa.bool_(), mask=~applies))
    return out.append_column("pass", pa.array(all_ok, pa.bool_()))
