"""Every fault kind of [[faults]] on the virtual bus: what went on the bus (read back from the
trace and checked with cantools and the E2E CRC), what the receivers counted, and seeds."""
import itertools

import can
import cantools
import numpy as np
import pytest

from hil.can.bus import BusSpec
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.can.e2e import p02_crc
from hil.nodes.inject import FaultSetupError
from hil.nodes.runner import run_hil
from tests.nodes.faultcase import faulted

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: HIL runs with faults on the virtual bus

VIRTUAL = BusSpec("virtual", "amt-hil-faults")
SHORT = {"duration_s = 2.5": "duration_s = 0.6"}  # 600 ticks, the shift request at 0.5 s
MATRIX = load_dbc(DEFAULT_DBC)
DB = cantools.database.load_file(str(DEFAULT_DBC))
ID = {n: m.frame_id for n, m in MATRIX.messages.items()}


def _run(tmp_path, faults, name="f"):
    sc = faulted(tmp_path, faults, replace=SHORT, name=name)
    trace = tmp_path / f"{name}.asc"
    r = run_hil(sc, VIRTUAL, "lockstep", trace=trace)
    frames = [m for m in can.LogReader(str(trace))]
    # the virtual bus loses nothing: what the faults withheld or added is accounted for
    assert r.hil["trace_frames"] == len(frames) and r.hil["trace_frames_missing"] == 0
    return r, frames


def _of(frames, name):
    return [bytes(m.data) for m in frames if m.arbitration_id == ID[name]]


def _crc_ok(name, data) -> bool:
    cfg = MATRIX.messages[name].e2e
    return len(data) == cfg.length and data[0] == p02_crc(data, cfg.data_id_list)


def _fault(target, kind, t0=0.2, t1=0.25, **kw):
    lines = [f'target = "{target}"' if isinstance(target, str) else f"target = {target!r}".replace("'", '"'),
             f'kind = "{kind}"', f"t_start = {t0}"] + ([f"t_end = {t1}"] if t1 is not None else [])
    for k, v in kw.items():
        lines.append(f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}".replace("'", '"'))
    return "[[faults]]\n" + "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("clean"), "", "clean")


def test_stop_removes_the_frames_and_the_receiver_times_out(tmp_path, clean):
    r, frames = _run(tmp_path, _fault("PLANT_Speeds", "stop"))
    assert r.injected[0]["affected"] == r.injected[0]["seen"] == 50
    assert len(_of(frames, "PLANT_Speeds")) == len(_of(clean[1], "PLANT_Speeds")) - 50
    f = r.hil["frames"]["PLANT_Speeds"]
    assert f["timeouts"] == 1 and f["received"] == 550
    # the lock-step trace keeps the 1 ms schedule without the frames that start a tick
    t = [m.timestamp for m in frames if m.arbitration_id == ID["PLANT_Actuation"]]
    assert len(t) == 600 and all(k * 1e-3 - 1e-6 <= x < (k + 0.95) * 1e-3 for k, x in enumerate(t))  # .asc: us


def test_drop_by_count_and_by_probability_with_seeds(tmp_path):
    r, _ = _run(tmp_path, _fault("PLANT_Actuation", "drop", count=3), "count")
    assert r.injected[0]["affected"] == 3 and (r.injected[0]["first_tick"], r.injected[0]["last_tick"]) == (200, 202)
    runs = [_run(tmp_path, _fault(["PLANT_Speeds", "PLANT_Actuation"], "drop", t1=0.4, probability=0.3, seed=s), f"p{i}")
            for i, s in enumerate((7, 7, 8))]
    a, b, c = (x[0].injected[0] for x in runs)
    assert a == b and a != c
    assert a["seen"] == 400 and 0.2 < a["affected"] / a["seen"] < 0.4  # 2 messages x 200 ticks
    assert _of(runs[0][1], "PLANT_Speeds") == _of(runs[1][1], "PLANT_Speeds")  # same seed: the same frames on the bus


def test_delay_sends_every_frame_later_and_breaks_the_sequence(tmp_path, clean):
    r, frames = _run(tmp_path, _fault("PLANT_Speeds", "delay", delay_ticks=3, jitter_ticks=2))
    assert len(_of(frames, "PLANT_Speeds")) == len(_of(clean[1], "PLANT_Speeds"))  # none lost, all late
    f = r.hil["frames"]["PLANT_Speeds"]
    assert f["repeated"] + f["wrong_sequence"] + f["lost"] >= 1


