"""A chunk of variants back to back in one compiled loop: no Python between them.

`run_batch(batch)` takes a `VariantBatch` (hil.runs.campaign.variants) and, for each variant
inside one jitted call, fills the derived constants with the blocks' own init functions,
resets plant, driver and TCU from fresh zeroed records (as `build_rig` makes them), runs the
closed loop of `hil.sim.cosim.run_ticks` into one reused signals buffer and computes the
metrics with `hil.runs.metrics.metrics_kernel` into per-variant records. What comes back is
the metrics of every variant (`BatchResult`), never the signals.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blocks.jit import njit
from controller.tcu import TCU_DW, TCU_U, TCU_Y, tcu_init, tcu_reset
from hil.runs.metrics import MAX_REQUESTS, REQUEST_DTYPE, RUN_DTYPE, SHIFT_DTYPE, metrics_kernel
from hil.sim.cosim import DRIVER_PERIOD_TICKS, run_ticks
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


@njit
def _run_batch(pp, tp, dp, gear0, w_e0, pedal0, n_ticks, driver_period, pdw, pu, py, ddw, dy, tdw, tu, ty, sig,
               shifts, requests, run):
    for i in range(len(pp)):
        plant_init(pp[i])
        tcu_init(tp[i])
        gear, w_e, w_c, w_w, x_c, T_e = initial_state(pp[i], gear0[i], w_e0[i], pedal0[i])
        plant_reset(pp[i], pdw[i], py[i], gear, w_e, w_c, w_w, x_c, T_e)
        driver_reset(dp[i], ddw[i], dy[i])
        tcu_reset(tp[i], tdw[i], ty[i], gear0[i])
        run_ticks(pp[i], pdw[i], pu[i], py[i], dp[i], ddw[i], dy[i], tp[i], tdw[i], tu[i], ty[i], sig, 0, n_ticks,
                  driver_period)
        metrics_kernel(sig[:n_ticks], shifts[i], requests, run[i:i + 1])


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


def run_batch(batch) -> BatchResult:
    """Run every variant of `batch` and return their metrics."""
    m = len(batch.plant_p)
    # fresh zeroed states, inputs and outputs per variant: what build_rig starts from
    recs = [np.zeros(m, dt) for dt in (PLANT_DW, PLANT_U, PLANT_Y, DRIVER_DW, DRIVER_Y, TCU_DW, TCU_U, TCU_Y)]
    sig = np.zeros(batch.n_ticks, SIGNALS_DTYPE)
    shifts = np.zeros((m, BATCH_MAX_SHIFTS), SHIFT_DTYPE)
    requests = np.zeros(MAX_REQUESTS, REQUEST_DTYPE)
    run = np.zeros(m, RUN_DTYPE)
    _run_batch(batch.plant_p, batch.tcu_p, batch.drv_p, batch.gear0, batch.w_e0, batch.pedal0, batch.n_ticks,
               DRIVER_PERIOD_TICKS, *recs, sig, shifts, requests, run)
    return BatchResult(shifts, run)
