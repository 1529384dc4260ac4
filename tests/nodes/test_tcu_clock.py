"""The TCU node's own clock: when the plant falls silent the TCU still steps, sees its inputs
go INVALID and time out, and goes safe (hil.nodes.tcu_node.TcuNode.serve / own_tick)."""
import threading
import time

import numpy as np

from blocks.codes import SAFE, TICK_S
from blocks.detectors import BY_NAME
from hil.can.bus import BusSpec, open_bus
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.nodes.plant_node import PlantNode
from hil.nodes.tcu_node import TcuNode
from hil.sim.rig import build_plant_side, build_tcu_side
from hil.sim.scenario import load_scenario

N_ALIVE = 150  # plant ticks before it falls silent


def _bit(name):
    return BY_NAME[name][1]


def _first(log, name, after):
    hits = np.flatnonzero(log["detectors"][after:] & _bit(name))
    return after + int(hits[0]) if hits.size else None


def test_silent_plant_is_detected_by_the_tcus_own_clock_within_the_timeout_plus_one_tick():
    matrix = load_dbc(DEFAULT_DBC)
    scenario = load_scenario("upshift-2-3")
    channel = f"amt-hil-clock-{time.monotonic_ns()}"
    pbus, tbus = open_bus(BusSpec("virtual", channel)), open_bus(BusSpec("virtual", channel))
    try:
        plant = PlantNode(matrix, pbus, build_plant_side(scenario), N_ALIVE)
        tcu = TcuNode(matrix, tbus, build_tcu_side(scenario), 400)
        stop = threading.Event()
        t = threading.Thread(target=tcu.serve, args=(stop.is_set, 0.2, -1, TICK_S))
        t.start()
        try:
            for k in range(N_ALIVE):
                plant.publish(k)
                plant.apply_and_step(k, plant.await_command(k, 1.0))
            deadline = time.monotonic() + 30.0
            while tcu.j < N_ALIVE + 60 and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            stop.set()
            t.join(5.0)
    finally:
        pbus.shutdown()
        tbus.shutdown()
    j_last = tcu.last_frame_step  # the TCU's step on the plant's last frames
    assert tcu.j >= j_last + 55 and tcu.n_own_steps >= 55  # it kept stepping on a quiet bus
    log = tcu.log[: tcu.j]
    timeout_ms = matrix.messages["PLANT_Speeds"].e2e.timeout_ms
    # silence: NONEWDATA every step; the state machine (window 3) is INVALID on the third step,
    # the timeout fires one step after E2ETimeoutTime
    for name in ("PLANT_Speeds", "PLANT_Actuation"):
        assert _first(log, f"{name}.invalid", j_last) == j_last + 3
        assert _first(log, f"{name}.timeout", j_last) == j_last + timeout_ms + 1
    assert log["inputs_valid"][j_last + 3] == 0
    assert (log["phase"][j_last + 30:] == SAFE).all()


def test_all_plant_frames_stopped_on_the_virtual_bus_are_seen_by_the_tcus_own_ticks(tmp_path):
    from blocks.detectors import fired
    from hil.nodes.runner import run_hil
    from tests.nodes.faultcase import faulted

    sc = faulted(tmp_path, """
[[faults]]
target = ["PLANT_Speeds", "PLANT_Actuation", "DRIVER"]
kind = "stop"
t_start = 0.3
""", replace={"duration_s = 2.5": "duration_s = 0.5"})
    r = run_hil(sc, BusSpec("virtual", "amt-hil-clock-stop"), "lockstep")
    det, phase = r.signals["detectors_tcu"], r.signals["phase"]
    n = len(det)
    assert not det[:300].any()
    # from tick 300 no frame: one own step per tick, every one of them the TCU's
    assert r.hil["tcu_own_clock_steps"] == n - 300
    first = {name: int(np.flatnonzero(det & _bit(name))[0]) for name in ("PLANT_Speeds.invalid", "PLANT_Speeds.timeout")}
    assert first == {"PLANT_Speeds.invalid": 299 + 3, "PLANT_Speeds.timeout": 299 + 5 + 1}
    assert set(fired(int(np.bitwise_or.reduce(det)), "tcu")) == {
        f"{m}.{k}" for m in ("PLANT_Speeds", "PLANT_Actuation", "DRIVER") for k in ("invalid", "timeout")}
    assert r.hil["tcu_steps_with_invalid_inputs"] == n - 302
    assert (phase[302 + 12:] == SAFE).all()  # the commands the plant got: SAFE, n_fault_debounce (10) steps on


def test_a_lost_trigger_then_a_lost_speeds_frame_does_not_leave_the_tcu_a_step_behind(tmp_path):
    from hil.nodes.runner import run_hil
    from tests.nodes.faultcase import faulted

    # tick 300 loses its PLANT_Actuation (the TCU's trigger), tick 301 its PLANT_Speeds: without
    # the alive counters the TCU would step once for both ticks and answer late ever after
    sc = faulted(tmp_path, """
[[faults]]
target = "PLANT_Actuation"
kind = "drop"
t_start = 0.3
t_end = 0.301
[[faults]]
target = "PLANT_Speeds"
kind = "drop"
t_start = 0.301
t_end = 0.302
""", replace={"duration_s = 2.5": "duration_s = 0.5"})
    r = run_hil(sc, BusSpec("virtual", "amt-hil-clock-catch-up"), "lockstep")
    assert [x["affected"] for x in r.injected] == [1, 1]
    assert r.hil["late_replies"] == 1  # tick 300's reply comes in tick 301, with 301's
    assert r.hil["frames"]["TCU_Command"]["sent"] == r.hil["ticks"]
