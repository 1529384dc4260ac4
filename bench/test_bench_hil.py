"""HIL benchmarks (pytest-benchmark; never pass/fail on time):

- lock-step HIL cost per tick, side by side with the floor of the same bus: a minimal
  ping-pong of the same frames per tick with raw python-can (bench/pingpong.py), doing the
  same I/O as the HIL: the HIL has a recorder listening on the bus (no trace file on the
  virtual bus here; DIR/trace.blf in the supervising process for the two-process runs through
  `amt-hil run --out DIR`), so the floor gets the same recorder (`record`, `trace`); the raw
  floor without a recorder is a row of its own. On the virtual bus (one process), over
  udp_multicast in a private network namespace (two processes), and over vcan0 where it
  exists (two processes);
- the real-time lateness distribution of the 1 kHz pacing (virtual bus, one process).

Each benchmark round is one whole run of N ticks; `extra_info` has the per-tick cost in us.

    make bench          # or: .venv/bin/python -m pytest bench/test_bench_hil.py --benchmark-only
"""
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

import pytest
from pingpong import run as pingpong  # bench/ is on sys.path when pytest collects bench/

from hil.can.bus import BusSpec
from hil.nodes.runner import run_hil
from hil.sim.scenario import load_scenario

SCENARIO = "upshift-2-3"  # 2500 ticks
NETNS = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
UDP = "udp_multicast:239.74.163.2"
HAVE_NETNS = os.geteuid() == 0 and shutil.which("unshare") is not None
HAVE_VCAN = os.path.exists("/sys/class/net/vcan0")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO)


def _per_round(benchmark, fn, per_tick):
    """`fn` wrapped so that each round's per-tick cost (us, from its result) lands in
    extra_info: `per_tick_us_rounds`, and `per_tick_us` their median."""
    rounds = benchmark.extra_info.setdefault("per_tick_us_rounds", [])

    def run(*args):
        r = fn(*args)
        rounds.append(per_tick(r))
        benchmark.extra_info["per_tick_us"] = statistics.median(rounds)
        return r

    return run


@pytest.mark.benchmark(group="hil-lockstep-virtual")
def test_hil_lockstep_virtual(benchmark, scenario):
    run = _per_round(benchmark, run_hil, lambda r: r.sim_wall_s / r.hil["ticks"] * 1e6)
    r = benchmark.pedantic(run, args=(scenario, BusSpec("virtual", "bench"), "lockstep"), rounds=5, iterations=1)
    benchmark.extra_info["ticks"] = r.hil["ticks"]


@pytest.mark.benchmark(group="hil-lockstep-virtual")
def test_floor_pingpong_virtual_same_io(benchmark, scenario):
    """The floor with the HIL's recorder on a third bus (no trace file, as the HIL row)."""
    run = _per_round(benchmark, pingpong, lambda r: r["per_tick_us"])
    r = benchmark.pedantic(run, args=("virtual", scenario.n_ticks, True), rounds=5, iterations=1)
    benchmark.extra_info["ticks"] = r["ticks"]


@pytest.mark.benchmark(group="hil-lockstep-virtual")
def test_floor_pingpong_virtual_raw(benchmark, scenario):
    run = _per_round(benchmark, pingpong, lambda r: r["per_tick_us"])
    r = benchmark.pedantic(run, args=("virtual", scenario.n_ticks), rounds=5, iterations=1)
    benchmark.extra_info["ticks"] = r["ticks"]


