"""The detector table (blocks.detectors) and the per-tick detector words of the nodes' logs."""
import re
from pathlib import Path

import numpy as np
import pytest

from blocks.detectors import BY_NAME, DET_FOREIGN, DETECTORS, PLANT_RX_MESSAGES, TCU_OWN, TCU_RX_MESSAGES, fired
from hil.can.bus import BusSpec
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.nodes.runner import run_hil
from hil.nodes.steps import PLANT_RX, TCU_RX
from hil.sim.scenario import load_scenario
from tests.nodes.faultcase import faulted as _faulted_scenario

VIRTUAL = BusSpec("virtual", "amt-hil-test-det")
DOC = Path(__file__).resolve().parents[2] / "docs" / "hil.md"


def test_every_detector_has_one_bit_of_its_nodes_uint32_word_and_a_unique_name():
    assert len(BY_NAME) == len(DETECTORS)
    for node in ("tcu", "plant"):
        bits = [b for _, nd, b, _ in DETECTORS if nd == node]
        assert len(set(bits)) == len(bits)
        assert all(b > 0 and b & (b - 1) == 0 and b < 2**32 for b in bits)
    # the port order the table assumes is the nodes'
    assert TCU_RX_MESSAGES == TCU_RX and PLANT_RX_MESSAGES == PLANT_RX


def test_docs_list_every_detector_with_its_bit():
    text = DOC.read_text()
    for name, bit, _ in TCU_OWN + (("tcu.foreign", DET_FOREIGN, ""), ("plant.foreign", DET_FOREIGN, "")):
        assert re.search(rf"\| `{re.escape(name)}` \| {bit.bit_length() - 1} \|", text), name
    for kind in ("crc", "counter", "lost", "length", "timeout", "invalid"):
        assert f"| `{kind}` |" in text


FAULTS = """
[[faults]]
target = "PLANT_Speeds"
kind = "crc"
t_start = 0.1
t_end = 0.101
[[faults]]
target = "TCU_Command"
kind = "crc"
t_start = 0.2
t_end = 0.201
[[faults]]
target = "PLANT_Actuation"
kind = "drop"
t_start = 0.3
t_end = 0.341
[[faults]]
target = "PLANT_Speeds"
kind = "dlc"
dlc = 7
t_start = 0.15
t_end = 0.151
"""


@pytest.fixture(scope="module")
def faulted(tmp_path_factory):
    sc = _faulted_scenario(tmp_path_factory.mktemp("det"), FAULTS)
    return run_hil(sc, VIRTUAL, "lockstep")


def _first(word_col, node, name):
    bit = BY_NAME[name][1]
    assert BY_NAME[name][0] == node
    hits = np.flatnonzero(word_col & bit)
    return int(hits[0]) if hits.size else None


def test_detector_words_name_each_fault_on_the_tick_it_is_seen(faulted):
    tcu = faulted.signals["detectors_tcu"]
    plant = faulted.signals["detectors_plant"]
    assert _first(tcu, "tcu", "PLANT_Speeds.crc") == 100
    assert _first(tcu, "tcu", "PLANT_Speeds.length") == 150
    assert _first(plant, "plant", "TCU_Command.crc") == 200
    # the last good PLANT_Actuation is tick 299; it times out once 5 ms older (E2ETimeoutTime)
    timeout_ms = load_dbc(DEFAULT_DBC).messages["PLANT_Actuation"].e2e.timeout_ms
    assert _first(tcu, "tcu", "PLANT_Actuation.timeout") == 299 + timeout_ms + 1
    assert _first(tcu, "tcu", "PLANT_Actuation.counter") == 341  # the counter jumped over the gap
    # its E2E state machine (window 3) goes INVALID on the third tick without a frame
    assert _first(tcu, "tcu", "PLANT_Actuation.invalid") == 302
    # the good frame after the bad one sees one frame missing
    assert _first(tcu, "tcu", "PLANT_Speeds.lost") == 101
    # nothing else fired: no false alarm outside the faults
    names = set()
    for w in np.unique(tcu):
        names |= set(fired(int(w), "tcu"))
    assert names <= {"PLANT_Speeds.crc", "PLANT_Speeds.length", "PLANT_Speeds.lost", "PLANT_Actuation.timeout",
                     "PLANT_Actuation.counter", "PLANT_Actuation.invalid"}
    assert set(fired(int(np.bitwise_or.reduce(plant)), "plant")) <= {"TCU_Command.crc", "TCU_Command.lost", "TCU_Command.invalid"}


