"""The faults report of metrics.json: real runs on the virtual bus (injected, detected, how fast,
outcome, no false alarm without faults) and the hazard and outcome rules on made-up signals."""
import numpy as np
import pytest

from blocks.codes import TICK_S
from hil.can.bus import BusSpec
from hil.can.dbc import load_dbc
from hil.can.framecodec import RATE_BURST
from hil.nodes.runner import run_hil
from hil.runs.faultreport import OUTCOMES, bound_s, fault_report, format_fault_table, hazards
from hil.sim.rig import build_tcu_side
from hil.sim.scenario import load_scenario
from hil.sim.signals import SIGNALS_DTYPE
from tests.nodes.faultcase import fault_toml, faulted

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: fault runs judged by the report

VIRTUAL = BusSpec("virtual", "amt-hil-report")
MATRIX = load_dbc()
SHORT = {"duration_s = 2.5": "duration_s = 1.2"}
KEYS = {"target", "kind", "injected", "detected", "t_detect_s", "outcome", "seen", "probability_requested",
        "probability_realised", "detectors", "bound_s", "t_safe_s", "t_recover_s", "false_alarms", "hazards"}


def _run(sc):
    """(the HIL run's result, its faults report) of `sc` on the virtual bus in lock step."""
    r = run_hil(sc, VIRTUAL, "lockstep")
    return r, fault_report(sc, r.signals, r.injected, MATRIX, build_tcu_side(sc).tcu_p)


def _report(sc):
    return _run(sc)[1]


def test_a_run_without_faults_reports_no_false_alarm():
    rep = _report(load_scenario("upshift-2-3"))
    assert rep == {"faults": [], "false_alarms": {"count": 0, "first": []}}


def test_each_entry_in_file_order_with_what_was_injected_and_caught(tmp_path):
    sc = faulted(tmp_path, """
[[faults]]
target = "PLANT_Speeds"
kind = "crc"
t_start = 0.3
t_end = 0.32
[[faults]]
target = "TCU_Command"
kind = "drop"
t_start = 0.6
t_end = 0.7
probability = 0.2
seed = 3
[[faults]]
target = "tcu"
kind = "kill"
t_start = 1.0
""", replace=SHORT)
    rep = _report(sc)
    crc, drop, kill = rep["faults"]
    assert all(KEYS <= set(e) for e in rep["faults"]) and all(e["outcome"] in OUTCOMES for e in rep["faults"])
    assert [e["kind"] for e in rep["faults"]] == ["crc", "drop", "kill"]
    # a corrupted frame is caught by the check of the first one, at the TCU step of its tick
    assert crc["injected"] == crc["seen"] == 20 and crc["detected"] and crc["outcome"] == "detected_safe"
    assert crc["detectors"][0]["name"] == "PLANT_Speeds.crc" and crc["t_detect_s"] <= crc["bound_s"] == 0.002
    assert drop["probability_requested"] == 0.2 and drop["probability_realised"] == drop["injected"] / 100
    assert 0.1 <= drop["probability_realised"] <= 0.3 and drop["detected"]
    assert any(d["name"].startswith("TCU_Command.") for d in drop["detectors"])
    # a dead TCU: the plant sees TCU_Command stop within its timeout plus a tick; no recovery
    timeout_s = MATRIX.messages["TCU_Command"].e2e.timeout_ms * 1e-3
    assert kill["detected"] and kill["t_detect_s"] <= timeout_s + TICK_S == kill["bound_s"]
    assert kill["t_recover_s"] is None and kill["injected"] == 200
    assert rep["false_alarms"]["count"] == 0 and sum(e["false_alarms"] for e in rep["faults"]) == 0
    table = format_fault_table(rep)
    assert "PLANT_Speeds.crc" in table and "detected_safe" in table and len(table.splitlines()) == 5


@pytest.mark.parametrize("flood_id", [0, 16, 0x0A0])
def test_a_babbling_tcu_is_caught_by_the_foreign_frame_detector_on_its_first_tick(tmp_path, flood_id):
    # ids none of the plant's receive ports: the highest priority, an undefined one, and the
    # plant's own PLANT_Speeds (on the virtual bus a node never gets its own frames back, so
    # this one came from someone else)
    sc = faulted(tmp_path, fault_toml("tcu", "flood", 0.3, 0.32, flood_id=flood_id, frames_per_tick=4), replace=SHORT)
    rep = _report(sc)
    (flood,) = rep["faults"]
    assert flood["injected"] == 20 and flood["detected"] and flood["outcome"] == "detected_safe"
    assert [d["name"] for d in flood["detectors"]] == ["plant.foreign"]
    assert flood["t_detect_s"] <= TICK_S and flood["false_alarms"] == 0 and rep["false_alarms"]["count"] == 0


@pytest.mark.parametrize("target, detector, too_fast", [
    ("TCU_Command", "TCU_Command.rate", {"TCU_Command"}), ("DRIVER", "DRIVER.rate", {"DRIVER"}),
    ("PLANT_Speeds", "TCU_Command.rate", {"TCU_Command", "TCU_Status"})])
