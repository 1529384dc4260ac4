"""Campaigns (`amt-hil sweep`): bad files are one line; the batch path equals the reference
path bit for bit; rows do not depend on the engine (local processes, a real Dask LocalCluster),
the number of workers or the chunking; seeds reproduce; an interrupted sweep resumes to the
same rows; the worst cases rerun with `amt-hil sim` to the same metrics."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hil.campaigns.batch import run_batch
from hil.campaigns.design import design_columns, noise_seeds
from hil.campaigns.spec import CampaignError, builtin_campaigns, load_campaign
from hil.campaigns.sweep import SweepError, run_sweep
from hil.campaigns.variants import Template, VariantBatch, variant_scenario
from hil.runs.metrics import scenario_metrics, shift_dict
from hil.sim.cosim import run_rig, simulate
from hil.sim.rig import build_rig
from tests.helpers import shift_scenario_toml

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: campaigns: sweeps on worker processes and Dask clusters

AMT = [sys.executable, "-m", "hil.cli"]

BASE_UP = shift_scenario_toml("short-up", 2.2, w_e_rad_s=320.0, shift_at_s=0.2)
BASE_DOWN = shift_scenario_toml("short-down", 2.0, gear=4, w_e_rad_s=260.0, pedal=0.3, clutch="kiss_point_error_mm = 0.3\n",
                                tables="[plant]\nnoise_w_rad_s = 0.2\n")
# every kind of factor: categorical, belief error, event pedal and time, plant, tcu, road, initial
CAMPAIGN = '''name = "t"
base = ["up.toml", "down.toml"]
[design]
method = "lhs"
variants = 12
seed = 11
[[factors]]
key = "clutch.wear"
levels = ["a", "b", "c"]
[[factors]]
key = "clutch.kiss_point_error_mm"
range = [-1.0, 1.0]
[[factors]]
key = "events.pedal"
range = [0.2, 0.9]
[[factors]]
key = "events[1].t"
range = [0.05, 0.3]
[[factors]]
key = "plant.T_e_est_offset_nm"
range = [-8.0, 8.0]
[[factors]]
key = "tcu.b3_1_s"
range = [40.0, 80.0]
[[factors]]
key = "road.grade_pct"
range = [-5.0, 8.0]
[[factors]]
key = "initial.w_e"
range = [240.0, 340.0]
[bounds.shift]
completed = true
jerk_peak_m_s3 = { max = 40.0 }
[bounds.upshift]
duration_s = { max = 0.7, when = { "events.pedal" = { min = 0.3 } } }
[bounds.run]
w_e_min_rad_s = { min = 80.0 }
all_requests_served = true
'''


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    (d / "up.toml").write_text(BASE_UP)
    (d / "down.toml").write_text(BASE_DOWN)
    (d / "c.toml").write_text(CAMPAIGN)
    return d / "c.toml"


@pytest.fixture(scope="module")
def reference(campaign_file, tmp_path_factory):
    """The sweep on the local engine, one worker, chunks of 5 (uneven: 12 = 5 + 5 + 2)."""
    out = tmp_path_factory.mktemp("sweeps") / "ref"
    run_sweep(load_campaign(campaign_file), out, engine="local", jobs=1, chunk_size=5, progress=False)
    return out, pq.read_table(out / "results.parquet")


# -- the campaign file ----------------------------------------------------------------------------

def test_builtin_campaigns_load():
    assert {"wear-kiss", "envelope"} <= set(builtin_campaigns())
    wk = load_campaign("wear-kiss")
    assert wk.method == "full-factorial" and wk.variants == 3 * 7 * 5
    assert [b.name for b in wk.bases] == ["upshift-2-3", "downshift-5-4", "launch"]


def test_envelope_fine_sensors_is_the_envelope_with_its_sensors_read_100_times_finer():
    """The number-format proofs' campaign is a copy of the envelope's file (campaign files have
    no inheritance): the same bases, design and bounds, the same factors in the same order, and
    five one-level factors more, each sensor's resolution at 1/100 of the plant table's default
    (the DBC's scale). A change to the envelope that is not made to it fails here."""
    from plant.params import PLANT

    env, fine = load_campaign("envelope"), load_campaign("envelope-fine-sensors")
    assert (fine.bases, fine.method, fine.variants, fine.seed, fine.bounds) == \
        (env.bases, env.method, env.variants, env.seed, env.bounds)
    n = len(env.factors)
    assert fine.factors[:n] == env.factors
    res = {f.key.removeprefix("plant."): f.levels for f in fine.factors[n:]}
    assert set(res) == {"res_w_e_rad_s", "res_w_c_rad_s", "res_w_w_rad_s", "res_x_c_mm", "res_T_e_nm"}
    for name, levels in res.items():
        assert levels == (pytest.approx(PLANT.by_name[name].value / 100, rel=1e-12),), name


@pytest.mark.parametrize("old, new, reason", [
    ('method = "lhs"', 'method = "random"', "design.method = 'random': expected one of full-factorial, lhs, sobol"),
    ('variants = 12', 'variants = 0', "design.variants = 0: an integer 1..1000000"),
    ('key = "tcu.b3_1_s"', 'key = "tcu.b3_1"', "factors[5].key = 'tcu.b3_1': tcu has no parameter 'b3_1'"),
    ('key = "tcu.b3_1_s"', 'key = "tcu.dt_s"', "factors[5].key = 'tcu.dt_s': the tick is fixed at 1 ms"),
    ('key = "road.grade_pct"', 'key = "plant.grade_pct"', "factors[6].key = 'plant.grade_pct': use 'road.grade_pct'"),
    ('range = [40.0, 80.0]', 'range = [40.0, 800.0]', "factors[5].range = [40, 800] is not inside [1, 500] allowed for tcu.b3_1_s"),
    ('levels = ["a", "b", "c"]', 'levels = ["a", "x"]', "factors[0].levels: 'x' is not a value of clutch.wear"),
    ('range = [0.05, 0.3]', 'range = [0.05, 2.5]', "factors[3].range = [0.05, 2.5] is not inside [0, 2] allowed for events[1].t"),
    ('key = "events[1].t"', 'key = "events[5].t"', "factors[3].key = 'events[5].t': base 'short-up' has 2 event(s)"),
    ('key = "initial.w_e"', 'key = "clutch.wear"', "factors[7].key = 'clutch.wear' is a factor twice"),
    ('key = "initial.w_e"', 'key = "plant.i_g"', "factors[7].key = 'plant.i_g': an array parameter cannot be a factor"),
    ('jerk_peak_m_s3 = { max = 40.0 }', 'jerk = { max = 40.0 }', "unknown key 'bounds.shift.jerk'"),
    ('jerk_peak_m_s3 = { max = 40.0 }', 'jerk_peak_m_s3 = { most = 40.0 }', "unknown key 'bounds.shift.jerk_peak_m_s3.most'"),
    ('"events.pedal" = { min = 0.3 }', '"plant.tau_x_s" = { min = 0.3 }', "bounds.upshift.duration_s.when: 'plant.tau_x_s' is not a factor"),
    ('base = ["up.toml", "down.toml"]', 'base = ["up.toml", "nope.toml"]', "base[1]: "),
    ('[design]', '[design]\nspeed = 1', "unknown key 'design.speed'"),
])
def test_bad_campaign_files_are_refused_in_one_line_naming_the_key(campaign_file, tmp_path, old, new, reason):
    text = campaign_file.read_text()
    assert old in text
    bad = campaign_file.parent / f"bad-{abs(hash((old, new)))}.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(CampaignError) as e:
        load_campaign(bad)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{bad}: ") and reason in msg, msg


def test_a_variant_outside_what_the_blocks_accept_is_refused_before_anything_runs(campaign_file, tmp_path):
    # a belief error that puts the kiss estimate above the TCU's reach on a high-wear clutch
    text = campaign_file.read_text().replace("range = [-1.0, 1.0]", "range = [-1.0, 3.0]")
    text = text.replace('key = "tcu.b3_1_s"\nrange = [40.0, 80.0]', 'key = "tcu.x_toe_mm"\nrange = [2.0, 3.0]')
    bad = campaign_file.parent / "bad-variant.toml"
    bad.write_text(text)
    with pytest.raises(SweepError, match=r"x_kiss_init_mm \+ x_toe_mm = .* must be below x_full_mm = 9 mm \(variant \d+: "):
        run_sweep(load_campaign(bad), tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


# -- one source of truth: the batch path is the reference path ------------------------------------

def test_batch_records_and_metrics_equal_build_rig_and_simulate_bit_for_bit(campaign_file):
    c = load_campaign(campaign_file)
    cols = design_columns(c)
    seeds = noise_seeds(c.seed, 0, c.variants)
    for b in range(len(c.bases)):
        batch = VariantBatch.of(Template.of(c.bases[b]), cols, seeds)
        res = run_batch(batch)
        for i in range(c.variants):
            sc = variant_scenario(c, b, {k: v[i] for k, v in cols.items()}, seeds[i], i)
            rig = build_rig(sc)
            # run_batch filled the derived fields in place with the blocks' init: every field of
            # every parameter record is the reference's, bit for bit
            for rec, arr in ((rig.plant.plant_p, batch.plant_p), (rig.tcu.tcu_p, batch.tcu_p), (rig.plant.drv_p, batch.drv_p)):
                for p in rec.dtype.names:
                    assert np.array_equal(np.asarray(rec[p]), np.asarray(arr[i][p]), equal_nan=True), (b, i, p)
            assert batch.gear0[i] == sc.initial_gear and batch.w_e0[i] == sc.initial_w_e_rad_s
            m = scenario_metrics(sc, simulate(sc).signals)
            got = [shift_dict(s) for s in res.shifts[i][: res.run[i]["n_shifts"]]]
            assert got == m["shifts"], (b, i)
            assert bool(res.run[i]["all_requests_served"]) == m["all_requests_served"]


# the realistic plant models as factors: the clutch actuator model (categorical, [actuator]
# model), an engine lag far below a substep, the ignition cut, the crank wheel
CAMPAIGN_PLANT_MODELS = '''name = "models"
base = ["up.toml", "down.toml"]
[design]
method = "full-factorial"
seed = 5
[[factors]]
key = "actuator.model"
levels = ["first-order", "electrohydraulic"]
[[factors]]
key = "plant.tau_e_s"
levels = [1.6e-5, 0.05]
[[factors]]
key = "plant.tau_e_cut_s"
levels = [-1.0, 0.003]
[[factors]]
key = "plant.teeth_e"
levels = [0, 60]
[bounds.shift]
completed = true
'''


def test_the_actuator_model_factor_batch_equals_the_reference_path_bit_for_bit(campaign_file):
    path = campaign_file.parent / "models.toml"
    path.write_text(CAMPAIGN_PLANT_MODELS)
    c = load_campaign(path)
    assert c.variants == 16
    cols = design_columns(c)
    assert sorted(set(cols["actuator.model"])) == ["electrohydraulic", "first-order"]
    seeds = noise_seeds(c.seed, 0, c.variants)
    for b in range(len(c.bases)):
        batch = VariantBatch.of(Template.of(c.bases[b]), cols, seeds)
        batch.check("models.toml: ", lambda i: f"variant {i}")
        res = run_batch(batch)
        for i in range(c.variants):
            sc = variant_scenario(c, b, {k: v[i] for k, v in cols.items()}, seeds[i], i)
            assert sc.actuator_model == cols["actuator.model"][i]
            rig = build_rig(sc)
            for rec, arr in ((rig.plant.plant_p, batch.plant_p), (rig.tcu.tcu_p, batch.tcu_p), (rig.plant.drv_p, batch.drv_p)):
                for p in rec.dtype.names:
                    assert np.array_equal(np.asarray(rec[p]), np.asarray(arr[i][p]), equal_nan=True), (b, i, p)
            m = scenario_metrics(sc, simulate(sc).signals)
            got = [shift_dict(s) for s in res.shifts[i][: res.run[i]["n_shifts"]]]
            assert got == m["shifts"], (b, i)
            assert bool(res.run[i]["all_requests_served"]) == m["all_requests_served"]


@pytest.mark.parametrize("old, new, reason", [
    ('key = "actuator.model"', 'key = "plant.actuator_model"', "factors[0].key = 'plant.actuator_model': use 'actuator.model'"),
    ('levels = ["first-order", "electrohydraulic"]', 'levels = ["first-order", "hydraulic"]',
     "factors[0].levels: 'hydraulic' is not a value of actuator.model (allowed: 'first-order', 'electrohydraulic')"),
    ('levels = ["first-order", "electrohydraulic"]', 'range = [0, 1]', "factors[0] (actuator.model): a categorical key takes levels, not a range"),
])
def test_a_bad_actuator_model_factor_is_refused_in_one_line(campaign_file, old, new, reason):
    bad = campaign_file.parent / f"bad-models-{abs(hash((old, new)))}.toml"
    bad.write_text(CAMPAIGN_PLANT_MODELS.replace(old, new, 1))
    with pytest.raises(CampaignError) as e:
        load_campaign(bad)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{bad}: ") and reason in msg, msg


# -- engines, workers, chunks, seeds --------------------------------------------------------------

def test_rows_are_the_same_whatever_the_workers_and_the_chunking(campaign_file, reference, tmp_path):
    _, ref = reference
    run_sweep(load_campaign(campaign_file), tmp_path / "two", engine="local", jobs=2, chunk_size=3, progress=False,
              reports=False)
    assert pq.read_table(tmp_path / "two" / "results.parquet").equals(ref)


def test_rows_are_the_same_on_a_dask_localcluster_with_two_worker_processes(campaign_file, reference, tmp_path):
    pytest.importorskip("dask.distributed")
    _, ref = reference
    run_sweep(load_campaign(campaign_file), tmp_path / "dask", engine="dask", jobs=2, chunk_size=4, progress=False,
              reports=False)
    assert pq.read_table(tmp_path / "dask" / "results.parquet").equals(ref)


def test_the_rows_hold_factors_metrics_and_pass_per_bound(campaign_file, reference):
    _, t = reference
    c = load_campaign(campaign_file)
    names = t.column_names
    for f in c.factors:
        assert f.key in names
    for col in ("variant", "base", "noise_seed", "shift", "kind", "outcome", "duration_s", "jerk_peak_m_s3",
                "run.w_e_min_rad_s", "pass.shift.completed", "pass.upshift.duration_s", "pass.run.all_requests_served", "pass"):
        assert col in names, col
    assert t.num_rows >= 2 * c.variants  # at least a row per variant and base
    assert sorted(set(t.column("base").to_pylist())) == ["short-down", "short-up"]
    assert set(t.column("variant").to_pylist()) == set(range(c.variants))
    # pass is every bound that applies; upshift durations only where the pedal was >= 0.3
    rows = t.to_pylist()
    for r in rows:
        applying = [r[k] for k in names if k.startswith("pass.") and r[k] is not None]
        assert r["pass"] == all(applying)
        if r["kind"] == "upshift" and r["events.pedal"] >= 0.3:
            assert r["pass.upshift.duration_s"] == (r["duration_s"] is not None and r["duration_s"] <= 0.7)
        if r["kind"] != "upshift" or r["events.pedal"] < 0.3:
            assert r["pass.upshift.duration_s"] is None


def test_seeds_reproduce_and_differ(campaign_file, reference, tmp_path):
    _, ref = reference
    c = load_campaign(campaign_file)
    run_sweep(c, tmp_path / "again", jobs=1, chunk_size=12, progress=False, reports=False)
    assert pq.read_table(tmp_path / "again" / "results.parquet").equals(ref)
    run_sweep(c.with_overrides(seed=12), tmp_path / "other", jobs=1, chunk_size=12, progress=False, reports=False)
    other = pq.read_table(tmp_path / "other" / "results.parquet")
    assert other.column("plant.T_e_est_offset_nm").to_pylist() != ref.column("plant.T_e_est_offset_nm").to_pylist()
    assert other.column("noise_seed").to_pylist() != ref.column("noise_seed").to_pylist()


# -- the output folder ----------------------------------------------------------------------------

def test_the_folder_has_summary_worst_plots_and_manifest(campaign_file, reference):
    out, _ = reference
    s = json.loads((out / "summary.json").read_text())
    assert set(s["types"]) == {"upshift 2->3", "downshift 4->3"}
    up = s["types"]["upshift 2->3"]
    assert up["count"] == 12 and 0.0 <= up["pass_rate"] <= 1.0
    st = up["metrics"]["duration_s"]
    assert st["p50"] <= st["p95"] <= st["worst"]
    m = json.loads((out / "manifest.json").read_text())
    assert m["complete"] is True and m["seed"] == 11 and m["variants"] == 12 and m["chunk_size"] == 5
    assert m["campaign_sha256"] == load_campaign(campaign_file).sha256 and len(m["sources_sha256"]) == 64
    assert (out / "plots" / "histograms.png").is_file() and (out / "plots" / "jerk_peak_m_s3-vs-factors.png").is_file()
    assert sorted(p.name for p in (out / "chunks").iterdir()) == [
        "b00-00000000-00000005.parquet", "b00-00000005-00000010.parquet", "b00-00000010-00000012.parquet",
        "b01-00000000-00000005.parquet", "b01-00000005-00000010.parquet", "b01-00000010-00000012.parquet"]


def test_the_worst_cases_rerun_with_amt_hil_sim_to_the_same_metrics(reference, tmp_path):
    out, t = reference
    s = json.loads((out / "summary.json").read_text())
    rows = t.to_pylist()
    checked = 0
    for ty, per_metric in s["worst"].items():
        for metric in ("jerk_peak_m_s3", "duration_s"):
            w = per_metric.get(metric)
            if w is None:
                continue
            scenario = out / w["scenario"]
            r = subprocess.run(AMT + ["sim", str(scenario), "--out", str(tmp_path / f"{checked}")], capture_output=True,
                               text=True, timeout=300)
            assert r.returncode == 0, r.stderr
            shifts = json.loads((tmp_path / f"{checked}" / "metrics.json").read_text())["shifts"]
            row = next(x for x in rows if x["variant"] == w["variant"] and x["base"] == w["base"] and x["shift"] == w["shift"])
            assert shifts[w["shift"]][metric] == round(row[metric], 9) == round(w["value"], 9)
            checked += 1
    assert checked >= 3


def test_resume_runs_only_the_missing_chunks_and_gives_the_same_rows(campaign_file, reference, tmp_path):
    _, ref = reference
    c = load_campaign(campaign_file)
    out = tmp_path / "r"
    run_sweep(c, out, jobs=1, chunk_size=5, progress=False, reports=False)
    kept = sorted((out / "chunks").iterdir())
    for p in kept[1:4]:
        p.unlink()  # as if interrupted
    (out / "results.parquet").unlink()
    o = run_sweep(c, out, jobs=1, chunk_size=5, resume=True, progress=False, reports=False)
    assert o.n_run == 3 and o.n_chunks == 6
    assert pq.read_table(out / "results.parquet").equals(ref)
    with pytest.raises(SweepError, match="folder exists and is not empty .use --resume"):
        run_sweep(c, out, jobs=1, chunk_size=5, progress=False)
    with pytest.raises(SweepError, match="made with another chunk_size"):
        run_sweep(c, out, jobs=1, chunk_size=4, resume=True, progress=False)
    with pytest.raises(SweepError, match="made with another seed"):
        run_sweep(c.with_overrides(seed=3), out, jobs=1, chunk_size=5, resume=True, progress=False)


def test_ctrl_c_keeps_finished_chunks_and_resume_completes_them(campaign_file, tmp_path):
    # 64 one-variant chunks: a warm worker runs a chunk in milliseconds, and with 12 the sweep
    # could finish between the third chunk and the signal
    n = 64
    ref = run_sweep(load_campaign(campaign_file).with_overrides(variants=n), tmp_path / "ref", jobs=1,
                    chunk_size=16, progress=False, reports=False).table
    out = tmp_path / "int"
    cmd = AMT + ["sweep", str(campaign_file), "--out", str(out), "--jobs", "1", "--chunk", "1", "--variants", str(n)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(list((out / "chunks").glob("*.parquet")) if (out / "chunks").is_dir() else []) < 3:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    kept = len(list((out / "chunks").glob("*.parquet")))
    assert 3 <= kept < 2 * n and "rerun with --resume" in err
    assert not (out / "results.parquet").exists()
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert pq.read_table(out / "results.parquet").equals(ref)


@pytest.mark.parametrize("args, reason", [
    (["wear-kiss", "--variants", "10"], "--variants: "),
    (["nope-campaign"], "nope-campaign: no such file, and not a built-in campaign"),
    (["wear-kiss", "--engine", "spark"], "invalid choice: 'spark'"),
    (["wear-kiss", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler needs --engine dask"),
    (["wear-kiss", "--jobs", "0"], "--jobs 0: allowed 1..512"),
    (["wear-kiss", "--tcu", "float16"], "invalid choice: 'float16'"),
])
def test_bad_sweep_options_are_one_line_and_status_2(tmp_path, args, reason):
    r = subprocess.run(AMT + ["sweep", *args, "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("amt-hil: error: ") and reason in lines[0], r.stderr


def test_engine_dask_without_dask_says_how_to_install_it(tmp_path):
    # dask hidden from the interpreter: the one-line hint, before any folder is made
    code = ("import sys; sys.modules['dask'] = None; sys.modules['dask.distributed'] = None\n"
            "from hil.cli.main import main\n"
            f"sys.exit(main(['sweep', 'wear-kiss', '--engine', 'dask', '--out', {str(tmp_path / 'o')!r}]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ("amt-hil: error: --engine dask needs dask.distributed: pip install -e '.[cluster]' "
                                "(or: pip install 'dask[distributed]')")
    assert not (tmp_path / "o").exists()


def test_a_worker_that_dies_fails_the_sweep_instead_of_waiting_for_ever(tmp_path):
    # a script without the `if __name__ == "__main__":` guard: every spawned worker dies while
    # it starts; the sweep must say so and stop, not hang (multiprocessing.Pool would)
    script = tmp_path / "noguard.py"
    script.write_text("from hil.campaigns.spec import load_campaign\n"
                      "from hil.campaigns.sweep import run_sweep\n"
                      f"run_sweep(load_campaign('wear-kiss'), {str(tmp_path / 'o')!r}, jobs=2, progress=False, reports=False)\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode != 0
    assert "EngineError: a local worker process died" in r.stderr


# -- the TCU's number format (--tcu) ----------------------------------------------------------------

@pytest.fixture(scope="module")
def fixed_sweep(campaign_file, tmp_path_factory):
    """The reference sweep with the fixed-point TCU, on two worker processes."""
    out = tmp_path_factory.mktemp("sweeps") / "fixed"
    run_sweep(load_campaign(campaign_file), out, jobs=2, chunk_size=5, progress=False, tcu_variant="fixed")
    return out, pq.read_table(out / "results.parquet")


@pytest.mark.parametrize("tcu, rounding", [("float64", None), ("float32", None), ("fixed", None),
                                           ("float64", "float32"), ("float64", "fixed")])
def test_the_batch_loop_equals_the_rig_variant_by_variant_bit_for_bit_in_every_number_format(campaign_file, tcu, rounding):
    """A chunk runs in one compiled loop whatever the TCU's number format; its records are
    made for all the chunk's variants at once. Variant by variant on the rig (`build_rig`,
    `run_rig`: what `amt-hil sim` runs) the metrics and overflow counts are the same, bit for bit."""
    from hil.campaigns.worker import Chunk, run_one_by_one

    c = load_campaign(campaign_file)
    part = {k: v[:4] for k, v in design_columns(c).items()}
    seeds = noise_seeds(c.seed, 0, 4)
    for b, base in enumerate(c.bases):
        batch = run_batch(VariantBatch.of(Template.of(base), part, seeds), tcu, rounding)
        one = run_one_by_one(c, Chunk(b, 0, 4), part, seeds, tcu, rounding)
        assert one.run.tobytes() == batch.run.tobytes() and one.shifts.tobytes() == batch.shifts.tobytes()
        if tcu == "fixed":
            assert batch.overflows.tolist() == one.overflows.tolist()
        else:
            assert batch.overflows is None and one.overflows is None


def test_a_fixed_point_sweep_on_a_dask_localcluster_is_the_local_one(campaign_file, fixed_sweep, tmp_path):
    """The fixed-point records and their overflow counters go through Dask's workers (pickled
    chunks, results gathered) as through the local pool: the rows, run.tcu_overflows among them."""
    pytest.importorskip("dask.distributed")
    _, ref = fixed_sweep
    run_sweep(load_campaign(campaign_file), tmp_path / "dask", engine="dask", jobs=2, chunk_size=4, progress=False,
              reports=False, tcu_variant="fixed")
    t = pq.read_table(tmp_path / "dask" / "results.parquet")
    assert t.equals(ref) and t.column("run.tcu_overflows").null_count == 0


# sensors beyond the envelope's: speed noise at the plant table's maximum (10 rad/s standard
# deviation). The wheel-acceleration observer's state, sized on the sample's ranges, then
# leaves its format on this seed's draws (its tail: 2 of 40 seeds saturate) (the bias fit's states cannot: their formats hold
# design bounds, hil.formats.ranges._bias_means; the whole envelope saturates nothing)
SATURATING = '''name = "sensor-noise"
base = ["upshift-2-3"]
[design]
method = "full-factorial"
seed = 35
[[factors]]
key = "plant.noise_w_rad_s"
levels = [0.0, 10.0]
'''


def test_a_real_saturation_is_counted_alike_by_the_batch_loop_and_the_rig(tmp_path):
    """Not counters written in: a closed loop whose fixed-point TCU saturates a state. The
    batch loop and the rig count the same stores, variant by variant, and the sweep reports them."""
    from hil.campaigns.report import overflows_of
    from hil.campaigns.worker import Chunk, run_one_by_one

    (tmp_path / "c.toml").write_text(SATURATING)
    c = load_campaign(tmp_path / "c.toml")
    cols, seeds = design_columns(c), noise_seeds(c.seed, 0, 2)
    batch = run_batch(VariantBatch.of(Template.of(c.bases[0]), cols, seeds), "fixed")
    one = run_one_by_one(c, Chunk(0, 0, 2), cols, seeds, "fixed")
    assert one.run.tobytes() == batch.run.tobytes() and one.shifts.tobytes() == batch.shifts.tobytes()
    assert batch.overflows.tolist() == one.overflows.tolist()
    assert batch.overflows[0] == 0 and batch.overflows[1] > 0  # quiet sensors saturate nothing, the noisiest do
    rig = build_rig(variant_scenario(c, 0, {k: v[1] for k, v in cols.items()}, int(seeds[1]), 1), tcu_variant="fixed")
    run_rig(rig)
    assert set(rig.tcu.overflows()["by_signal"]) == {"dw.a_w_obs_rad_s2"}
    run_sweep(c, tmp_path / "o", jobs=1, progress=False, reports=False, tcu_variant="fixed")
    t = pq.read_table(tmp_path / "o" / "results.parquet")
    assert overflows_of(t) == {"runs": 1, "total": int(batch.overflows[1])}
    # the fixed-point TCU does not complete the noisy shift, float64 does (measured, a finding:
    # noise this far beyond the envelope is where the formats sized on the sample stop holding)
    assert t.column("completed").to_pylist() == [True, False]
    ref = run_batch(VariantBatch.of(Template.of(c.bases[0]), cols, seeds), "float64")
    assert ref.run["all_shifts_completed"].tolist() == [1, 1]


def test_worst_cases_written_on_worker_processes_are_the_ones_written_in_turn(campaign_file, reference, tmp_path):
    """write_reports with jobs = 2 (a sweep's local workers) against the reference sweep's
    worst/, written one after the other (jobs = 1): the same entries, signals and scenarios."""
    from types import SimpleNamespace

    from hil.campaigns.report import write_reports

    out, t = reference
    s = write_reports(load_campaign(campaign_file), tmp_path, t, SimpleNamespace(wall_s=1.0, variants_per_s=None), jobs=2)
    ref = json.loads((out / "summary.json").read_text())
    assert s["worst"] == ref["worst"] and s["plots"] == ref["plots"]
    n = 0
    for by_metric in ref["worst"].values():
        for w in by_metric.values():
            d = Path(w["scenario"]).parent
            for f in ("signals.csv", "scenario.toml"):
                assert (tmp_path / d / f).read_bytes() == (out / d / f).read_bytes(), (d, f)
            a, b = (json.loads((x / d / "metrics.json").read_text()) for x in (tmp_path, out))
            assert (a["shifts"], a["campaign"]) == (b["shifts"], b["campaign"]), d
            assert (tmp_path / d / "plot.png").stat().st_size > 10_000
            n += 1
    assert n >= 10


def test_a_chunks_overflow_totals_are_each_tcus_overflow_count(campaign_file):
    from controller.fixedrecords import overflow_counts, overflow_totals
    from hil.campaigns.batch import tcu_records_of

    c = load_campaign(campaign_file)
    part = {k: v[:5] for k, v in design_columns(c).items()}
    _, dw, u, y = tcu_records_of(VariantBatch.of(Template.of(c.bases[0]), part, noise_seeds(c.seed, 0, 5)), "fixed")
    rng = np.random.default_rng(1)
    for r in (dw, u, y):  # saturations the campaign never makes, written into the counters
        r["q_overflow"] = rng.integers(0, 1000, r["q_overflow"].shape)
    assert overflow_totals((dw, u, y)).tolist() == [overflow_counts({"dw": dw[i], "u": u[i], "y": y[i]})["total"]
                                                     for i in range(5)]


def test_parameters_rounded_onto_the_fixed_point_grid_are_each_formats_nearest_multiple(campaign_file):
    from controller.fixedrecords import fixed_dtypes
    from controller.qtype import qfields_of
    from controller.variants import round_parameters

    p = build_rig(variant_scenario(load_campaign(campaign_file), 0, {}, 1, 0)).tcu.design_p
    q = p.copy()
    round_parameters(q, "fixed")
    fmts = qfields_of(fixed_dtypes(p)[0])
    assert fmts
    for name, (_, f, _, elems) in fmts.items():
        fs = np.array([fe for _, fe in elems]) if elems else f
        v = np.asarray(p[name], np.float64)
        want = np.floor(v * 2.0 ** fs + 0.5) / 2.0 ** fs  # round to nearest, ties up, on a grid of 2^-f
        assert np.array_equal(np.asarray(q[name]), want.reshape(np.shape(q[name]))), name


def test_a_fixed_point_sweep_says_so_never_saturates_and_agrees_with_float64(fixed_sweep, reference):
    out, t = fixed_sweep
    ref_out, ref = reference
    assert json.loads((out / "manifest.json").read_text())["tcu_variant"] == "fixed"
    assert json.loads((ref_out / "manifest.json").read_text())["tcu_variant"] == "float64"
    s = json.loads((out / "summary.json").read_text())
    assert s["tcu_variant"] == "fixed" and s["tcu_overflows"] == {"runs": 0, "total": 0}
    assert json.loads((ref_out / "summary.json").read_text())["tcu_overflows"] is None
    assert t.column("run.tcu_overflows").to_pylist() == [0] * t.num_rows
    assert ref.column("run.tcu_overflows").null_count == ref.num_rows
    # the worst cases are the fixed-point TCU's runs, with their overflow counts
    worst = list((out / "worst").glob("*/*/metrics.json"))
    assert len(worst) >= 6
    for w in worst:
        m = json.loads(w.read_text())
        assert m["tcu_variant"] == "fixed" and m["tcu_overflows"]["total"] == 0, w
    # the same variants, shifts and outcomes as float64; duration and energy within the issue's
    # 1 % on every row but those listed with what they measured
    for col in ("variant", "base", "noise_seed", "shift", "kind", "outcome", "from_gear", "to_gear", "completed"):
        assert t.column(col).equals(ref.column(col)), col
    rows = list(zip(ref.column("variant").to_pylist(), ref.column("base").to_pylist()))
    over = {}
    for col in ("duration_s", "energy_J"):
        a, b = (np.asarray(x.column(col).to_pylist(), dtype=float) for x in (t, ref))
        assert np.array_equal(np.isnan(a), np.isnan(b)), col
        for i in np.flatnonzero(~np.isnan(b)):
            rel = abs(a[i] - b[i]) / abs(b[i])
            if rel > 0.01:
                over[(*rows[i], col)] = round(float(rel), 4)
    assert over == KNOWN_FIXED_OVER, over


# measured: {(variant, base, metric): relative error} over 1 % (with sums in the bias fit,
# (2, "short-down")'s duration was 3.16 % off; with bounded means none, until the landing's
# exponential tail: its lock-up 16 ticks from float64's)
KNOWN_FIXED_OVER: dict = {(2, "short-down", "duration_s"): 0.0261}
# measured with amt-hil backtoback: the rows beyond a bound and which. The lock-up waits for
# the landing's last rad/s of slip, where a plan a few 1e-3 rad/s off locks up ticks apart
# (2-5 ticks; 16 in (2, "short-down"), whose slip acceleration at lock-up is 8.3 rad/s^2 apart)
KNOWN_FIXED_BEYOND = {(0, "short-up"): ("transition_ticks",), (2, "short-up"): ("transition_ticks",),
                      (2, "short-down"): ("transition_ticks", "duration_rel", "slip_accel_abs_rad_s2"),
                      (7, "short-up"): ("transition_ticks",), (8, "short-up"): ("transition_ticks", "slip_accel_abs_rad_s2"),
                      (9, "short-up"): ("transition_ticks", "slip_accel_abs_rad_s2")}
KNOWN_B2B_BEYOND_METRICS = ("transition_ticks", "duration_rel", "energy_rel", "slip_accel_abs_rad_s2", "jerk_rel")


@pytest.mark.parametrize("tcu, rounding", [("fixed", None), ("float64", "fixed")])
def test_a_calibration_the_fixed_point_formats_cannot_hold_is_refused_before_anything_runs(campaign_file, tmp_path, tcu, rounding):
    """For the fixed-point TCU, and for a floor rounded onto its grid (which would clamp)."""
    (tmp_path / "up.toml").write_text(BASE_UP)
    (tmp_path / "down.toml").write_text(BASE_DOWN)
    (tmp_path / "c.toml").write_text(CAMPAIGN.replace("range = [40.0, 80.0]", "range = [40.0, 450.0]"))
    c = load_campaign(tmp_path / "c.toml")
    with pytest.raises(SweepError, match=r"^c.toml: base 'short-up': variant \d+: .*tcu.b3_1_s = [\d.]+.*: "
                                         r"tcu.kp3 = [\d.]+: the fixed-point TCU's derived parameter holds \|x\| < 2\^5"):
        run_sweep(c, tmp_path / "o", jobs=1, progress=False, tcu_variant=tcu, round_params=rounding)
    assert not (tmp_path / "o").exists()


def test_a_float32_chunk_reports_no_overflow_counts(campaign_file):
    from hil.campaigns.report import summary
    from hil.campaigns.worker import Chunk, run_chunk

    c = load_campaign(campaign_file)
    part = {k: v[:2] for k, v in design_columns(c).items()}
    t = run_chunk(c, Chunk(0, 0, 2), part, noise_seeds(c.seed, 0, 2), "float32")
    assert t.num_rows >= 2 and t.column("run.tcu_overflows").null_count == t.num_rows
    s = summary(c, t, "float32")
    assert s["tcu_variant"] == "float32" and s["tcu_overflows"] is None


def test_resume_refuses_another_tcu(campaign_file, tmp_path):
    from hil.campaigns.sweep import _manifest, prepare_out

    c = load_campaign(campaign_file)
    out = tmp_path / "r"
    m = _manifest(c, 5, 6)
    prepare_out(out, m, resume=False, force=False)
    (out / "chunks" / "x.parquet").write_bytes(b"")  # not empty
    with pytest.raises(SweepError, match=r"made with another tcu_variant \('float64', now 'fixed'\): its rows are another TCU's"):
        prepare_out(out, _manifest(c, 5, 6, "fixed"), resume=True, force=False)
    prepare_out(out, m, resume=True, force=False)  # the same TCU resumes


# -- back to back (amt-hil backtoback) --------------------------------------------------------------

def _edited_copy(src, dst, edit_rows=None, edit_manifest=None):
    """A copy of sweep folder `src` whose results (a dict of columns) and manifest went through
    the edits given."""
    import shutil

    import pyarrow as pa

    shutil.copytree(src, dst)
    if edit_rows:
        cols = pq.read_table(dst / "results.parquet").to_pydict()
        edit_rows(cols)
        pq.write_table(pa.table(cols), dst / "results.parquet")
    if edit_manifest:
        m = json.loads((dst / "manifest.json").read_text())
        edit_manifest(m)
        (dst / "manifest.json").write_text(json.dumps(m))
    return dst


def test_backtoback_of_a_sweep_against_itself_is_equivalent_everywhere(reference):
    from hil.formats.backtoback_sweeps import compare_sweeps

    out, t = reference
    r, rows = compare_sweeps(out, out)
    assert r["runs"] == {"total": 24, "equivalent": 24, "shift_count_differs": 0}
    assert r["shifts"]["within"] == r["shifts"]["total"] == t.num_rows
    assert all(v == 0 for v in r["shifts"]["broken_by"].values())
    for m in ("d.transition_ticks", "d.duration_rel", "d.energy_rel", "d.jerk_rel"):
        assert set(rows[m]) == {0}, m
    assert sorted(r["populations"]) == ["downshift 4->3", "upshift 2->3"]
    for ms in r["populations"].values():
        assert sorted(ms) == sorted(("duration_rel", "energy_rel", "slip_accel_abs_rad_s2", "jerk_rel"))
        for s in ms.values():
            assert s["n"] == 12 and s["mean"] == 0 and s["equivalent"] and s["ks_statistic"] == 0


def _row_of(cols, variant, base):
    return next(i for i, (v, b) in enumerate(zip(cols["variant"], cols["base"])) if (v, b) == (variant, base))


def test_backtoback_finds_exactly_the_rows_edited_beyond_a_bound(reference, tmp_path):
    """A copy of the float64 sweep with four shifts edited: 2 % on a duration, a request two
    ticks late, 1.5 rad/s^2 on a lock-up's slip acceleration, the go-to-slipping's end three
    ticks late with the lock-up where it was; 0.5 % on a fifth duration (within the bound). The
    report names the four, and only them, with the numbers put in, and the boundary where each
    moved shift first parts from the reference."""
    from hil.formats.backtoback_sweeps import compare_sweeps

    out, t = reference

    def edit(c):
        c["duration_s"][0] *= 1.02
        c["t_request"][3] += 0.002
        c["slip_accel_lockup_rad_s2"][5] += 1.5
        c["duration_s"][7] *= 1.005
        c["t_go_to_slipping"][9] += 0.003
        c["t_slipping_closing"][9] -= 0.003

    var = _edited_copy(out, tmp_path / "edited", edit)
    r, rows = compare_sweeps(out, var)
    broken = {i: b for i, b in enumerate(rows["broken"]) if b}
    assert sorted(broken) == [0, 3, 5, 9], broken
    assert rows["d.duration_rel"][0] == pytest.approx(0.02) and "duration_rel 0.02 > 0.01" in broken[0]
    assert rows["d.transition_ticks"][3] == 2 and "2 ticks from the reference's" in broken[3]
    assert rows["d.slip_accel_abs_rad_s2"][5] == pytest.approx(1.5)
    assert rows["d.duration_rel"][7] == pytest.approx(0.005) and rows["within"][7]
    assert rows["d.transition_ticks"][9] == 3 and rows["d.duration_rel"][9] == 0
    # a late request moves every boundary after it; the go-to-slipping's only its own
    assert [rows["first_boundary_beyond"][i] for i in (0, 3, 5, 7, 9)] == ["", "request", "", "", "go_to_slipping"]
    assert r["shifts"]["transition_first_beyond"] == {"request": 1, "slipping_opening": 0, "synchronization": 0,
                                                      "go_to_slipping": 1, "slipping_closing": 0}
    # every shift beyond the transition bound has its first boundary beyond named, and no other
    assert sum(r["shifts"]["transition_first_beyond"].values()) == r["shifts"]["broken_by"]["transition_ticks"]
    assert r["runs"]["equivalent"] == 20
    assert r["shifts"]["broken_by"] == {"transition_ticks": 2, "same_kind_gears_outcome": 0, "missing": 0, "duration_rel": 1,
                                        "energy_rel": 0, "slip_accel_abs_rad_s2": 1, "jerk_rel": 0}
    assert r["worst"]["duration_rel"]["value"] == pytest.approx(0.02)


def test_backtoback_counts_a_lost_shift_and_another_outcome_and_keeps_them_out_of_the_populations(reference, tmp_path):
    """Variant 0 on short-up loses its shift (its row becomes a run without any, shift -1);
    variant 1 on short-up's shift is aborted instead of completed."""
    from hil.formats.backtoback_sweeps import compare_sweeps

    out, t = reference
    lost, other = _row_of(t.to_pydict(), 0, "short-up"), _row_of(t.to_pydict(), 1, "short-up")

    def edit(c):
        for k in c:
            if k in ("shift",):
                c[k][lost] = -1
            elif k == "outcome":
                c[k][lost] = "none"
            elif k not in ("variant", "base", "noise_seed") and not k.startswith(("clutch.", "events", "plant.", "tcu.", "road.", "initial.", "run.")):
                c[k][lost] = False if k in ("completed",) or k.startswith("pass") else None
        c["outcome"][other] = "aborted"

    var = _edited_copy(out, tmp_path / "edited", edit)
    r, rows = compare_sweeps(out, var)
    assert r["runs"] == {"total": 24, "equivalent": 22, "shift_count_differs": 1}
    i, j = _row_of(rows, 0, "short-up"), _row_of(rows, 1, "short-up")
    assert rows["broken"][i] == "shift 0 only in the reference; 0 shifts in this run, 1 in the reference"
    assert rows["broken"][j] == "outcome 'aborted', reference 'completed'"
    assert rows["d.duration_rel"][j] == math.inf and not rows["within"][j]
    assert r["shifts"]["broken_by"] == {"transition_ticks": 0, "same_kind_gears_outcome": 1, "missing": 1, "duration_rel": 0,
                                        "energy_rel": 0, "slip_accel_abs_rad_s2": 0, "jerk_rel": 0}
    assert r["populations"]["upshift 2->3"]["duration_rel"]["n"] == 10
    assert r["populations"]["downshift 4->3"]["duration_rel"]["n"] == 12


def test_the_population_statistics_are_the_paired_t_and_two_sample_ks_tests():
    """The equivalence test (TOST) and the intervals against the one-sided t tests written out,
    and the KS statistic against the largest gap of the two empirical distributions, on a
    sample whose mean difference is inside the margin and one whose is outside; relative
    differences too."""
    from scipy import stats

    from hil.formats.backtoback_sweeps import _paired

    rng = np.random.default_rng(3)
    x = rng.uniform(1.0, 2.0, 40)
    for shift, rel, bound, equivalent in ((0.3, False, 1.0, True), (1.2, False, 1.0, False), (0.004, True, 0.01, True)):
        y = x + shift * (x if rel else 1.0) + rng.normal(0.0, 0.2 * (0.01 if rel else 1.0), 40)
        s = _paired(x, y, rel=rel, bound=bound)
        d = (y - x) / x if rel else y - x
        se = d.std(ddof=1) / np.sqrt(40)
        p_lo = stats.t.sf((d.mean() + bound) / se, 39)
        p_hi = stats.t.cdf((d.mean() - bound) / se, 39)
        assert s["tost_p"] == pytest.approx(max(p_lo, p_hi), rel=1e-9)
        assert s["equivalent"] is equivalent
        for key, q in (("ci90", 0.95), ("ci95", 0.975)):
            half = stats.t.ppf(q, 39) * se
            assert s[key] == pytest.approx([d.mean() - half, d.mean() + half])
        # TOST at 5 %: the 90 % interval within +-bound
        assert (-bound < s["ci90"][0] and s["ci90"][1] < bound) is equivalent
        pooled = np.sort(np.concatenate([x, y]))
        gap = np.max(np.abs(np.searchsorted(np.sort(x), pooled, "right") / 40 - np.searchsorted(np.sort(y), pooled, "right") / 40))
        assert s["ks_statistic"] == pytest.approx(gap) and s["ks_method"] == "exact"
    whole = np.arange(1.0, 41.0)  # differences exactly 0.5: no spread
    flat = _paired(whole, whole + 0.5, rel=False, bound=1.0)
    assert flat["ci90"] == [pytest.approx(0.5)] * 2 and flat["equivalent"]
    assert _paired(x[:1], x[:1], rel=False, bound=1.0)["equivalent"] is None


def test_backtoback_cli_fixed_point_against_float64(reference, fixed_sweep, tmp_path):
    out, ref = reference
    fixed, _ = fixed_sweep
    r = subprocess.run(AMT + ["backtoback", str(out), str(fixed), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "fixed against float64: campaign 't', 12 variants x 2 base(s)" in r.stdout
    rep = json.loads((tmp_path / "b" / "backtoback.json").read_text())
    assert rep["variant"]["tcu_overflows"] == {"runs": 0, "total": 0}
    rows = pq.read_table(tmp_path / "b" / "rows.parquet").to_pydict()
    assert len(rows["variant"]) == ref.num_rows
    # beyond a bound: the rows listed with what they measured, numbers the sweep test does not check
    beyond = {(v, b): tuple(m for m in KNOWN_B2B_BEYOND_METRICS if rows[f"d.{m}"][i] > rep["bounds"][m])
              for i, (v, b) in enumerate(zip(rows["variant"], rows["base"])) if not rows["within"][i]}
    assert beyond == {k: tuple(v) for k, v in KNOWN_FIXED_BEYOND.items()}, beyond
    i = _row_of(rows, 2, "short-down")
    assert rows["d.slip_accel_abs_rad_s2"][i] == pytest.approx(8.29, abs=0.1)
    assert rows["d.transition_ticks"][i] == 16
    assert rep["runs"]["equivalent"] == ref.num_rows - len(KNOWN_FIXED_BEYOND)  # a shift per run
    # as populations, the durations, energies and jerk peaks of each shift type are equivalent
    # within the bounds (the rows beyond are a lock-up a few ticks later or earlier, both ways)
    assert sorted(rep["populations"]) == ["downshift 4->3", "upshift 2->3"]
    for t, ms in rep["populations"].items():
        for m in ("duration_rel", "energy_rel", "jerk_rel"):
            assert ms[m]["n"] == 12 and ms[m]["equivalent"] is True, (t, m, ms[m])
    # a second time into the same folder: refused, then --force replaces it, leaving nothing else
    again = AMT + ["backtoback", str(out), str(fixed), "--out", str(tmp_path / "b")]
    r = subprocess.run(again, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "folder exists and is not empty (use --force" in r.stderr
    (tmp_path / "b" / "backtoback.json").write_text("{}")
    assert subprocess.run(again + ["--force"], capture_output=True, text=True, timeout=300).returncode == 0
    assert json.loads((tmp_path / "b" / "backtoback.json").read_text()) == rep
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
    # a folder with anything else in it is not replaced, even with --force
    (tmp_path / "b" / "notes.txt").write_text("mine")
    r = subprocess.run(again + ["--force"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "holds more than a back-to-back report" in r.stderr
    assert (tmp_path / "b" / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("case, reason", [
    ("no-manifest", "no manifest.json: not an `amt-hil sweep` folder"),
    ("incomplete", "complete is not true: the sweep did not finish"),
    ("other-seed", "manifest.json: seed is 12, "),
    ("other-code", "the code changed between the two sweeps"),
    ("no-seed", "manifest.json: no 'seed': not an `amt-hil sweep` manifest"),
    ("fewer-rows", "not the runs of "),
    ("corrupt-table", "results.parquet: not readable"),
    ("text-durations", "results.parquet: column 'duration_s' is string, not number"),
    ("out-is-a-file", "not a folder name"),
])
def test_backtoback_refuses_folders_it_cannot_compare_in_one_line(reference, tmp_path, case, reason):
    out, _ = reference
    edits = {
        "incomplete": {"edit_manifest": lambda m: m.update(complete=False)},
        "other-seed": {"edit_manifest": lambda m: m.update(seed=12)},
        "other-code": {"edit_manifest": lambda m: m.update(sources_sha256="0" * 64)},
        "no-seed": {"edit_manifest": lambda m: m.pop("seed")},
        "fewer-rows": {"edit_rows": lambda c: [v.pop() for v in c.values()]},
        "text-durations": {"edit_rows": lambda c: c.update(duration_s=[str(x) for x in c["duration_s"]])},
    }.get(case, {})
    var = _edited_copy(out, tmp_path / "v", **edits)
    if case == "no-manifest":
        (var / "manifest.json").unlink()
    if case == "corrupt-table":
        (var / "results.parquet").write_bytes(b"PAR1 not a table")
    dest = tmp_path / "b"
    if case == "out-is-a-file":
        dest.write_text("a file")
    r = subprocess.run(AMT + ["backtoback", str(out), str(var), "--out", str(dest)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("amt-hil: error: ") and reason in lines[0], r.stderr
    assert dest.is_file() if case == "out-is-a-file" else not dest.exists()


# -- the conditioning floor (amt-hil sweep --round-params, amt-hil backtoback --floor) ------------

@pytest.fixture(scope="module")
def floor_sweep(campaign_file, tmp_path_factory):
    """The float64 TCU's sweep with its parameters rounded through float32."""
    out = tmp_path_factory.mktemp("sweeps") / "floor"
    run_sweep(load_campaign(campaign_file), out, jobs=1, chunk_size=5, progress=False, round_params="float32")
    return out, pq.read_table(out / "results.parquet")


def test_a_floor_sweep_is_the_float64_tcu_with_its_parameters_rounded_through_float32(campaign_file, floor_sweep, reference):
    from controller.tcu import tcu_reset
    from hil.sim.cosim import run_rig

    out, t = floor_sweep
    assert json.loads((out / "manifest.json").read_text())["param_rounding"] == "float32"
    s = json.loads((out / "summary.json").read_text())
    assert (s["tcu_variant"], s["param_rounding"]) == ("float64", "float32")
    # a worst case reruns exactly with `amt-hil sim --round-params`: its scenario.toml holds the
    # parameters as designed, its metrics.json the rounding
    ty, by_metric = next(iter(s["worst"].items()))
    worst = by_metric["energy_J"]
    assert json.loads((out / Path(worst["scenario"]).parent / "metrics.json").read_text())["param_rounding"] == "float32"
    r = subprocess.run(AMT + ["sim", str(out / worst["scenario"]), "--round-params", "float32", "--out", str(out.parent / "rerun")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((out.parent / "rerun" / "metrics.json").read_text())
    assert m["param_rounding"] == "float32" and m["tcu_variant"] == "float64"
    assert m["shifts"][worst["shift"]]["energy_J"] == pytest.approx(worst["value"], rel=1e-9)
    c = load_campaign(campaign_file)
    cols = design_columns(c)
    seeds = noise_seeds(c.seed, 0, c.variants)
    rows = t.to_pydict()
    for b, base in enumerate(c.bases):
        for v in (0, 7):
            sc = variant_scenario(c, b, {k: x[v] for k, x in cols.items()}, int(seeds[v]), v)
            rig = build_rig(sc)  # the oracle: every float parameter through float32, then the reset
            p = rig.tcu.tcu_p
            for n in p.dtype.names:
                if p.dtype.fields[n][0].base == np.float64:
                    p[n] = np.asarray(p[n]).astype(np.float32).astype(np.float64)
            tcu_reset(p, rig.tcu.tcu_dw, rig.tcu.tcu_y, sc.initial_gear)
            want = scenario_metrics(sc, run_rig(rig).signals)["shifts"]
            got = [i for i in range(len(rows["variant"])) if rows["variant"][i] == v and rows["base"][i] == base.name]
            assert len(got) == len(want) >= 1
            for i, w in zip(got, want):
                assert rows["energy_J"][i] == pytest.approx(w["energy_J"], rel=1e-9)
                assert rows["duration_s"][i] == pytest.approx(w["duration_s"], abs=1e-9)
    # rounding by 6e-8 moves the closed loop: the floor is not the reference's rows again
    ref = reference[1].column("energy_J").to_numpy(zero_copy_only=False)
    assert not np.array_equal(ref, t.column("energy_J").to_numpy(zero_copy_only=False))


def test_mcnemar_of_the_paired_misses_is_the_binomial_tail_of_the_discordant_pairs():
    from hil.formats.backtoback_sweeps import _two_by_two

    v = np.array([True, True, True, False, False])
    f = np.array([False, False, True, True, False])
    r = _two_by_two(v, f)
    assert (r["variant"], r["floor"], r["both"], r["variant_only"], r["floor_only"]) == (3, 2, 1, 2, 1)
    assert r["mcnemar_p"] == pytest.approx(4 / 8) and not r["more_often_than_floor"]  # P(X >= 2), X ~ B(3, 1/2)
    r = _two_by_two(np.ones(7, bool), np.zeros(7, bool))
    assert r["mcnemar_p"] == pytest.approx(2.0 ** -7) and r["more_often_than_floor"]
    assert _two_by_two(v, v)["mcnemar_p"] is None  # no discordant pair: no evidence either way


def test_backtoback_with_a_floor_counts_the_floors_misses_beside_the_variants(reference, fixed_sweep, floor_sweep, tmp_path):
    from scipy import stats

    from hil.formats.backtoback_sweeps import BOUNDS, compare_sweeps

    out, ref = reference
    fixed, floor = fixed_sweep[0], floor_sweep[0]
    r = subprocess.run(AMT + ["backtoback", str(out), str(fixed), "--floor", str(floor), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "floor: float64 with its parameters rounded to float32" in r.stdout
    rep = json.loads((tmp_path / "b" / "backtoback.json").read_text())
    rows = pq.read_table(tmp_path / "b" / "rows.parquet").to_pydict()
    # the floor's columns are its own comparison with the reference, row for row
    as_report, as_variant = compare_sweeps(out, floor)
    for m in BOUNDS:
        assert rows[f"floor.d.{m}"] == as_variant[f"d.{m}"], m
    assert rows["floor.within"] == as_variant["within"]
    f = rep["floor"]
    assert f["shifts"] == {"total": ref.num_rows, "within": sum(as_variant["within"]),
                           "transition_first_beyond": as_report["shifts"]["transition_first_beyond"]}
    for m in BOUNDS:
        v = np.asarray(rows[f"d.{m}"], float) > BOUNDS[m]
        w = np.asarray(as_variant[f"d.{m}"], float) > BOUNDS[m]
        c = f["bounds"][m]
        assert (c["variant"], c["floor"], c["both"]) == (v.sum(), w.sum(), (v & w).sum()), m
        n = int((v ^ w).sum())
        want = stats.binomtest(int((v & ~w).sum()), n, 0.5, alternative="greater").pvalue if n else None
        assert c["mcnemar_p"] == (pytest.approx(want) if n else None), m
    assert f["any_bound"]["variant"] == rows["within"].count(False)
    assert sorted(f["types"]) == ["downshift 4->3", "upshift 2->3"]
    types = np.asarray(rows["type"])
    for t, e in f["types"].items():
        assert set(e["abs_diff"]) == {"duration_rel", "energy_rel", "slip_accel_abs_rad_s2", "jerk_rel"}, t
        assert all(x["n"] == 12 for x in e["abs_diff"].values()), t
        for m, x in e["abs_diff"].items():  # the one-sided signed-rank test of the two |differences|, recomputed
            v, w = (np.asarray(rows[c], float)[types == t] for c in (f"d.{m}", f"floor.d.{m}"))
            want = None if np.array_equal(v, w) else stats.wilcoxon(v, w, alternative="greater").pvalue
            assert x["wilcoxon_p"] == (None if want is None else pytest.approx(want)), (t, m)


def test_backtoback_marks_a_floor_run_with_another_number_of_shifts_as_it_marks_the_variants(reference, fixed_sweep,
                                                                                             floor_sweep, tmp_path):
    from hil.formats.backtoback_sweeps import compare_sweeps

    out, _ = reference

    def extra_shift(c):  # run (variant 3, first base) gets a second copy of its last shift
        i = max(j for j, (v, b) in enumerate(zip(c["variant"], c["base"])) if v == 3 and b == c["base"][0])
        for k, col in c.items():
            col.insert(i + 1, col[i] + 1 if k == "shift" else col[i])
    floor = _edited_copy(floor_sweep[0], tmp_path / "f", edit_rows=extra_shift)
    rep, rows = compare_sweeps(out, fixed_sweep[0], floor)
    _, as_variant = compare_sweeps(out, floor)
    base0 = rows["base"][0]
    marked = [i for i, (v, b) in enumerate(zip(rows["variant"], rows["base"])) if v == 3 and b == base0]
    assert marked and not any(rows["floor.within"][i] for i in marked)
    by_key = {k: w for k, w in zip(zip(as_variant["variant"], as_variant["base"], as_variant["shift"]), as_variant["within"])}
    assert rows["floor.within"] == [by_key[k] for k in zip(rows["variant"], rows["base"], rows["shift"])]


@pytest.mark.parametrize("case, reason", [
    ("not-a-floor", "tcu_variant 'fixed', param_rounding None: --floor takes a sweep of the float64 TCU with its parameters rounded"),
    ("other-seed", "manifest.json: seed is 12, "),
    ("other-runs", "not the runs of "),
    ("ref-not-float64", "with --floor, REF is the float64 TCU's sweep as designed (tcu_variant 'fixed'"),
])
def test_backtoback_refuses_a_floor_that_is_none_in_one_line(reference, fixed_sweep, floor_sweep, tmp_path, case, reason):
    out, _ = reference
    edits = {"other-seed": {"edit_manifest": lambda m: m.update(seed=12)},
             "other-runs": {"edit_rows": lambda c: [v.pop() for v in c.values()]}}.get(case)
    floor = fixed_sweep[0] if case == "not-a-floor" else _edited_copy(floor_sweep[0], tmp_path / "f", **edits) if edits \
        else floor_sweep[0]
    ref = fixed_sweep[0] if case == "ref-not-float64" else out
    r = subprocess.run(AMT + ["backtoback", str(ref), str(fixed_sweep[0]), "--floor", str(floor), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and reason in lines[0], r.stderr
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("command", ["sweep", "sim"])
def test_round_params_takes_the_float64_tcu_only_and_says_so_before_anything_runs(campaign_file, tmp_path, command):
    what = str(campaign_file) if command == "sweep" else "upshift-2-3"
    r = subprocess.run(AMT + [command, what, "--tcu", "fixed", "--round-params", "float32", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["amt-hil: error: --round-params: parameter rounding 'float32' with tcu variant "
                                             "'fixed': it rounds the float64 TCU's parameters (the fixed TCU rounds its own)"]
    assert not (tmp_path / "o").exists()
