"""`amt-hil node tcu`: the TCU node alone on a bus. Played the PLANT frames of a lock-step trace
over python-can's virtual bus (the node in a thread of this process, the only way to share a
virtual bus), it replies frame for frame as in the run; it stops on SIGTERM, on --idle-exit and
after --max-steps with a summary line and its counts in --log; bad input is one line, exit 2.
The same over SocketCAN with can-utils' canplayer: tests/vcan/test_vcan_replay.py."""
from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading

import can
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.cli.main import main
from hil.runs.replay import compare_frames, read_trace, split_trace
from tests.helpers import shift_scenario_toml

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: TCU node processes

AMT = [sys.executable, "-m", "hil.cli"]
SHORT = shift_scenario_toml("short-upshift", 0.4, description="upshift 2->3 requested at 0.1 s, cut at 0.4 s")
N_TICKS = 400
REPLY_TIMEOUT_S = 10.0


def _short_run(d, *extra):
    (d / "short.toml").write_text(SHORT)
    assert main(["run", str(d / "short.toml"), "--out", str(d / "run"), "--trace", str(d / "run" / "trace.log"),
                 *extra]) == 0
    return d / "run" / "trace.log"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    return _short_run(tmp_path_factory.mktemp("node"))


class _Stdout(io.StringIO):
    """sys.stdout for the node's thread: tells when the node printed its ready line."""

    def __init__(self):
        super().__init__()
        self.ready = threading.Event()

    def write(self, s):
        n = super().write(s)
        if "amt-hil node tcu: ready on " in self.getvalue():
            self.ready.set()
        return n


def _play(trace, log, *extra):
    """Play the PLANT frames of `trace` to `amt-hil node tcu` (in a thread, on a private
    virtual bus) as the plant does in lock step; (what the TCU frames compare like, its stdout)."""
    matrix = load_dbc(DEFAULT_DBC)
    split = split_trace(matrix, read_trace(trace))
    trigger = matrix.messages["PLANT_Actuation"].frame_id
    cmd_id = matrix.messages["TCU_Command"].frame_id
    names = {m.frame_id: m.name for m in matrix.messages.values()}
    channel = f"node-test-{os.getpid()}-{len(extra)}"
    # no --scenario: the TCU's defaults (those of the run) and the gear of the first PLANT_Actuation
    argv = ["node", "tcu", "--bus", f"virtual:{channel}", "--max-steps", str(N_TICKS), "--log", str(log), *extra]
    result = {}
    out = _Stdout()
    with contextlib.redirect_stdout(out), can.Bus(interface="virtual", channel=channel, receive_own_messages=False) as bus:
        node = threading.Thread(target=lambda: result.setdefault("rc", main(argv)), daemon=True)
        node.start()
        assert out.ready.wait(120), "the node did not get ready"
        got = {"TCU_Command": [], "TCU_Status": []}
        for msg in split.plant:  # as the plant does in lock-step: a tick's frames, then wait for the reply
            bus.send(msg)
            if msg.arbitration_id != trigger:
                continue
            while True:
                reply = bus.recv(REPLY_TIMEOUT_S)
                assert reply is not None, f"no reply to the tick at {msg.timestamp:.3f} s"
                reply.timestamp = msg.timestamp
                got[names[reply.arbitration_id]].append(reply)
                if reply.arbitration_id == cmd_id:
                    break
        node.join(30)
        assert not node.is_alive()
    assert result["rc"] == 0
    return compare_frames(matrix, split.tcu, got), out