def test_cycle_change_sends_one_frame_per_new_cycle_with_a_continuous_counter(tmp_path):
    r, frames = _run(tmp_path, _fault("TCU_Status", "cycle", t0=0.1, t1=0.4, cycle_ms=50))
    st = _of(frames, "TCU_Status")
    assert len(st) == 60 - 30 + 6  # 10 ms frames, 300 ms of them at 50 ms
    counters = [d[1] & 0x0F for d in st[10:16]]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    assert all(_crc_ok("TCU_Status", d) for d in st)
    assert r.injected[0]["affected"] == 24


def test_counter_faults_are_seen_by_the_receiver(tmp_path):
    r, frames = _run(tmp_path, _fault("PLANT_Actuation", "counter_freeze", t1=0.22), "freeze")
    f = r.hil["frames"]["PLANT_Actuation"]
    assert f["repeated"] == 19 and f["wrong_sequence"] == 1  # 20 frames frozen, then 20 mod 16 = 4 > 3 ahead
    assert all(_crc_ok("PLANT_Actuation", d) for d in _of(frames, "PLANT_Actuation"))
    r, _ = _run(tmp_path, _fault("PLANT_Speeds", "counter_jump", jump=6), "jump")
    assert r.hil["frames"]["PLANT_Speeds"]["wrong_sequence"] == 2  # into the jump and back out
    r, frames = _run(tmp_path, _fault("PLANT_Speeds", "counter_random", t1=0.21), "random")
    f = r.hil["frames"]["PLANT_Speeds"]
    assert f["repeated"] + f["wrong_sequence"] + f["lost"] >= 3 and f["crc_errors"] == 0
    r, frames = _run(tmp_path, _fault("PLANT_Speeds", "counter_reset", t1=None), "reset")
    sp = _of(frames, "PLANT_Speeds")
    assert sp[200][1] & 0x0F == 1 and sp[201][1] & 0x0F == 2  # restarted at the first counter value of P02
    assert r.hil["frames"]["PLANT_Speeds"]["wrong_sequence"] == 1 and r.injected[0]["affected"] == 400


def test_corruptions_fail_the_crc_every_time(tmp_path):
    faults = (_fault("PLANT_Speeds", "crc", t1=0.203) + _fault("PLANT_Speeds", "bitflip", 0.3, 0.31, bits=3)
              + _fault("PLANT_Actuation", "masquerade", 0.3, 0.305, as_message="DRIVER")
              + _fault("TCU_Command", "bitflip", 0.4, 0.402, bits=1, seed=3))
    r, frames = _run(tmp_path, faults)
    assert [x["affected"] for x in r.injected] == [3, 10, 5, 2]
    f = r.hil["frames"]
    assert f["PLANT_Speeds"]["crc_errors"] == 13 and f["PLANT_Actuation"]["crc_errors"] == 5
    assert f["TCU_Command"]["crc_errors"] == 2
    sp = _of(frames, "PLANT_Speeds")
    assert sum(not _crc_ok("PLANT_Speeds", d) for d in sp) == 13
    # a masqueraded frame is a good frame of another data ID: its CRC is DRIVER's
    act = _of(frames, "PLANT_Actuation")[300]
    assert act[0] == p02_crc(act, MATRIX.messages["DRIVER"].e2e.data_id_list)


def test_repeat_and_insert_of_an_old_frame(tmp_path):
    r, frames = _run(tmp_path, _fault("PLANT_Speeds", "repeat", count=1, age_ticks=1)
                     + _fault("PLANT_Actuation", "repeat", 0.3, None, count=1, age_ticks=2, insert=True))
    sp, act = _of(frames, "PLANT_Speeds"), _of(frames, "PLANT_Actuation")
    assert sp[200] == sp[199]
    assert len(act) == 601 and act[301] == act[298]  # the old frame went out beside the new one
    f = r.hil["frames"]
    assert f["PLANT_Speeds"]["repeated"] == 1
    assert f["PLANT_Actuation"]["wrong_sequence"] == 1