def _in_netns(args):
    cmd = " ".join(f"'{a}'" for a in args)
    out = subprocess.run(["unshare", "-n", "sh", "-c", f"{NETNS} && {cmd}"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout


def _hil_two_process(bus, in_netns):
    """One two-process HIL run through the CLI; returns its stepping wall time and hil stats."""
    with tempfile.TemporaryDirectory() as d:
        args = [sys.executable, "-m", "hil.cli", "run", SCENARIO, "--bus", bus, "--out", f"{d}/o"]
        if in_netns:
            _in_netns(args)
        else:
            subprocess.run(args, check=True, capture_output=True, timeout=600)
        m = json.load(open(f"{d}/o/metrics.json"))
    return m["timing"]["sim_wall_s"], m["hil"]


def _pingpong_two_process(bus, ticks, in_netns, same_io=True):
    """The floor in two processes; with `same_io` beside a third that records DIR/trace.blf,
    as `amt-hil run --out DIR` does."""
    with tempfile.TemporaryDirectory() as d:
        args = [sys.executable, "-m", "bench.pingpong", "--bus", bus, "--ticks", str(ticks)]
        if same_io:
            args += ["--trace", f"{d}/trace.blf"]
        text = _in_netns(args) if in_netns else subprocess.run(args, check=True, capture_output=True, text=True).stdout
    return json.loads(text.strip().splitlines()[-1])


@pytest.mark.skipif(not HAVE_NETNS, reason="needs root and unshare for a private network namespace")
@pytest.mark.benchmark(group="hil-lockstep-udp-2proc")
def test_hil_lockstep_udp_two_processes(benchmark, scenario):
    run = _per_round(benchmark, _hil_two_process, lambda r: r[0] / r[1]["ticks"] * 1e6)
    _, hil = benchmark.pedantic(run, args=(UDP, True), rounds=5, iterations=1)
    benchmark.extra_info["round_trip_p50_ms"] = hil["round_trip_ms"]["p50"]


@pytest.mark.skipif(not HAVE_NETNS, reason="needs root and unshare for a private network namespace")
@pytest.mark.benchmark(group="hil-lockstep-udp-2proc")
def test_floor_pingpong_udp_two_processes_same_io(benchmark, scenario):
    run = _per_round(benchmark, _pingpong_two_process, lambda r: r["per_tick_us"])
    benchmark.pedantic(run, args=(UDP, scenario.n_ticks, True), rounds=5, iterations=1)


@pytest.mark.skipif(not HAVE_NETNS, reason="needs root and unshare for a private network namespace")
@pytest.mark.benchmark(group="hil-lockstep-udp-2proc")
def test_floor_pingpong_udp_two_processes_raw(benchmark, scenario):
    run = _per_round(benchmark, _pingpong_two_process, lambda r: r["per_tick_us"])
    benchmark.pedantic(run, args=(UDP, scenario.n_ticks, True, False), rounds=5, iterations=1)


@pytest.mark.skipif(not HAVE_VCAN, reason="no vcan0 on this machine")
@pytest.mark.benchmark(group="hil-lockstep-vcan-2proc")
def test_hil_lockstep_vcan_two_processes(benchmark, scenario):
    run = _per_round(benchmark, _hil_two_process, lambda r: r[0] / r[1]["ticks"] * 1e6)
    benchmark.pedantic(run, args=("socketcan:vcan0", False), rounds=2, iterations=1)


@pytest.mark.skipif(not HAVE_VCAN, reason="no vcan0 on this machine")
@pytest.mark.benchmark(group="hil-lockstep-vcan-2proc")
def test_floor_pingpong_vcan_two_processes_same_io(benchmark, scenario):
    run = _per_round(benchmark, _pingpong_two_process, lambda r: r["per_tick_us"])
    benchmark.pedantic(run, args=("socketcan:vcan0", scenario.n_ticks, False), rounds=2, iterations=1)


@pytest.mark.skipif(not HAVE_VCAN, reason="no vcan0 on this machine")
@pytest.mark.benchmark(group="hil-lockstep-vcan-2proc")
def test_floor_pingpong_vcan_two_processes_raw(benchmark, scenario):
    run = _per_round(benchmark, _pingpong_two_process, lambda r: r["per_tick_us"])
    benchmark.pedantic(run, args=("socketcan:vcan0", scenario.n_ticks, False, False), rounds=2, iterations=1)


@pytest.mark.benchmark(group="hil-realtime")
def test_realtime_lateness_virtual(benchmark, scenario):
    r = benchmark.pedantic(run_hil, args=(scenario, BusSpec("virtual", "bench-rt"), "realtime"), rounds=1, iterations=1)
    h = r.hil
    benchmark.extra_info.update({
        "pacer": h["pacer"], "lateness_ms": h["lateness_ms"], "period_ms": h["period_ms"],
        "overruns": h["overruns"], "late_replies": h["late_replies"], "round_trip_ms": h["round_trip_ms"],
    })
