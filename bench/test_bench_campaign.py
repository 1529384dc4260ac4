"""Campaign throughput: simulated seconds per wall second and variants per second of
`amt-hil sweep` with 1 and 2 workers on the local engine and on a Dask LocalCluster, side by
side in one run with what a user would do without it: a plain Python loop over the in-process
simulation (build_rig + run_rig + compute_metrics per variant) and a shell loop of
`amt-hil sim` (one process per variant). Plus the per-variant overhead of a chunk against the
variant's own compute.

The campaign: the envelope's upshift 2->3 base (2.0 s of simulated time per variant), an LHS
over noise, torque-estimate offset, engine lag, kiss-point error and pedal; N_VARIANTS
variants in chunks of 250. Timings only; nothing here passes or fails on speed.

Run: .venv/bin/python -m pytest bench/test_bench_campaign.py --benchmark-only -s \
         --benchmark-columns=min,median,rounds --benchmark-group-by=group
(`-s` prints the summary table at the end.)
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil.campaigns.batch import run_batch
from hil.campaigns.design import design_columns, noise_seeds
from hil.campaigns.spec import load_campaign
from hil.campaigns.sweep import run_sweep
from hil.campaigns.variants import Template, VariantBatch, variant_scenario
from hil.campaigns.worker import Chunk, run_chunk, run_one_by_one
from hil.runs.metrics import compute_metrics
from hil.sim.cosim import run_rig
from hil.sim.rig import build_rig

N_VARIANTS = 4000
SIM_S = 2.0
GROUP = f"campaign: {N_VARIANTS} variants x {SIM_S:g} s simulated"
BASE = Path(__file__).resolve().parents[1] / "hil" / "campaigns" / "bases" / "up-2-3.toml"
CAMPAIGN = f'''name = "bench"
base = ["{BASE}"]
[design]
method = "lhs"
variants = {N_VARIANTS}
seed = 1
[[factors]]
key = "plant.noise_w_rad_s"
range = [0.0, 1.0]
[[factors]]
key = "plant.T_e_est_offset_nm"
range = [-15.0, 15.0]
[[factors]]
key = "plant.tau_e_s"
range = [0.01, 0.1]
[[factors]]
key = "clutch.kiss_point_error_mm"
range = [-1.5, 1.5]
[[factors]]
key = "events.pedal"
range = [0.1, 1.0]
[bounds.shift]
completed = true
'''
RESULTS: dict[str, dict] = {}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.toml"
    path.write_text(CAMPAIGN)
    return load_campaign(path)


def _sweep(benchmark, campaign, tmp_path, name, engine, jobs):
    outcomes = []

    def once():
        out = tmp_path / f"{name}-{len(outcomes)}"
        outcomes.append(run_sweep(campaign, out, engine=engine, jobs=jobs, chunk_size=250, progress=False, reports=False))

    benchmark.pedantic(once, rounds=1, iterations=1)
    o = outcomes[-1]
    steady = o.steady_variants_per_s(jobs)
    RESULTS[name] = {"variants_per_s": o.variants_per_s, "steady_variants_per_s": steady,
                     "realtime_factor": o.variants_per_s * SIM_S, "steady_realtime_factor": steady * SIM_S if steady else None}
    benchmark.extra_info.update(RESULTS[name])


@pytest.mark.benchmark(group=GROUP)
@pytest.mark.parametrize("jobs", [1, 2])
def test_local_engine(benchmark, campaign, tmp_path, jobs):
    _sweep(benchmark, campaign, tmp_path, f"local, {jobs} worker(s)", "local", jobs)


@pytest.mark.benchmark(group=GROUP)
@pytest.mark.parametrize("jobs", [1, 2])
def test_dask_localcluster(benchmark, campaign, tmp_path, jobs):
    pytest.importorskip("dask.distributed")
    _sweep(benchmark, campaign, tmp_path, f"dask LocalCluster, {jobs} worker(s)", "dask", jobs)


@pytest.mark.benchmark(group=GROUP)
def test_python_loop_over_the_in_process_simulation(benchmark, campaign):
    n = 100
    cols = design_columns(campaign)
    seeds = noise_seeds(campaign.seed, 0, n)

    def loop():
        for i in range(n):
            sc = variant_scenario(campaign, 0, {k: v[i] for k, v in cols.items()}, seeds[i], i)
            compute_metrics(run_rig(build_rig(sc)).signals)

    loop()  # compile / load
    benchmark.pedantic(loop, rounds=1, iterations=1)
    rate = n / benchmark.stats.stats.median
    RESULTS[f"Python loop ({n} variants)"] = {"variants_per_s": rate, "realtime_factor": rate * SIM_S}
    benchmark.extra_info.update(RESULTS[f"Python loop ({n} variants)"])


@pytest.mark.benchmark(group=GROUP)
def test_shell_loop_of_amt_hil_sim(benchmark, campaign, tmp_path):
    from hil.runs.provenance import run_record

    n = 4
    cols = design_columns(campaign)
    seeds = noise_seeds(campaign.seed, 0, n)
    files = []
    for i in range(n):
        sc = variant_scenario(campaign, 0, {k: v[i] for k, v in cols.items()}, seeds[i], i)
        rig = build_rig(sc)
        files.append(tmp_path / f"v{i}.toml")
        files[-1].write_text(run_record(sc, rig.plant, rig.tcu, "sim")[1])
    amt = str(Path(sys.executable).parent / "amt-hil")

    def loop():
        stamp = time.monotonic_ns()
        for i, f in enumerate(files):
            subprocess.run([amt, "sim", str(f), "--out", str(tmp_path / f"o{stamp}-{i}")], check=True, capture_output=True)

    benchmark.pedantic(loop, rounds=1, iterations=1)
    rate = n / benchmark.stats.stats.median
    RESULTS[f"shell loop of amt-hil sim ({n} variants)"] = {"variants_per_s": rate, "realtime_factor": rate * SIM_S}
    benchmark.extra_info.update(RESULTS[f"shell loop of amt-hil sim ({n} variants)"])


@pytest.mark.benchmark(group="campaign: per-variant overhead of a chunk")
def test_per_variant_overhead_of_a_chunk(benchmark, campaign):
    """A chunk of 250 variants in-process: all of run_chunk (factor columns into the records,
    records, init and reset, the loop, the metrics, the rows as a pyarrow table) against the
    compiled loop and its metrics alone (the same batch with and without its ticks)."""
    m = 250
    cols = {k: v[:m] for k, v in design_columns(campaign).items()}
    seeds = noise_seeds(campaign.seed, 0, m)
    chunk = Chunk(0, 0, m)
    run_chunk(campaign, chunk, cols, seeds)  # compile / load, template built
    benchmark.pedantic(run_chunk, args=(campaign, chunk, cols, seeds), rounds=5, iterations=1)
    t_chunk = benchmark.stats.stats.median
    template = Template.of(campaign.bases[0])
    batch = VariantBatch.of(template, cols, seeds)

    def loop_only(n_ticks):
        b = VariantBatch(batch.plant_p.copy(), batch.tcu_p.copy(), batch.drv_p.copy(), batch.gear0, batch.w_e0,
                         batch.pedal0, n_ticks)
        t = time.perf_counter()
        run_batch(b)
        return time.perf_counter() - t

    full = np.median([loop_only(batch.n_ticks) for _ in range(5)])
    empty = np.median([loop_only(1) for _ in range(5)])
    compute = (full - empty) / m
    overhead = t_chunk / m - compute
    RESULTS["per-variant overhead"] = {"chunk_us_per_variant": t_chunk / m * 1e6, "compute_us_per_variant": compute * 1e6,
                                       "overhead_us_per_variant": overhead * 1e6, "overhead_pct": 100 * overhead / compute}
    benchmark.extra_info.update(RESULTS["per-variant overhead"])


@pytest.mark.benchmark(group="campaign: a chunk per TCU number format")
@pytest.mark.parametrize("tcu, rounding", [("float64", None), ("float32", None), ("fixed", None), ("float64", "float32")])
@pytest.mark.parametrize("path", ["batch loop", "variant by variant"])
def test_a_chunk_per_tcu_variant(benchmark, campaign, tcu, rounding, path):
    """`amt-hil sweep --tcu` (and `--round-params`): a chunk of 100 variants in-process, on the
    batch loop (hil.campaigns.worker.run_chunk) and, as its baseline, variant by variant on
    the rig (`run_one_by_one`, the reference path it equals bit for bit)."""
    m = 100
    cols = {k: v[:m] for k, v in design_columns(campaign).items()}
    seeds = noise_seeds(campaign.seed, 0, m)
    chunk = Chunk(0, 0, m)
    fn = run_chunk if path == "batch loop" else run_one_by_one
    fn(campaign, chunk, cols, seeds, tcu, rounding)  # compile / load
    benchmark.pedantic(fn, args=(campaign, chunk, cols, seeds, tcu, rounding), rounds=3, iterations=1)
    rate = m / benchmark.stats.stats.median
    name = f"a chunk, TCU {tcu}{'' if rounding is None else ' rounded to ' + rounding}, {path}"
    RESULTS[name] = {"variants_per_s": rate, "realtime_factor": rate * SIM_S, "ms_per_variant": 1e3 / rate}
    benchmark.extra_info.update(RESULTS[name])


@pytest.mark.benchmark(group="campaign: the reports (summary.json, worst/, plots/)")
@pytest.mark.parametrize("jobs", [1, 2])
def test_the_reports(benchmark, tmp_path, jobs):
    """`amt-hil sweep`'s reports of the envelope campaign's 1024 x 9 rows: each worst case rerun
    as a run folder (run, CSV, plot), the plots. jobs 1: one after the other, the baseline; 2:
    the worst cases on two worker processes while this one draws the plots (write_reports)."""
    from types import SimpleNamespace

    from hil.campaigns.report import write_reports

    env = load_campaign("envelope")
    sweep = tmp_path / "rows"
    run_sweep(env, sweep, jobs=2, progress=False, reports=False)
    import pyarrow.parquet as pq

    table = pq.read_table(sweep / "results.parquet")
    outs = []

    def once():
        outs.append(tmp_path / f"r{len(outs)}")
        outs[-1].mkdir()
        write_reports(env, outs[-1], table, SimpleNamespace(wall_s=0.0, variants_per_s=None), jobs=jobs)

    benchmark.pedantic(once, rounds=1, iterations=1)
    RESULTS[f"the envelope's reports, jobs {jobs}"] = {"s": benchmark.stats.stats.median}
    benchmark.extra_info.update(RESULTS[f"the envelope's reports, jobs {jobs}"])


@pytest.mark.benchmark(group="campaign: amt-hil sweep envelope --variants 256 --jobs 2, end to end")
def test_the_envelope_end_to_end(benchmark, tmp_path):
    """The command as a user runs it, in a new process (imports, design, workers, simulations,
    results.parquet, summary.json, worst/ and plots/), beside its simulations alone (the
    chunks' wall, summary.json's timing) and the closed loop's own (`run_ticks` of each base
    scenario, one core; x 2 for two): the simulated seconds over each one's wall seconds."""
    from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_ticks

    env = load_campaign("envelope")
    variants = 256
    sim_s = variants * sum(b.n_ticks for b in env.bases) * 1e-3
    outs = []

    def once():
        outs.append(tmp_path / f"e{len(outs)}")
        subprocess.run([sys.executable, "-m", "hil.cli", "sweep", "envelope", "--variants", str(variants), "--jobs", "2",
                        "--out", str(outs[-1])], check=True, capture_output=True, cwd=Path(__file__).resolve().parents[1])

    benchmark.pedantic(once, rounds=2, iterations=1)
    import json

    sims_wall = min(json.loads((o / "summary.json").read_text())["timing"]["wall_s"] for o in outs)
    loop_s = 0.0
    for b in env.bases:
        rig = build_rig(b)
        args = loop_args(rig)
        run_ticks(*args, 0, 0, DRIVER_PERIOD_TICKS)
        t0 = time.perf_counter()
        run_ticks(*args, 0, rig.n_ticks, DRIVER_PERIOD_TICKS)
        loop_s += time.perf_counter() - t0
    loop_rtf = sum(b.n_ticks for b in env.bases) * 1e-3 / loop_s
    RESULTS["envelope --variants 256 --jobs 2"] = {
        "simulated_s": sim_s, "end_to_end_realtime_factor": sim_s / benchmark.stats.stats.min,
        "simulations_only_realtime_factor": sim_s / sims_wall,
        "closed_loop_realtime_factor_one_core": loop_rtf, "closed_loop_realtime_factor_two_cores": 2 * loop_rtf}
    benchmark.extra_info.update(RESULTS["envelope --variants 256 --jobs 2"])


def teardown_module(module):
    if not RESULTS:
        return
    print("\n\ncampaign throughput (same run):")
    for name, r in RESULTS.items():
        print(f"  {name}: " + ", ".join(f"{k} {v:.4g}" for k, v in r.items() if v is not None))
    one = RESULTS.get("local, 1 worker(s)", {}).get("steady_variants_per_s")
    two = RESULTS.get("local, 2 worker(s)", {}).get("steady_variants_per_s")
    if one and two:
        print(f"  scaling efficiency 1 -> 2 local workers (steady state): {100 * two / (2 * one):.1f} %")
    d2 = RESULTS.get("dask LocalCluster, 2 worker(s)", {}).get("steady_variants_per_s")
    if two and d2:
        print(f"  dask / local, 2 workers (steady state): {100 * d2 / two:.1f} %")
