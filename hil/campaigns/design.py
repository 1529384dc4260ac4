"""The design of a campaign: the value of every factor in every variant, and its noise seed.

- full factorial: every combination of the levels (a range factor takes `n_levels` evenly
  spaced values), in the order of the factors (the last varies fastest);
- Latin hypercube and Sobol: `scipy.stats.qmc.LatinHypercube` / `qmc.Sobol` (scrambled), seeded
  with the campaign seed, drawn once for the whole campaign; a unit coordinate u maps to
  lo + u (hi - lo) for a range and to level floor(u L) for L levels.

Values are snapped where the scenario requires it: event times to the 1 ms tick, integer keys
to whole numbers. Variant i's sensor-noise seed comes from (campaign seed, i) through numpy's
SeedSequence, so a variant's run depends on nothing but the campaign and its index: not on
the engine, the number of workers or the chunking.
"""
from __future__ import annotations

import itertools
import warnings

import numpy as np

from blocks.codes import TICK_S
from plant.params import PLANT

_SEED = PLANT.by_name["noise_seed"]


def design_columns(campaign) -> dict[str, np.ndarray]:
    """{factor key: values of all `campaign.variants` variants} (float64, int64 or str)."""
    n = campaign.variants
    factors = campaign.factors
    if campaign.method == "full-factorial":
        level_lists = [list(f.levels) if f.levels is not None else list(np.linspace(f.lo, f.hi, f.n_levels))
                       for f in factors]
        rows = list(itertools.product(*level_lists)) if factors else [()]
        cols = {f.key: [r[j] for r in rows] for j, f in enumerate(factors)}
    else:
        rng = np.random.default_rng(campaign.seed)
        d = len(factors)
        if campaign.method == "lhs":
            u = _qmc().LatinHypercube(d, rng=rng).random(n)
        else:
            with warnings.catch_warnings():  # balance properties want a power of 2; any n is fine here
                warnings.simplefilter("ignore", UserWarning)
                u = _qmc().Sobol(d, scramble=True, rng=rng).random(n)
        cols = {}
        for j, f in enumerate(factors):
            if f.levels is not None:
                idx = np.minimum((u[:, j] * len(f.levels)).astype(np.int64), len(f.levels) - 1)
                cols[f.key] = [f.levels[k] for k in idx]
            else:
                cols[f.key] = f.lo + u[:, j] * (f.hi - f.lo)
    return {f.key: _typed(f, cols[f.key]) for f in factors}


def _qmc():
    from scipy.stats import qmc  # scipy is slow to import: only for designs that need it

    return qmc


def _typed(factor, values) -> np.ndarray:
    if factor.categorical:
        return np.asarray(values, dtype=object)
    v = np.asarray(values, dtype=np.float64)
    if factor.key.endswith("].t"):
        v = np.round(v / TICK_S) * TICK_S
        v = np.clip(v, factor.lo, factor.hi)
    if factor.integer:
        return np.round(v).astype(np.int64)
    return v


def noise_seeds(seed: int, start: int, stop: int) -> np.ndarray:
    """The plant's noise seed of variants start..stop-1 (int64, within noise_seed's range)."""
    span = int(_SEED.hi - _SEED.lo + 1)
    out = np.empty(stop - start, np.int64)
    for j, i in enumerate(range(start, stop)):
        word = int(np.random.SeedSequence([seed, i]).generate_state(1, np.uint64)[0])
        out[j] = int(_SEED.lo) + word % span
    return out