def test_signal_faults_send_valid_frames_with_the_wrong_value(tmp_path, clean):
    faults = (_fault("PLANT_Speeds.ClutchSpeed", "offset", 0.1, 0.11, value=40.0)
              + _fault("PLANT_Speeds.EngineSpeed", "gain", 0.2, 0.21, value=0.5)
              + _fault("PLANT_Speeds.WheelSpeed", "stuck", 0.3, 0.31, value=12.5)
              + _fault("PLANT_Actuation.BearingPosition", "out_of_range", 0.4, 0.41)
              + _fault("PLANT_Speeds.WheelSpeed", "noise", 0.45, 0.46, sigma=5.0, seed=1))
    r, frames = _run(tmp_path, faults)
    assert [x["affected"] for x in r.injected] == [10] * 5
    msg = DB.get_message_by_name("PLANT_Speeds")
    sp, ref = _of(frames, "PLANT_Speeds"), _of(clean[1], "PLANT_Speeds")
    assert all(_crc_ok("PLANT_Speeds", d) for d in sp) and r.hil["crc_errors"] == 0
    got, want = msg.decode(sp[100]), msg.decode(ref[100])
    assert got["ClutchSpeed"] == pytest.approx(want["ClutchSpeed"] + 40.0, abs=0.011)
    assert got["EngineSpeed"] == want["EngineSpeed"]
    got, want = msg.decode(sp[200]), msg.decode(ref[200])
    assert got["EngineSpeed"] == pytest.approx(0.5 * want["EngineSpeed"], abs=0.011)
    assert {msg.decode(d)["WheelSpeed"] for d in sp[300:310]} == {12.5}
    act = DB.get_message_by_name("PLANT_Actuation")
    assert act.decode(_of(frames, "PLANT_Actuation")[400])["BearingPosition"] == pytest.approx(12.0)
    noisy = np.array([msg.decode(d)["WheelSpeed"] for d in sp[450:460]])
    assert 1.0 < np.std(noisy - [msg.decode(d)["WheelSpeed"] for d in ref[450:460]]) < 15.0


def test_sensor_faults_act_in_the_plant_from_their_first_tick(tmp_path):
    faults = (_fault("w_c", "stuck", 0.1, 0.12) + _fault("w_e", "dropout", 0.2, 0.21)
              + _fault("w_w", "intermittent", 0.3, 0.32, on_ms=3, off_ms=2)
              + _fault("x_c", "offset", 0.4, 0.41, value=1.0))
    r, frames = _run(tmp_path, faults)
    assert [x["affected"] for x in r.injected] == [20, 10, 8, 10]
    msg = DB.get_message_by_name("PLANT_Speeds")
    sp = [msg.decode(d) for d in _of(frames, "PLANT_Speeds")]
    assert len({s["ClutchSpeed"] for s in sp[100:120]}) == 1 and sp[120]["ClutchSpeed"] != sp[119]["ClutchSpeed"]
    assert sp[99]["ClutchSpeed"] != sp[100]["ClutchSpeed"] or sp[98]["ClutchSpeed"] != sp[99]["ClutchSpeed"]
    assert all(s["EngineSpeed"] == 0 for s in sp[200:210]) and sp[210]["EngineSpeed"] > 100
    lost = [s["WheelSpeed"] == 0 for s in sp[300:320]]
    assert lost == ([False] * 3 + [True] * 2) * 4
    act = DB.get_message_by_name("PLANT_Actuation")
    x = [act.decode(d)["BearingPosition"] for d in _of(frames, "PLANT_Actuation")]
    assert x[400] - x[399] == pytest.approx(1.0, abs=0.05)


def test_tcu_pause_kill_and_flood_on_the_virtual_bus(tmp_path, clean):
    r, frames = _run(tmp_path, _fault("tcu", "pause", 0.2, 0.25) + _fault("tcu", "flood", 0.3, 0.31, flood_id=16,
                                                                          frames_per_tick=4), "pause")
    assert r.injected[0]["affected"] == 50 and r.hil["late_replies"] >= 50
    assert r.hil["frames"]["TCU_Command"]["timeouts"] == 1
    assert sum(m.arbitration_id == 16 for m in frames) == 40
    r, frames = _run(tmp_path, _fault("tcu", "kill", 0.3, None), "kill")
    assert r.injected[0]["affected"] == 300 and r.hil["late_replies"] == 300
    assert len(_of(frames, "TCU_Command")) == 300 and len(_of(frames, "PLANT_Speeds")) == 600  # the trace goes on
    # the plant's fallback (TCU_Command not valid: torque requests dropped) from the tick its E2E
    # state machine goes INVALID on: the 3rd without a frame (window 3, MinOkStateValid 1), before
    # its 5 ms timeout; the last command came at tick 299
    window, _, _, min_ok_valid, _, _, _ = MATRIX.messages["TCU_Command"].e2e.sm
    assert r.hil["safe_ticks_plant"] == 300 - (window - min_ok_valid)


def test_plant_node_faults_need_two_processes(tmp_path):
    sc = faulted(tmp_path, _fault("plant", "pause", 0.2, 0.25), replace=SHORT)
    with pytest.raises(FaultSetupError, match=r"faults\[0\]: pause of the plant node needs a bus between two processes"):
        run_hil(sc, VIRTUAL, "lockstep")


def test_a_cycle_that_is_not_a_multiple_of_the_dbc_s_is_refused(tmp_path):
    sc = faulted(tmp_path, _fault("TCU_Status", "cycle", cycle_ms=15), replace=SHORT)
    with pytest.raises(FaultSetupError, match=r"cycle_ms = 15 ms: must be a multiple of TCU_Status's 10 ms cycle"):
        run_hil(sc, VIRTUAL, "lockstep")