def test_a_clean_hil_run_fires_no_detector():
    r = run_hil(load_scenario("upshift-2-3"), VIRTUAL, "lockstep")
    assert not r.signals["detectors_tcu"].any() and not r.signals["detectors_plant"].any()


def test_tcu_status_decoded_by_cantools_from_a_faulted_run(tmp_path):
    import can
    import cantools

    from hil.can.e2e import FAULT_COUNTER, FAULT_CRC, FAULT_FLAG_BITS, FAULT_SAFE_MODE, FAULT_TIMEOUT, STATUS_REFUSED
    from hil.runs.metrics import compute_metrics

    # a CRC error at 103 (between two 10 ms TCU_Status frames), PLANT_Actuation gone 2000..2100
    # (timeout, SAFE) after the 2->3 shift of upshift-2-3 (locked up at 1.73 s)
    trace = tmp_path / "t.asc"
    sc = _faulted_scenario(tmp_path, """
[[faults]]
target = "PLANT_Speeds"
kind = "crc"
t_start = 0.103
t_end = 0.104
[[faults]]
target = "PLANT_Actuation"
kind = "drop"
t_start = 2.0
t_end = 2.101
""")
    r = run_hil(sc, VIRTUAL, "lockstep", trace=trace)
    db = cantools.database.load_file(str(DEFAULT_DBC))
    status_id = db.get_message_by_name("TCU_Status").frame_id
    rows = [db.decode_message(f.arbitration_id, f.data, decode_choices=False)
            for f in can.LogReader(str(trace)) if f.arbitration_id == status_id]
    assert len(rows) == r.hil["ticks"] // 10
    defined = 0
    for _, bit in FAULT_FLAG_BITS:
        defined |= bit
    for row in rows:
        assert row["FaultFlags"] & ~defined == 0 and row["StatusFlags"] & ~STATUS_REFUSED == 0  # reserved bits 0
    flags = np.array([row["FaultFlags"] for row in rows])
    # the CRC error of step 103 is latched into the frame of step 110 ("seen": it stays set)
    assert not flags[10] & FAULT_CRC and flags[11] & FAULT_CRC and (flags[11:] & FAULT_CRC).all()
    assert not flags[:11].any()
    # the gap: timeout and the counter jump, SAFE after the controller's debounce
    assert (flags[200:212] & FAULT_TIMEOUT).any() and (flags[211:] & FAULT_COUNTER).all()
    assert (flags[203:211] & FAULT_SAFE_MODE).all() and not (flags[:200] & FAULT_SAFE_MODE).any()
    # the gear the TCU believes in, and completed shifts (one 2->3 lock-up)
    m = compute_metrics(r.signals)
    n_done = sum(1 for s in m["shifts"] if s.get("completed", True))
    assert rows[-1]["ShiftCount"] == n_done >= 1
    assert rows[5]["Gear"] == 2 and rows[190]["Gear"] == 3


def test_detection_bounds_follow_the_dbc_and_the_tcu_parameters():
    from controller.tcu import make_tcu_params
    from hil.nodes.detect_bounds import detect_bound_ms, safe_bound_ms

    m, p = load_dbc(DEFAULT_DBC), make_tcu_params()
    for name, _, _, _ in DETECTORS:
        assert detect_bound_ms(m, p, name) >= 1
    assert detect_bound_ms(m, p, "PLANT_Speeds.timeout") == 5 + 1
    assert detect_bound_ms(m, p, "PLANT_Speeds.invalid") == 3  # window 3, MinOkStateValid 1
    assert detect_bound_ms(m, p, "PLANT_Speeds.invalid", "error") == 2  # MaxErrorStateValid 1
    assert detect_bound_ms(m, p, "DRIVER.invalid") == 30
    assert detect_bound_ms(m, p, "tcu.ratio") == 50 and detect_bound_ms(m, p, "tcu.lock") == 20
    assert safe_bound_ms(p) == 10
    with pytest.raises(KeyError):
        detect_bound_ms(m, p, "PLANT_Speeds.nothing")
