"""The fixed-point TCU behind its CAN node (issue 9: `amt-hil run --tcu fixed`): it reads the
sensor frames' raw integers into its Q-format inputs and writes its Q outputs as the command
frames' raw integers, in integers (hil.nodes.tcuio, hil.can.qscale), and closes the loop over
the bus like the float64 TCU does (hil.formats.backtoback's bounds)."""
from __future__ import annotations

import time
from fractions import Fraction
from math import floor

import cantools
import numpy as np

from controller.qtype import qfields_of
from hil.can.bus import BusSpec, open_bus, parse_bus
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.nodes.plant_node import PlantNode
from hil.nodes.runner import run_hil
from hil.nodes.steps import BINDINGS, TCU_RX, TCU_TX, _signal_order
from hil.nodes.tcu_node import TcuNode
from hil.formats.backtoback import compare
from hil.sim.rig import build_plant_side, build_tcu_side
from hil.sim.scenario import load_scenario

N_TICKS = 1200  # past the upshift's start (t = 0.5 s): every phase's law has run


def nearest_up(x: Fraction) -> int:
    return floor(x + Fraction(1, 2))


def _lock_step(scenario, n):
    """Plant and fixed-point TCU nodes on a private virtual bus, n ticks in lock step; the
    TCU node and the frames the TCU sent last, by message name."""
    matrix = load_dbc(DEFAULT_DBC)
    channel = f"amt-hil-fixed-{time.monotonic_ns()}"
    pbus, tbus, sniff = (open_bus(BusSpec("virtual", channel)) for _ in range(3))
    sent = {}
    try:
        plant = PlantNode(matrix, pbus, build_plant_side(scenario), n)
        plant.lock_step()
        tcu = TcuNode(matrix, tbus, build_tcu_side(scenario, variant="fixed"), n)
        ids = {matrix.messages[m].frame_id: m for m in TCU_TX}
        for k in range(n):
            plant.publish(k)
            tcu.poll(1.0)
            plant.apply_and_step(k, plant.await_command(k, 1.0))
            msg = sniff.recv(0.0)
            while msg is not None:
                if msg.arbitration_id in ids:
                    sent[ids[msg.arbitration_id]] = bytes(msg.data)
                msg = sniff.recv(0.0)
    finally:
        for b in (pbus, tbus, sniff):
            b.shutdown()
    return matrix, tcu, sent


def test_the_fixed_point_node_reads_and_writes_the_dbc_raws_exactly():
    matrix, tcu, sent = _lock_step(load_scenario("upshift-2-3"), N_TICKS)
    assert tcu.j == N_TICKS and tcu.n_invalid_steps == 0
    s = tcu.st[0]
    db = cantools.database.load_file(str(DEFAULT_DBC))
    # inputs: the Q raw of every float input is round(raw * factor * 2^f) of the last frame's raw
    qu = qfields_of(s["tu"].dtype)
    n_checked = 0
    for port, name in enumerate(TCU_RX):
        rx = s["rx"][port]
        for i, (field, sig) in enumerate(zip(BINDINGS[name], _signal_order(name))):
            factor = Fraction(repr(db.get_message_by_name(name).get_signal_by_name(sig).scale))
            if field in qu:
                assert int(s["tu"][field]) == nearest_up(int(rx["raws"][i]) * factor * 2 ** qu[field][1]), field
                n_checked += 1
            elif field in s["tu"].dtype.names:  # PlantFlags has no input field
                assert int(s["tu"][field]) == int(rx["raws"][i]), field
    assert n_checked == 6
    # outputs: the last TCU_Command carries round(q 2^-f / factor) of the TCU's outputs, and
    # cantools decodes it to that raw times the factor
    qy = qfields_of(s["ty"].dtype)
    msg = db.get_message_by_name("TCU_Command")
    raws = msg.decode(sent["TCU_Command"], decode_choices=False, scaling=False)
    for field, sig in zip(BINDINGS["TCU_Command"], _signal_order("TCU_Command")):
        if field in qy:
            factor = Fraction(repr(msg.get_signal_by_name(sig).scale))
            want = nearest_up(Fraction(int(s["ty"][field]), 2 ** qy[field][1]) / factor)
            lo, hi = (round(v / float(factor)) for v in (msg.get_signal_by_name(sig).minimum,
                                                         msg.get_signal_by_name(sig).maximum))
            assert raws[sig] == min(max(want, lo), hi), sig
        else:
            assert raws[sig] == int(s["ty"][field]), sig
    assert s["tx"]["from_raws"].tolist() == [1, 1]
    assert tcu.overflows() == {"total": 0, "by_signal": {}}


def test_the_fixed_point_tcu_closes_the_loop_over_the_bus_like_float64():
    """upshift-2-3 in lock step on the virtual bus: the fixed-point TCU node against the float64
    one on issue 9's bounds (transitions within one tick, duration and energy within 1 %,
    lock-up slip acceleration within 1 rad/s^2, jerk within 2 %), with no overflow."""
    sc = load_scenario("upshift-2-3")
    ref = run_hil(sc, parse_bus("virtual"), "lockstep")
    fx = run_hil(sc, parse_bus("virtual"), "lockstep", tcu_variant="fixed")
    res = compare(ref.signals, fx.signals)
    print("upshift-2-3 over the virtual bus, fixed point against float64:", res)
    assert res["broken"] == [] and res["n_shifts"] == 1
    assert fx.tcu_overflows == {"total": 0, "by_signal": {}} and ref.tcu_overflows is None
    assert not np.array_equal(ref.signals["T_e_ref"], fx.signals["T_e_ref"])  # it is another TCU
