"""What a worker process does: turn one chunk of variants into its rows.

A chunk is a range of variant indices of one base scenario. The worker builds that base's
records once (`Template`, cached per process), writes the chunk's factor values into copies
of them (`VariantBatch`) and runs them back to back in one compiled call (`run_batch`). The
same function serves the local engine's processes and Dask's workers; `warm_up` loads (or
compiles) the compiled code before a worker takes work, so that workers never write numba's
cache at the same time.

Every number format of the TCU (`tcu_variant`), and the float64 one with its parameters
rounded (`round_params`: a conditioning floor, docs/campaigns.md), runs in that loop: the
chunk's TCU records are made in that format for all its variants at once
(hil.campaigns.batch.tcu_records_of). `run_one_by_one` is the reference it must equal bit
for bit: each variant as `variant_scenario`, `build_rig(..., tcu_variant)`, `run_rig`, the same
metrics kernel (tests/campaigns/test_campaign.py). Measured: bench/RESULTS.md.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controller.variants import DEFAULT_VARIANT, FLOAT_TYPES
from hil.campaigns.batch import BATCH_MAX_SHIFTS, BatchResult, run_batch
from hil.campaigns.results import chunk_table
from hil.campaigns.variants import Template, VariantBatch, variant_scenario

_templates: dict[tuple[str, int], Template] = {}


class TcuChoice(NamedTuple):
    """The TCU a sweep runs, as `run_chunk` takes it: its number format and the storage its
    parameters are rounded into (None: as designed)."""
    variant: str = DEFAULT_VARIANT
    round_params: str | None = None


class Chunk(NamedTuple):
    base: int  # index into campaign.bases
    start: int  # first variant
    stop: int  # one past the last variant

    @property
    def name(self) -> str:
        return f"b{self.base:02d}-{self.start:08d}-{self.stop:08d}"


def plan_chunks(campaign, chunk_size: int) -> list[Chunk]:
    """Every chunk of the campaign, base by base, in variant order."""
    return [Chunk(b, s, min(s + chunk_size, campaign.variants))
            for b in range(len(campaign.bases)) for s in range(0, campaign.variants, chunk_size)]


def _template(campaign, b: int) -> Template:
    key = (campaign.sha256, b)
    t = _templates.get(key)
    if t is None:
        t = _templates[key] = Template.of(campaign.bases[b])
    return t


def run_chunk(campaign, chunk: Chunk, columns: dict, seeds: np.ndarray, tcu_variant: str = DEFAULT_VARIANT,
              round_params: str | None = None):
    """The rows (pyarrow Table) of `chunk`; `columns` and `seeds` hold its variants' values;
    the TCU in the number format `tcu_variant`, its parameters rounded into `round_params`'s
    storage if given (hil.sim.rig.build_tcu_side)."""
    result = run_batch(VariantBatch.of(_template(campaign, chunk.base), columns, seeds), tcu_variant, round_params)
    return chunk_table(campaign, chunk.base, chunk.start, columns, seeds, result)


def run_one_by_one(campaign, chunk: Chunk, columns: dict, seeds: np.ndarray, tcu_variant: str,
                   round_params: str | None = None) -> BatchResult:
    """The chunk's metrics, variant after variant on the rig (the reference path the batch loop
    is tested against), the TCU in
    `tcu_variant` (parameters rounded into `round_params`'s storage if given); `overflows` holds
    the fixed-point TCU's saturating stores per variant."""
    from hil.runs.metrics import MAX_REQUESTS, REQUEST_DTYPE, RUN_DTYPE, SHIFT_DTYPE, floor_kernel, metrics_kernel
    from hil.sim.cosim import run_rig
    from hil.sim.rig import build_rig, jerk_bound_of

    m = chunk.stop - chunk.start
    shifts = np.zeros((m, BATCH_MAX_SHIFTS), SHIFT_DTYPE)
    requests = np.zeros(MAX_REQUESTS, REQUEST_DTYPE)
    run = np.zeros(m, RUN_DTYPE)
    overflows = None if tcu_variant in FLOAT_TYPES else np.zeros(m, np.int64)
    for i in range(m):
        values = {k: v[i] for k, v in columns.items()}
        sc = variant_scenario(campaign, chunk.base, values, int(seeds[i]), chunk.start + i)
        rig = build_rig(sc, tcu_variant=tcu_variant, round_params=round_params)
        signals = run_rig(rig).signals
        ns = metrics_kernel(signals, shifts[i], requests, run[i:i + 1])
        floor_kernel(rig.plant.plant_p, jerk_bound_of(sc), shifts[i], min(ns, BATCH_MAX_SHIFTS))
        if overflows is not None:
            overflows[i] = rig.tcu.overflows()["total"]
    return BatchResult(shifts, run, overflows)


def warm_up(campaign, first: dict, seed: np.ndarray, tcu_variant: str = DEFAULT_VARIANT,
            round_params: str | None = None) -> None:
    """Load every compiled function a chunk needs by running one variant (`first`: the factor
    values of one variant, `seed`: its noise seed, both as one-element arrays)."""
    run_chunk(campaign, Chunk(0, 0, 1), first, seed, tcu_variant, round_params)