def test_a_node_played_the_plant_frames_of_a_trace_replies_as_in_the_run(short_run, tmp_path):
    log = tmp_path / "node.json"
    cmp, out = _play(short_run, log)
    assert cmp["mismatches"] == 0 and cmp["first_divergence"] is None
    assert cmp["frames"]["TCU_Command"]["identical_bytes"] == N_TICKS
    assert cmp["frames"]["TCU_Status"]["identical_bytes"] == N_TICKS // 10
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].startswith(f"amt-hil node tcu: {N_TICKS} steps (max steps reached)")
    assert "received PLANT_Speeds 400, PLANT_Actuation 400, DRIVER 40" in lines[1]
    assert "sent TCU_Command 400, TCU_Status 40; E2E errors 0" in lines[1]
    s = json.loads(log.read_text())
    assert (s["steps"], s["stopped_by"], s["e2e_errors"], s["total_lost"], s["total_timeouts"]) == (400, "max steps reached", 0, 0, 0)
    assert s["scenario"] == {"used": "defaults", "name": "defaults", "file": None, "initial_gear": 2}
    assert s["frames"]["TCU_Command"]["sent"] == 400 and s["frames"]["PLANT_Actuation"]["ok"] == 400
    assert s["steps_with_invalid_inputs"] == 0 and s["unknown_frames"] == 0
    assert s["tcu_variant"] == "float64" and "tcu_overflows" not in s


def test_a_fixed_point_node_replies_to_a_fixed_point_run_byte_for_byte(tmp_path):
    """The fixed-point TCU reset by the node to the first frame's gear (its records converted
    from the float64 defaults) is the run's, frame for frame."""
    trace = _short_run(tmp_path, "--tcu", "fixed")
    cmp, _ = _play(trace, tmp_path / "node.json", "--tcu", "fixed")
    assert cmp["mismatches"] == 0 and cmp["frames"]["TCU_Command"]["identical_bytes"] == N_TICKS
    s = json.loads((tmp_path / "node.json").read_text())
    assert s["tcu_variant"] == "fixed" and s["tcu_overflows"] == {"total": 0, "by_signal": {}}


def test_the_node_stops_on_sigterm_with_its_summary(tmp_path):
    log = tmp_path / "node.json"
    p = subprocess.Popen(AMT + ["node", "tcu", "--bus", "virtual", "--log", str(log)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        ready = p.stdout.readline()
        assert ready.startswith("amt-hil node tcu: ready on virtual"), ready + p.stderr.read()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    assert out.startswith("amt-hil node tcu: 0 steps (stopped by SIGTERM)"), out
    assert json.loads(log.read_text())["stopped_by"] == "stopped by SIGTERM"


def test_the_node_stops_after_idle_exit_seconds_without_a_frame(tmp_path):
    log = tmp_path / "node.json"
    r = subprocess.run(AMT + ["node", "tcu", "--bus", "virtual", "--idle-exit", "0.3", "--log", str(log)],
                       check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 2 and "0.3 s idle" in lines[0]
    assert lines[1].startswith("amt-hil node tcu: 0 steps (no frame for 0.3 s)")
    s = json.loads(log.read_text())
    assert s["steps"] == 0 and 0.3 <= s["wall_s"] < 10.0 and s["frames"]["TCU_Command"]["sent"] == 0


@pytest.mark.parametrize("args, fragment", [
    (["node", "plant", "--bus", "virtual"], "invalid choice: 'plant'"),
    (["node", "tcu"], "required: --bus"),
    (["node", "tcu", "--bus", "virtual", "--max-steps", "0"], "--max-steps: 0: allowed 1 or more steps"),
    (["node", "tcu", "--bus", "virtual", "--idle-exit", "-1"], "--idle-exit: -1: allowed a finite number of seconds > 0"),
    (["node", "tcu", "--bus", "virtual", "--log", "/no/such/folder/n.json"], "--log /no/such/folder/n.json: folder"),
    (["node", "tcu", "--bus", "socketcan:vcan9"], "no network interface 'vcan9'"),
    (["node", "tcu", "--bus", "virtual", "--scenario", "no-such.toml"], "no-such.toml: no such file"),
])
def test_bad_node_input_is_one_line_and_exit_2(capsys, args, fragment):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("amt-hil: error: ") and fragment in err, err
