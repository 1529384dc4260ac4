"""A candump .log of a lock-step run, filtered to its PLANT frames, replays over SocketCAN vcan0
with can-utils' `canplayer` into a running TCU node (`amt-hil node tcu --bus socketcan:vcan0`),
and the TCU frames `candump -L vcan0` sees are the run's, frame for frame (compared with
hil.runs.replay.compare_frames: zero mismatches). Runs natively where vcan0 exists, otherwise
inside the VM (tests/vcan/test_vcan_vm.py, docs/vcan.md).

Kept short for the VM (everything ~20x slower, a new interpreter with numba a minute or more):
the run is 0.3 s made in this process over the virtual bus, and the node runs the command's
own `main` in a thread of this process rather than in a third interpreter.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import subprocess
import threading

import can
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from tests.helpers import shift_scenario_toml
from tests.vcan.test_vcan_smoke import candump_log, socketcan

pytestmark = pytest.mark.vcan
VM_WARM = ["hil.nodes.steps:compile_all"]  # compiled on the host before the VM boots (docs/vcan.md)

SCENARIO = shift_scenario_toml("vcan-replay", 0.3, description="upshift 2->3 requested at 0.1 s, cut at 0.3 s: engaged, "
                               "slipping-opening, synchronisation")
N_TICKS = 300
# canplayer keeps the log's time stamps; the node needs no wall-clock pace (lock-step: its time
# is its step count), so the plant log is stretched to one tick per 20 ms, which a TCU step keeps
# up with even inside the emulated VM (~3-6 ms a tick there), with the socket buffer as margin
PLAY_TICK_S = 0.02
READY_TIMEOUT_S = 600.0  # the node's start-up (compiled step from the cache) inside the VM
PLAY_TIMEOUT_S = 300.0


class _Stdout(io.StringIO):
    """sys.stdout while the node's thread runs: tells when it printed its ready line."""

    def __init__(self):
        super().__init__()
        self.ready = threading.Event()

    def write(self, s):
        n = super().write(s)
        if "amt-hil node tcu: ready on " in self.getvalue():
            self.ready.set()
        return n


def _plant_log(trace, path, channel: str, matrix) -> int:
    """Write the PLANT frames of `trace` as a candump -L log for `channel`, tick k at
    k * PLAY_TICK_S (offsets within a tick kept); returns the number of frames."""
    plant_ids = {m.frame_id for m in matrix.sent_by("PLANT")}
    n = 0
    with can.Logger(str(path)) as log:
        assert isinstance(log, can.io.CanutilsLogWriter)
        for msg in can.LogReader(str(trace)):
            if msg.arbitration_id not in plant_ids:
                continue
            k = math.floor(msg.timestamp * 1e3 + 1e-6)  # lock-step stamps: tick k at k ms, plus < 1 ms
            msg.timestamp = k * PLAY_TICK_S + (msg.timestamp - k * 1e-3)
            msg.channel = channel  # canplayer sends each frame on the interface its line names
            log.on_message_received(msg)
            n += 1
    return n


def test_canplayer_plays_a_run_s_plant_frames_into_a_running_tcu_node(tmp_path, vcan_channel):
    from hil.can.bus import parse_bus
    from hil.cli.main import main
    from hil.nodes.runner import run_hil
    from hil.runs.replay import compare_frames, read_trace, split_trace
    from hil.sim.scenario import load_scenario

    for tool in ("canplayer", "candump"):
        assert shutil.which(tool), f"can-utils' {tool} is needed on the vcan path"
    matrix = load_dbc(DEFAULT_DBC)
    scenario = tmp_path / "vcan-replay.toml"
    scenario.write_text(SCENARIO)
    trace, plant_log, capture, node_log = (tmp_path / n for n in ("run.log", "plant.log", "candump.log", "node.json"))
    run_hil(load_scenario(scenario), parse_bus("virtual"), "lockstep", trace=trace)
    n_plant = _plant_log(trace, plant_log, vcan_channel, matrix)
    assert n_plant == N_TICKS * 2 + N_TICKS // 10  # PLANT_Speeds and PLANT_Actuation every tick, DRIVER every 10th
    assert plant_log.read_text().splitlines()[0].startswith(f"(0.000000) {vcan_channel} 0A0#")

    argv = ["node", "tcu", "--bus", f"socketcan:{vcan_channel}", "--scenario", str(scenario),
            "--max-steps", str(N_TICKS), "--log", str(node_log)]
    result = {}
    out = _Stdout()
    with contextlib.redirect_stdout(out), socketcan(vcan_channel) as tx:
        node = threading.Thread(target=lambda: result.setdefault("rc", main(argv)), daemon=True)
        node.start()
        assert out.ready.wait(READY_TIMEOUT_S), "the TCU node did not get ready"
        with candump_log(vcan_channel, capture, tx):  # sentinel frames until candump listens
            play = subprocess.run(["canplayer", "-I", str(plant_log)], check=False, capture_output=True, text=True,
                                  timeout=PLAY_TIMEOUT_S, stdin=subprocess.DEVNULL)
            assert play.returncode == 0, play.stderr
            node.join(PLAY_TIMEOUT_S)  # it stops by itself after its last tick's reply (--max-steps)
            assert not node.is_alive(), "the TCU node did not make its steps"
    assert result.get("rc") == 0, out.getvalue()

    # what candump saw: canplayer's PLANT frames, the node's replies, the sentinels (unknown ids)
    seen = split_trace(matrix, read_trace(capture), str(capture))
    assert len(seen.plant) == n_plant
    run = split_trace(matrix, read_trace(trace), str(trace))
    cmp = compare_frames(matrix, run.tcu, seen.tcu)
    assert cmp["mismatches"] == 0, cmp["first_divergence"]
    assert cmp["frames"]["TCU_Command"]["compared"] == cmp["frames"]["TCU_Command"]["identical_bytes"] == N_TICKS
    assert cmp["frames"]["TCU_Status"]["compared"] == cmp["frames"]["TCU_Status"]["identical_bytes"] == N_TICKS // 10

    s = json.loads(node_log.read_text())
    assert (s["steps"], s["stopped_by"]) == (N_TICKS, "max steps reached")
    assert (s["e2e_errors"], s["total_lost"], s["total_timeouts"], s["steps_with_invalid_inputs"]) == (0, 0, 0, 0)
    assert s["frames"]["PLANT_Actuation"]["ok"] == N_TICKS and s["frames"]["TCU_Command"]["sent"] == N_TICKS
    assert s["bus"] == f"socketcan:{vcan_channel}" and s["scenario"]["name"] == "vcan-replay"
