"""The real HIL path: PLANT and TCU nodes in two processes over SocketCAN vcan0, recorded at
the same time by can-utils' `candump -L vcan0`. Runs natively where vcan0 exists, otherwise
inside the VM (tests/vcan/test_vcan_vm.py)."""
import shutil
import subprocess
import sys
import time

import can
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.can.e2e import USABLE, E2EReceiver, E2EStatus
from tests.helpers import shift_scenario_toml

pytestmark = pytest.mark.vcan
VM_WARM = ["hil.nodes.steps:compile_all"]  # compiled on the host before the VM boots (docs/vcan.md)


@pytest.fixture(scope="module")
def vcan_run(tmp_path_factory):
    """One lock-step run of upshift-2-3 over vcan0, its nodes in two processes, this test
    process supervising and tracing (as `amt-hil run` does), candump recording alongside.
    In the VM every Python start-up costs tens of seconds, so the run is made in-process
    rather than through a third interpreter."""
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.sim.scenario import load_scenario

    assert shutil.which("candump"), "can-utils' candump is needed on the vcan path"
    d = tmp_path_factory.mktemp("vcan")
    cap, trace = d / "candump.log", d / "trace.asc"
    with open(cap, "w") as f:
        dump = subprocess.Popen(["candump", "-L", "-r", str(8 << 20), "vcan0"], stdout=f)  # big buffer: a loaded VM
        time.sleep(1.0)  # candump's socket is bound before the first frame
        try:
            result = run_hil(load_scenario("upshift-2-3"), parse_bus("socketcan:vcan0"), "lockstep", trace=trace)
            time.sleep(1.0)
        finally:
            dump.terminate()
            dump.wait(10)
    return cap, result, trace


def test_candump_saw_every_frame_the_trace_says_was_sent(vcan_run):
    cap, result, trace = vcan_run
    hil = result.hil
    assert hil["processes"] == 2

    def by_id(path):
        streams = {}
        for m in can.LogReader(str(path)):
            streams.setdefault(m.arbitration_id, []).append(bytes(m.data))
        return streams

    # Each sender's frames keep their order at every listener; across the two nodes vcan gives
    # no global order (a frame reaches the listening sockets one after the other, and the plant
    # may react to TCU_Command before candump has it), so the streams are compared per frame id.
    dumped, traced = by_id(cap), by_id(trace)
    assert dumped.keys() == traced.keys()
    for frame_id in dumped:
        assert dumped[frame_id] == traced[frame_id], hex(frame_id)
    assert sum(map(len, dumped.values())) == sum(v["sent"] for v in hil["frames"].values())


def test_every_captured_frame_has_a_good_counter_and_crc(vcan_run):
    cap, _, _ = vcan_run
    matrix = load_dbc(DEFAULT_DBC)
    receivers = {m.frame_id: E2EReceiver(m.e2e) for m in matrix.messages.values()}
    statuses = [receivers[m.arbitration_id].check(bytes(m.data), 0) for m in can.LogReader(str(cap))]
    assert statuses.count(E2EStatus.INITIAL) == len(receivers)
    assert all(s is E2EStatus.OK or s is E2EStatus.INITIAL for s in statuses)
    assert set(statuses) <= USABLE


def test_cantools_decode_reads_the_capture(vcan_run, monkeypatch, capsys):
    # `cantools decode --single-line hil/amt.dbc < capture`, its subcommand run in this process
    # (a new interpreter importing cantools costs minutes in the emulated VM)
    import argparse

    from cantools.subparsers import decode as cantools_decode

    cap, _, _ = vcan_run
    parser = argparse.ArgumentParser(prog="cantools")
    cantools_decode.add_subparser(parser.add_subparsers(dest="subcommand", required=True))
    args = parser.parse_args(["decode", "--single-line", str(DEFAULT_DBC)])
    with open(cap) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        args.func(args)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == sum(1 for _ in open(cap))
    for name in ("PLANT_Speeds(", "PLANT_Actuation(", "DRIVER(", "TCU_Command(", "TCU_Status("):
        assert sum(name in line for line in lines) > 0, name
    assert not any("Unknown frame id" in line for line in lines)


def test_metrics_over_vcan_match_the_in_process_run(vcan_run):
    from hil.runs.metrics import compute_metrics
    from hil.sim.cosim import simulate

    _, result, _ = vcan_run
    hil = compute_metrics(result.signals)
    sim = compute_metrics(simulate(result.scenario).signals)
    assert len(hil["shifts"]) == len(sim["shifts"]) >= 1
    for a, b in zip(hil["shifts"], sim["shifts"]):
        assert (a["from_gear"], a["to_gear"]) == (b["from_gear"], b["to_gear"])
        assert abs(a["duration_s"] - b["duration_s"]) <= 0.005
        assert abs(a["energy_J"] - b["energy_J"]) <= 0.05 * abs(b["energy_J"]) + 5.0
    assert abs(hil["w_e_min_rad_s"] - sim["w_e_min_rad_s"]) < 1.0


RT_SCENARIO = shift_scenario_toml("vcan-realtime", 0.8)


def test_a_real_time_two_process_run_over_vcan_runs_to_its_end(tmp_path):
    """Issue 27's regression on SocketCAN: a real-time run (the TCU on its own clock) ends with
    both nodes' results. In the emulated VM the plant cannot keep real time, so what is checked
    is that the run ends whole, not its shift quality (that is the lock-step run's, above), and
    the run is short (0.8 s, a shift under way): under emulation 2500 real-time ticks took 204 s,
    against 88 s for the lock-step run of the same scenario."""
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.sim.scenario import load_scenario

    trace = tmp_path / "rt.asc"
    (tmp_path / "rt.toml").write_text(RT_SCENARIO)
    result = run_hil(load_scenario(tmp_path / "rt.toml"), parse_bus("socketcan:vcan0"), "realtime", trace=trace)
    h = result.hil
    assert h["processes"] == 2 and h["mode"] == "realtime" and h["ticks"] == 800
    # --rt auto, the default: root in the guest, two vCPUs, so each node on its own at SCHED_FIFO
    assert (h["rt"]["plant"]["sched"], h["rt"]["tcu"]["sched"]) == ("SCHED_FIFO", "SCHED_FIFO")
    assert len(result.signals) == 800 and h["tcu_own_clock_steps"] >= 0
    frames = list(can.LogReader(str(trace)))
    speeds = load_dbc(DEFAULT_DBC).messages["PLANT_Speeds"].frame_id
    assert sum(f.arbitration_id == speeds for f in frames) == 800  # every tick's trigger, traced
