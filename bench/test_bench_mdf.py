"""signals.mf4 against signals.csv for a 60 s run (60,000 ticks): writing each, and reading each
back (asammdf against the CSV reader, hil.sim.signals.read_csv). Issue 30's targets: writing
the MF4 costs no more than the CSV, reading it is faster than the CSV.

The 60 s of signals are upshifts' 11 s run repeated (the file formats do not care what the
numbers mean; the time column is the tick's).

Run: .venv/bin/python -m pytest bench/test_bench_mdf.py --benchmark-only \
         --benchmark-columns=min,median,max,rounds --benchmark-group-by=group
"""
import numpy as np
import pytest

from blocks.codes import TICK_S
from hil.runs.mdf import write_signals_mf4
from hil.sim.signals import read_csv, write_csv

N_TICKS = 60_000


@pytest.fixture(scope="module")
def run_60s():
    from hil.runs.metrics import scenario_metrics
    from hil.sim.cosim import run_rig
    from hil.sim.rig import build_rig
    from hil.sim.scenario import load_scenario

    sc = load_scenario("upshifts")
    sig = run_rig(build_rig(sc)).signals
    metrics = scenario_metrics(sc, sig)
    big = np.resize(sig, N_TICKS)
    big["t"] = np.arange(N_TICKS) * TICK_S
    return big, metrics


@pytest.fixture(scope="module")
def written(run_60s, tmp_path_factory):
    sig, metrics = run_60s
    d = tmp_path_factory.mktemp("mdf")
    write_csv(d / "signals.csv", sig)
    write_signals_mf4(d / "signals.mf4", sig, metrics)
    return d


def test_write_csv(benchmark, run_60s, tmp_path):
    benchmark.group = "write 60 s of signals"
    benchmark.pedantic(write_csv, args=(tmp_path / "signals.csv", run_60s[0]), rounds=5)


def test_write_mf4(benchmark, run_60s, tmp_path):
    benchmark.group = "write 60 s of signals"
    benchmark.pedantic(write_signals_mf4, args=(tmp_path / "signals.mf4", *run_60s), rounds=5)


def test_read_csv(benchmark, written):
    benchmark.group = "read 60 s of signals"
    out = benchmark.pedantic(read_csv, args=(written / "signals.csv",), rounds=5)
    assert len(out) == N_TICKS


def _read_mf4(path):
    from asammdf import MDF

    with MDF(path) as mdf:
        return {c.name: mdf.get(c.name, group=0, raw=True).samples for c in mdf.groups[0].channels}


def test_read_mf4(benchmark, written):
    benchmark.group = "read 60 s of signals"
    out = benchmark.pedantic(_read_mf4, args=(written / "signals.mf4",), rounds=5)
    assert len(out["w_e"]) == N_TICKS
