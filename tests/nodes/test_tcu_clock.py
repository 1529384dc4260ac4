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
