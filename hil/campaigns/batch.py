"""A chunk of variants back to back in one compiled loop: no Python between them.

`run_batch(batch, tcu_variant, round_params)` takes a `VariantBatch`
(hil.campaigns.variants). The TCU's records of all the chunk's variants are made first, an
array each, as `build_rig` makes one variant's (`tcu_records_of`): derived constants by the
TCU's own init, compiled; the reset; the number format (float32 records reset in float32, the
fixed-point ones converted from float64 ones reset, vectorised). Then, for each variant inside
one jitted call, it fills the plant's derived constants, resets plant and driver from fresh
zeroed records, runs the closed loop of `hil.sim.cosim.run_ticks` into one reused signals
buffer and computes the metrics with `hil.runs.metrics.metrics_kernel` into per-variant
records. What comes back is the metrics of every variant (`BatchResult`), never the signals:
bit for bit those of `build_rig` and `run_rig` variant by variant, in every number format
(tests/campaigns/test_campaign.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from blocks.jit import njit
from blocks.params import cast_record
from controller.fixedrecords import fixed_dtypes, overflow_totals
from controller.precision import nested_record
from controller.tcu import TCU_DW, TCU_U, TCU_Y, tcu_init, tcu_reset
from controller.variants import DEFAULT_VARIANT, FLOAT_TYPES, check_rounding, round_parameters, variant_dtypes
from hil.runs.metrics import MAX_REQUESTS, REQUEST_DTYPE, RUN_DTYPE, SHIFT_DTYPE, floor_kernel, metrics_kernel
from hil.sim.cosim import DRIVER_PERIOD_TICKS, PlantRecords, TcuRecords, run_ticks
from hil.sim.rig import initial_state
from hil.sim.signals import SIGNALS_DTYPE
from plant.driver import DRIVER_DW, DRIVER_Y, driver_reset
from plant.plant import PLANT_DW, PLANT_U, PLANT_Y, plant_init, plant_reset

# shifts kept per variant: a campaign's scenarios are short; the count is in run["n_shifts"]
# and run["truncated"] says if a variant had more
BATCH_MAX_SHIFTS = 32


@dataclass
class BatchResult:
    shifts: np.ndarray  # (M, BATCH_MAX_SHIFTS) SHIFT_DTYPE
    run: np.ndarray  # (M,) RUN_DTYPE
    overflows: np.ndarray | None = None  # (M,) the fixed-point TCU's saturating stores; None: a float TCU


class BatchStart(NamedTuple):
    """How each variant of a chunk starts, and the jerk bound its floor is computed at."""
    gear0: np.ndarray  # (M,) int
    w_e0_rad_s: np.ndarray  # (M,)
    pedal0: np.ndarray  # (M,) 0..1
    jerk_bound_m_s3: np.ndarray  # (M,)


class BatchOut(NamedTuple):
    """The chunk's outputs: the reused signals buffer and the metrics of every variant."""
    sig: np.ndarray  # (n_ticks,) SIGNALS_DTYPE, one variant's at a time
    shifts: np.ndarray  # (M, BATCH_MAX_SHIFTS) SHIFT_DTYPE
    requests: np.ndarray  # (MAX_REQUESTS,) REQUEST_DTYPE, metrics_kernel's scratch
    run: np.ndarray  # (M,) RUN_DTYPE


@njit
def _run_batch(plant, tcu, start, n_ticks, driver_period, out):
    """Every variant's closed loop and metrics. `plant` and `tcu` are PlantRecords and
    TcuRecords of arrays, one element per variant; the TCU's come in initialised and reset, in
    their number format (`nested_record`: an element of an array of fixed-point records typed as
    the fixed-point record it is)."""
    pp, pdw, pu, py, dp, ddw, dy = plant
    tp, tdw, tu, ty = tcu
    sig, shifts, run = out.sig, out.shifts, out.run
    for i in range(len(pp)):
        plant_init(pp[i])
        gear, w_e, w_c, w_w, x_c, T_e = initial_state(pp[i], start.gear0[i], start.w_e0_rad_s[i], start.pedal0[i])
        plant_reset(pp[i], pdw[i], py[i], gear, w_e, w_c, w_w, x_c, T_e)
        driver_reset(dp[i], ddw[i], dy[i])
        run_ticks(PlantRecords(pp[i], pdw[i], pu[i], py[i], dp[i], ddw[i], dy[i]),
                  TcuRecords(nested_record(tp[i]), nested_record(tdw[i]), nested_record(tu[i]), nested_record(ty[i])),
                  sig, 0, n_ticks, driver_period)
        ns = metrics_kernel(sig[:n_ticks], shifts[i], out.requests, run[i:i + 1])
        floor_kernel(pp[i], start.jerk_bound_m_s3[i], shifts[i], min(ns, len(shifts[i])))


