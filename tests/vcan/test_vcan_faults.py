"""[[faults]] over SocketCAN vcan0, the nodes in two processes (natively where vcan0 exists,
otherwise inside the VM, tests/vcan/test_vcan_vm.py): frame, signal-free sensor, flood and
kill faults from each node's own process, in lock step (the same ticks as on the virtual bus),
and the report. One run: every interpreter start costs minutes under emulation."""
import can
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from tests.helpers import shift_scenario_toml

pytestmark = pytest.mark.vcan
VM_WARM = ["hil.nodes.steps:compile_all"]  # compiled on the host before the VM boots (docs/vcan.md)

SCENARIO = shift_scenario_toml("vcan-faults", 1.0, shift_at_s=0.5) + """[[faults]]
target = "PLANT_Speeds"
kind = "crc"
t_start = 0.2
t_end = 0.21
[[faults]]
target = "TCU_Command"
kind = "bitflip"
t_start = 0.3
count = 2
bits = 2
[[faults]]
target = "w_c"
kind = "stuck"
t_start = 0.4
t_end = 0.45
[[faults]]
target = "tcu"
kind = "flood"
t_start = 0.5
t_end = 0.505
flood_id = 16
[[faults]]
target = "tcu"
kind = "kill"
t_start = 0.8
"""


@pytest.fixture(scope="module")
def faulted_run(tmp_path_factory):
    from hil.can.bus import parse_bus
    from hil.nodes.runner import run_hil
    from hil.runs.faultreport import fault_report
    from hil.sim.rig import build_tcu_side
    from hil.sim.scenario import load_scenario

    d = tmp_path_factory.mktemp("vcan-faults")
    (d / "s.toml").write_text(SCENARIO)
    sc = load_scenario(d / "s.toml")
    r = run_hil(sc, parse_bus("socketcan:vcan0"), "lockstep", trace=d / "t.asc")
    rep = fault_report(sc, r.signals, r.injected, load_dbc(DEFAULT_DBC), build_tcu_side(sc).tcu_p)
    return r, rep, list(can.LogReader(str(d / "t.asc")))


def test_each_fault_acted_from_its_node_s_process_and_was_reported(faulted_run):
    r, rep, frames = faulted_run
    assert r.hil["processes"] == 2
    crc, flip, stuck, flood, kill = rep["faults"]
    assert (crc["injected"], flip["injected"], stuck["injected"], flood["injected"]) == (10, 2, 50, 5)
    assert "PLANT_Speeds.crc" in [d["name"] for d in crc["detectors"]]
    assert "TCU_Command.crc" in [d["name"] for d in flip["detectors"]]
    assert sum(f.arbitration_id == 16 for f in frames) == 5 * 4
    # the TCU killed itself at its 800th step: the plant saw TCU_Command stop within its timeout plus a tick
    assert kill["detected"] and kill["t_detect_s"] <= kill["bound_s"] and kill["injected"] == 200
    assert sum(f.arbitration_id == 0x0B0 for f in frames) == 800
    assert all(e["outcome"] != "undetected_hazard" for e in rep["faults"])


def test_the_trace_is_complete_after_the_kill(faulted_run):
    r, _, frames = faulted_run
    assert len(frames) == r.hil["trace_frames"] and r.hil["trace_frames_missing"] == 0
    assert sum(f.arbitration_id == 0x0A0 for f in frames) == 1000  # the plant ran on to the end
