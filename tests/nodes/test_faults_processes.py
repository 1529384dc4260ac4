"""[[faults]] in two-process runs over udp_multicast, inside a private network namespace (as
tests/nodes/test_hil_processes.py): the same faults as on the virtual bus act from each node's
own process, the supervisor pauses (SIGSTOP/SIGCONT) and kills (SIGKILL) nodes, the run goes on
and the trace stays complete. The vcan variant is tests/vcan/test_vcan_faults.py."""
import json

import can

from tests.helpers import shift_scenario_toml
from tests.nodes.faultcase import fault_toml
from tests.nodes.test_hil_processes import AMT, GROUP, _run, pytestmark  # noqa: F401  (root + unshare)

BASE = shift_scenario_toml("two-process-faults", 1.5, shift_at_s=0.5)


_fault = fault_toml


def _go(tmp_path, faults, mode):
    scen, out, trace = tmp_path / "s.toml", tmp_path / "o", tmp_path / "t.asc"
    scen.write_text(BASE + faults)
    r = _run(AMT + ["run", str(scen), "--bus", f"udp_multicast:{GROUP}", "--mode", mode, "--out", str(out),
                    "--trace", str(trace)])
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    frames = list(can.LogReader(str(trace)))
    assert len(frames) == m["hil"]["trace_frames"] and m["hil"]["trace_frames_missing"] == 0
    return m, frames, r.stdout


def test_realtime_frame_sensor_and_node_faults_from_each_process(tmp_path):
    m, frames, stdout = _go(tmp_path, _fault("PLANT_Speeds", "crc", 0.2, 0.22) + _fault("w_c", "stuck", 0.3, 0.35)
                            + _fault("tcu", "flood", 0.4, 0.41, flood_id=16, frames_per_tick=2)
                            + _fault("TCU_Command", "bitflip", 0.45, 0.46, bits=1)
                            + _fault("tcu", "pause", 0.6, 0.7) + _fault("tcu", "kill", 1.0), "realtime")
    crc, stuck, flood, flip, pause, kill = m["faults"]
    assert m["hil"]["processes"] == 2
    assert (crc["injected"], crc["seen"]) == (20, 20) and crc["detected"]
    assert "PLANT_Speeds.crc" in [d["name"] for d in crc["detectors"]]  # real time: jitter may add others
    assert stuck["injected"] == 50
    assert flood["injected"] == sum(1 for f in frames if f.arbitration_id == 16) // 2 > 0
    assert flood["detected"] and "plant.foreign" in [d["name"] for d in flood["detectors"]]
    assert not any(d["name"] == "tcu.foreign" for e in m["faults"] for d in e["detectors"])  # its own frames are not foreign
    assert flip["injected"] >= 5 and flip["detected"] and any(d["name"] == "TCU_Command.crc" for d in flip["detectors"])
    assert pause["injected"] > 0 and pause["detected"] and kill["detected"]
    assert kill["t_recover_s"] is None
    assert all(e["outcome"] != "undetected_hazard" for e in m["faults"])
    assert "false alarms (outside every fault's window)" in stdout


def test_lockstep_kill_of_the_plant_keeps_what_it_made_and_the_trace(tmp_path):
    m, frames, _ = _go(tmp_path, _fault("PLANT_Actuation", "counter_freeze", 0.2, 0.23)
                       + _fault("TCU_Status", "repeat", 0.3, 0.35, age_ticks=10) + _fault("plant", "kill", 0.8), "lockstep")
    freeze, rep, kill = m["faults"]
    assert freeze["injected"] == 30 and freeze["detected"]
    assert any(d["name"] == "PLANT_Actuation.counter" for d in freeze["detectors"])
    assert rep["injected"] == 5 and rep["detected"]  # TCU_Status every 10 ms: 5 frames in the window
    # the plant died at about 0.8 s: its signals end there, the run is reported all the same
    assert 700 <= m["n_ticks"] <= 820 and kill["injected"] > 0
    # every tick it made is in the trace, and perhaps the frames of the one it died in
    assert 0 <= sum(1 for f in frames if f.arbitration_id == 0x0A0) - m["n_ticks"] <= 1