@njit
def _reset_tcus(tp, tdw, ty, gear0):
    for i in range(len(tp)):
        tcu_reset(tp[i], tdw[i], ty[i], gear0[i])


@njit
def _init_tcu_params(tp):
    for i in range(len(tp)):
        tcu_init(tp[i])


def tcu_params_of(batch) -> np.ndarray:
    """A copy of the batch's TCU parameter records with their derived constants, as the loop
    fills them in (for the checks made before a sweep runs)."""
    tp = batch.tcu_p.copy()
    _init_tcu_params(tp)
    return tp


def tcu_records_of(batch, tcu_variant: str = DEFAULT_VARIANT, round_params: str | None = None) -> tuple:
    """(p, dw, u, y): the batch's TCU records as `hil.sim.rig.build_tcu_side` makes a variant's,
    an array each. The parameters get their derived constants (filled into the batch's own
    records) and, if `round_params` is given, are rounded into its storage (in a copy); then the
    reset, in `tcu_variant`'s number format: float32 records reset in float32, fixed-point
    records converted from float64 ones reset. Whether the fixed-point formats hold every
    parameter is the sweep's to check first, for every variant, naming it
    (hil.campaigns.sweep.check_design): here a value beyond its format saturates."""
    tp = batch.tcu_p
    _init_tcu_params(tp)  # in place, as the plant's are: the batch's records end up the rig's
    if round_params is not None:
        check_rounding(round_params, tcu_variant)
        tp = tp.copy()
        round_parameters(tp, round_params)
    m = len(tp)
    if tcu_variant in FLOAT_TYPES:
        p_dt, dw_dt, u_dt, y_dt = variant_dtypes(tcu_variant)
        tp = cast_record(tp, p_dt)
        recs = (tp, np.zeros(m, dw_dt), np.zeros(m, u_dt), np.zeros(m, y_dt))
        _reset_tcus(recs[0], recs[1], recs[3], batch.gear0)
        return recs
    recs = (tp, np.zeros(m, TCU_DW), np.zeros(m, TCU_U), np.zeros(m, TCU_Y))
    _reset_tcus(recs[0], recs[1], recs[3], batch.gear0)
    from controller.qtype import to_fixed  # the fixed-point machinery, for a fixed-point sweep only

    return tuple(to_fixed(r, dt) for r, dt in zip(recs, fixed_dtypes(tp)))


def run_batch(batch, tcu_variant: str = DEFAULT_VARIANT, round_params: str | None = None) -> BatchResult:
    """Run every variant of `batch` with the TCU in `tcu_variant` (its parameters rounded into
    `round_params`'s storage if given) and return their metrics."""
    m = len(batch.plant_p)
    # fresh zeroed states, inputs and outputs per variant: what build_rig starts from
    pdw, pu, py, ddw, dy = (np.zeros(m, dt) for dt in (PLANT_DW, PLANT_U, PLANT_Y, DRIVER_DW, DRIVER_Y))
    plant = PlantRecords(batch.plant_p, pdw, pu, py, batch.drv_p, ddw, dy)
    tcu = TcuRecords(*tcu_records_of(batch, tcu_variant, round_params))
    start = BatchStart(batch.gear0, batch.w_e0, batch.pedal0, batch.jerk_bound)
    out = BatchOut(np.zeros(batch.n_ticks, SIGNALS_DTYPE), np.zeros((m, BATCH_MAX_SHIFTS), SHIFT_DTYPE),
                   np.zeros(MAX_REQUESTS, REQUEST_DTYPE), np.zeros(m, RUN_DTYPE))
    _run_batch(plant, tcu, start, batch.n_ticks, DRIVER_PERIOD_TICKS, out)
    overflows = None if tcu_variant in FLOAT_TYPES else overflow_totals((tcu.dw, tcu.u, tcu.y))
    return BatchResult(out.shifts, out.run, overflows)