def test_a_sender_of_valid_frames_faster_than_its_cycle_is_caught_by_the_rate_check(tmp_path, target, detector, too_fast):
    # twice a cycle, each frame valid with its counter one up: E2E sees only OK frames; the
    # lock-step TCU steps on the plant's frames, so a faster PLANT_Speeds makes it send its
    # TCU_Command twice a tick, which the plant's rate check sees
    sc = faulted(tmp_path, fault_toml(target, "fast_cycle", 0.3, 0.36, factor=2), replace=SHORT)
    r, rep = _run(sc)
    (e,) = rep["faults"]
    assert e["detected"] and e["outcome"] == "detected_safe", e
    first = next(d for d in e["detectors"] if d["name"] == detector)
    assert first["after_s"] <= e["bound_s"] == pytest.approx(RATE_BURST * MATRIX.messages[target].cycle_ms * 1e-3 + TICK_S)
    assert e["false_alarms"] == 0 and rep["false_alarms"]["count"] == 0
    assert {name for name, v in r.hil["frames"].items() if v["too_fast"] > 0} == too_fast


def test_no_frame_is_too_fast_in_a_fault_free_run():
    r = run_hil(load_scenario("upshift-2-3"), VIRTUAL, "lockstep")
    assert {name: v["too_fast"] for name, v in r.hil["frames"].items()} == dict.fromkeys(r.hil["frames"], 0)


def test_a_fault_that_never_acts_is_undetected_and_harmless(tmp_path):
    sc = faulted(tmp_path, '[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 0.3\nprobability = 0.0\n',
                 replace=SHORT)
    (e,) = _report(sc)["faults"]
    assert (e["injected"], e["detected"], e["t_detect_s"], e["outcome"]) == (0, False, None, "undetected_harmless")
    assert e["seen"] == 900 and e["probability_realised"] == 0.0


def _sig(n=3000, gear=2):
    s = np.zeros(n, SIGNALS_DTYPE)
    s["t"] = np.arange(n) * TICK_S
    s["gear"] = gear
    s["locked"] = 1
    s["w_e"] = 300.0
    s["T_c"] = 50.0
    s["pedal"] = 0.5
    s["gear_request"] = gear
    s["target_gear"] = gear
    return s


TCU_P = build_tcu_side(load_scenario("upshift-2-3")).tcu_p


def test_hazards_wrong_gear_stalling_engine_and_lost_drive():
    s = _sig()
    assert hazards(s, 100, TCU_P) == []
    # an aborted shift back into the old gear is no hazard; a lock-up in 4th on a request for 3rd is
    s["gear_request"][1000:] = 3
    s["locked"][1000:1100] = 0
    assert hazards(s, 100, TCU_P) == []
    s["gear"][1100:] = 4
    (h,) = hazards(s, 100, TCU_P)
    assert h["kind"] == "wrong_gear" and h["gear"] == 4 and h["gear_before"] == 2 and h["t_s"] == pytest.approx(1.1)
    s = _sig()
    s["w_e"][2000] = float(TCU_P["w_e_min_rad_s"]) - 1.0
    assert [h["kind"] for h in hazards(s, 100, TCU_P)] == ["engine_below_w_e_min"]
    assert hazards(s, 2001, TCU_P) == []  # before the fault: not the fault's
    s = _sig(6000)
    s["gear"][500:] = 0  # neutral from 0.5 s with the driver asking for 2nd and pressing the pedal
    bound = sum(float(TCU_P[k]) for k in ("t_open_max_s", "t_pull_max_s", "t_sync_max_s", "t_gts_max_s", "t_sc_max_s"))
    (h,) = hazards(s, 100, TCU_P)
    assert h["kind"] == "lost_drive" and h["duration_s"] == pytest.approx(5.5) and h["bound_s"] == pytest.approx(bound)
    s["tcu_status"][:] = 1 << 6  # the same with the TCU in SAFE: still a car without drive
    assert [h["kind"] for h in hazards(s, 100, TCU_P)] == ["lost_drive"]
    s["gear_request"][:] = 0  # the driver asked for neutral
    assert hazards(s, 100, TCU_P) == []


def test_bounds_follow_period_timeout_and_kind(tmp_path):
    sc = faulted(tmp_path, """
[[faults]]
target = "PLANT_Speeds"
kind = "counter_freeze"
t_start = 0.3
[[faults]]
target = ["DRIVER", "PLANT_Speeds"]
kind = "stop"
t_start = 0.3
[[faults]]
target = "w_c"
kind = "stuck"
t_start = 0.3
""", replace=SHORT)
    freeze, stop, stuck = (bound_s(f, MATRIX, TCU_P) for f in sc.faults)
    assert freeze == pytest.approx(0.003)  # the second frozen frame, checked on its tick
    assert stop == pytest.approx(0.005 + 0.001 + 0.001)  # the 1 ms message's timeout, a period, a tick
    assert stuck == pytest.approx(int(TCU_P["n_ratio_debounce"]) * TICK_S + 0.002)
