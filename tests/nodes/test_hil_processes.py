"""Two-process HIL runs (PLANT and TCU nodes in their own processes, sharing only the bus) over
python-can's udp_multicast transport, inside a private network namespace made for each test
(`unshare -n`, loopback only: never the machine's real interfaces). The SocketCAN variant of
the same run is tests/vcan/test_vcan_hil.py (vcan0 natively or in the VM)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.nodes.runner import DIE_AT_ENV, IGNORE_STOP_ENV, STOP_TIMEOUT_ENV
from hil.runs.metrics import compute_metrics
from hil.sim.cosim import simulate
from hil.sim.scenario import load_scenario
from hil.sim.signals import read_csv

GROUP = "239.74.163.2"
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
AMT = [sys.executable, "-m", "hil.cli"]

pytestmark = [pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None,
                                 reason="needs root and unshare(1) to make a private network namespace"),
              pytest.mark.slow]  # `make test-fast` leaves it out: node processes in network namespaces


def _in_netns(args, **kw):
    cmd = " ".join(["exec"] + [f"'{a}'" for a in args])
    return ["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && {cmd}"]


def _run(args, timeout=240, env=None):
    return subprocess.run(_in_netns(args), capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def udp_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("udp")
    out, trace = d / "out", d / "trace.log"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--mode", "lockstep",
                    "--out", str(out), "--trace", str(trace)])
    assert r.returncode == 0, r.stderr
    return out, trace


def test_two_process_lockstep_over_udp_multicast_matches_the_in_process_sim(udp_run):
    out, _ = udp_run
    m = json.loads((out / "metrics.json").read_text())
    assert m["hil"]["processes"] == 2 and m["hil"]["bus"] == f"udp_multicast:{GROUP}"
    sim = simulate(load_scenario("upshift-2-3")).signals
    hil = read_csv(out / "signals.csv")
    assert np.max(np.abs(hil["w_e"] - sim["w_e"])) < 1.0
    # a phase change may move by one tick: the bearing then differs by at most one tick of its
    # fastest ramp (rate limit 200 mm/s * 1 ms = 0.2 mm)
    assert np.max(np.abs(hil["x_c"] - sim["x_c"])) < 0.2
    ms = compute_metrics(sim)["shifts"]
    assert [(s["from_gear"], s["to_gear"]) for s in m["shifts"]] == [(s["from_gear"], s["to_gear"]) for s in ms]
    for a, b in zip(m["shifts"], ms):
        assert abs(a["duration_s"] - b["duration_s"]) <= 0.005


@pytest.mark.parametrize("variant", ["float32", "fixed"])
def test_a_tcu_variant_in_its_own_process_over_udp_multicast_is_the_virtual_bus_one(tmp_path, variant):
    """`--tcu float32|fixed` reaches the TCU node's process; lock-step makes its run the
    in-process virtual bus's, tick for tick, and a fixed-point TCU's overflow count comes back
    from that process. (Over SocketCAN, in the VM: the fixed-point one, tests/vcan.)"""
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil

    out = tmp_path / "fx"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--mode", "lockstep", "--tcu", variant,
                    "--out", str(out), "--no-trace"])
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["hil"]["processes"] == 2 and m["tcu_variant"] == variant
    assert m.get("tcu_overflows") == ({"total": 0, "by_signal": {}} if variant == "fixed" else None)
    virt = run_hil(load_scenario("upshift-2-3"), parse_bus("virtual"), "lockstep", tcu_variant=variant).signals
    hil = read_csv(out / "signals.csv")
    np.testing.assert_array_equal(hil["phase"], virt["phase"])
    np.testing.assert_allclose(hil["T_e_ref"], virt["T_e_ref"], rtol=0, atol=1e-9)  # signals.csv's digits


def test_two_process_trace_has_every_frame_both_directions(udp_run):
    out, trace = udp_run
    h = json.loads((out / "metrics.json").read_text())["hil"]
    frames = list(can.LogReader(str(trace)))
    ids = [f.arbitration_id for f in frames]
    sent = sum(v["sent"] for v in h["frames"].values())
    assert len(frames) == sent == h["trace_frames"]
    assert h["trace_frames_missing"] == 0
    assert ids.count(0x0A0) == ids.count(0x0B0) == h["ticks"]  # PLANT_Speeds and TCU_Command
    # UDP may drop: but on loopback in lock-step nothing was lost or late
    assert h["lost_frames"] == h["crc_errors"] == h["late_replies"] == 0


def test_a_dying_tcu_node_is_reported_within_a_few_ticks_and_the_trace_stays_readable(tmp_path):
    trace = tmp_path / "t.asc"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--out", str(tmp_path / "o"),
                    "--trace", str(trace)], env={DIE_AT_ENV: "700"})
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "TCU node died (exit code 3)" in err[0]
    ticks = int(err[0].split(" after ")[1].split()[0])
    assert 700 <= ticks <= 710  # the supervisor noticed within a few ticks
    assert not (tmp_path / "o").exists()
    frames = list(can.LogReader(str(trace)))
    assert sum(f.arbitration_id == 0x0B0 for f in frames) == 700


def test_a_tcu_node_that_does_not_stop_is_reported_in_one_line_and_keeps_the_trace(tmp_path):
    """A hung TCU (it keeps serving the bus after the plant's end): the supervisor waits its
    stop timeout, names the node and what it was doing, and the folder keeps the whole trace."""
    out = tmp_path / "o"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--out", str(out)],
             env={IGNORE_STOP_ENV: "1", STOP_TIMEOUT_ENV: "2"})
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "TCU node did not stop within 2 s of the plant's end" in err[0], err
    assert "still serving the bus after 2500 ticks" in err[0] and f"kept {out}/" in err[0], err
    assert sorted(p.name for p in out.iterdir()) == ["incomplete.json", "trace.blf"]
    assert "did not stop" in json.loads((out / "incomplete.json").read_text())["reason"]
    frames = list(can.LogReader(str(out / "trace.blf")))
    speeds = load_dbc(DEFAULT_DBC).messages["PLANT_Speeds"].frame_id
    assert sum(f.arbitration_id == speeds for f in frames) == 2500  # every tick's trigger


def test_a_dying_tcu_node_keeps_the_run_folder_with_its_complete_trace(tmp_path):
    out = tmp_path / "o"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--out", str(out)], env={DIE_AT_ENV: "700"})
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "TCU node died (exit code 3)" in err[0] and f"kept {out}/" in err[0], err
    assert sorted(p.name for p in out.iterdir()) == ["incomplete.json", "trace.blf"]
    assert "TCU node died" in json.loads((out / "incomplete.json").read_text())["reason"]
    frames = list(can.LogReader(str(out / "trace.blf")))
    assert sum(f.arbitration_id == 0x0B0 for f in frames) == 700
    assert not list(tmp_path.glob(".o.*"))  # no stage left behind


def _staged_trace(tmp_path):
    found = list(tmp_path.glob(".o.*.partial/trace.blf"))
    return found[0] if found else None


def test_ctrl_c_stops_both_nodes_and_keeps_the_folder_with_a_complete_trace(tmp_path):
    # real time: the 11 s scenario lasts 11 s, so the interrupt surely comes mid-run
    p = subprocess.Popen(_in_netns(AMT + ["run", "upshifts", "--bus", f"udp_multicast:{GROUP}", "--mode", "realtime",
                                          "--out", str(tmp_path / "o")]),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (_staged_trace(tmp_path) is None or _staged_trace(tmp_path).stat().st_size < 1):
        time.sleep(0.2)
    time.sleep(2.0)  # let frames flow
    os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    out = tmp_path / "o"
    assert sorted(q.name for q in out.iterdir()) == ["incomplete.json", "trace.blf"], err
    assert json.loads((out / "incomplete.json").read_text())["reason"] == "interrupted (Ctrl-C)"
    frames = list(can.LogReader(str(out / "trace.blf")))
    assert 100 < len(frames) < 11000 * 3.3  # mid-run: more than a few ticks, fewer than all
    # both nodes are gone: nothing is left in the run's process group (other jobs on the
    # machine may run python-can processes of their own: look only at this run's)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _group_alive(p.pid):
        time.sleep(0.1)
    assert not _group_alive(p.pid), subprocess.run(["pgrep", "-a", "-g", str(p.pid)], capture_output=True, text=True).stdout


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def test_a_real_time_two_process_run_over_udp_multicast_runs_to_its_end(tmp_path, udp_run):
    """The regression of issue 27: the TCU's own clock sends every tick and udp_multicast echoes
    a sender's frames, so a TCU that took its own echoes for the plant's never saw the bus go
    quiet, never stopped, and the run died reading results it had not written."""
    out = tmp_path / "o"
    r = _run(AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--mode", "realtime", "--out", str(out)])
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["hil"]["processes"] == 2 and m["hil"]["mode"] == "realtime" and m["hil"]["ticks"] == 2500
    assert m["hil"]["tcu_own_clock_steps"] >= 0
    # --rt auto, the default, as root on two cores: each node on its own core at SCHED_FIFO, memory locked
    rt = m["hil"]["rt"]
    assert rt["mode"] == "auto" and not rt["plant"]["refused"] and not rt["tcu"]["refused"]
    assert (rt["plant"]["sched"], rt["plant"]["priority"], rt["tcu"]["sched"], rt["tcu"]["priority"]) == \
        ("SCHED_FIFO", 80, "SCHED_FIFO", 79)
    assert rt["plant"]["mlockall"] and rt["tcu"]["mlockall"]
    if len(os.sched_getaffinity(0)) >= 2:
        assert rt["plant"]["cpu"] != rt["tcu"]["cpu"] and None not in (rt["plant"]["cpu"], rt["tcu"]["cpu"])
    lock = json.loads((udp_run[0] / "metrics.json").read_text())
    assert lock["hil"]["rt"]["mode"] == "off"  # lock-step: its clock is the plant's frames
    # the same shift, completed; its timing is the machine's (a shared machine's lateness shows
    # in the run's hil section, not here)
    assert [(s["from_gear"], s["to_gear"], s["outcome"]) for s in m["shifts"]] == \
        [(s["from_gear"], s["to_gear"], s["outcome"]) for s in lock["shifts"]] == [(2, 3, "completed")]
    assert len(list(can.LogReader(str(out / "trace.blf")))) > 2500 * 3


NO_NICE = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs setpriv(1) to drop CAP_SYS_NICE")
def test_real_time_measures_a_machine_refuses_are_reported_or_with_rt_on_a_one_line_error(tmp_path):
    """Without CAP_SYS_NICE SCHED_FIFO is refused: `--rt auto` runs and says so in hil.rt,
    `--rt on` fails before the run in one line and leaves no folder."""
    r = _run(NO_NICE + AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--mode", "realtime",
                              "--rt", "on", "--out", str(tmp_path / "on")])
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "--rt on: SCHED_FIFO refused" in r.stderr
    assert not (tmp_path / "on").exists()
    r = _run(NO_NICE + AMT + ["run", "upshift-2-3", "--bus", f"udp_multicast:{GROUP}", "--mode", "realtime",
                              "--out", str(tmp_path / "auto")])
    assert r.returncode == 0, r.stderr
    rt = json.loads((tmp_path / "auto" / "metrics.json").read_text())["hil"]["rt"]
    for node in ("plant", "tcu"):
        assert rt[node]["sched"] == "SCHED_OTHER"
        assert any(x.startswith("SCHED_FIFO priority") for x in rt[node]["refused"]), rt[node]
