"""DBC raws to Q raws and back in integers (hil.can.qscale), bit for bit against exact rational
arithmetic on the DBC's decimal factors, for every signal the fixed-point TCU reads or sends,
in the formats its records have; and the refusals."""
from __future__ import annotations

from fractions import Fraction
from math import floor

import numpy as np
import pytest

from controller.fixedrecords import fixed_dtypes
from controller.qtype import qfields_of
from controller.tcu import make_tcu_params
from hil.can.codec import CodecError
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.can.framecodec import frame_table
from hil.can.qscale import q_from_raw, q_scaling, raw_from_q
from hil.nodes.steps import BINDINGS, TCU_RX, TCU_TX, _signal_order

MATRIX = load_dbc()
_, _, U_DT, Y_DT = fixed_dtypes(make_tcu_params())


def nearest_up(x: Fraction) -> int:
    return floor(x + Fraction(1, 2))


def q_signals():
    """(message, signal index, name, fraction bits) of every Q-format field the TCU node binds."""
    out = []
    for names, dt in ((TCU_RX, U_DT), (TCU_TX, Y_DT)):
        q = qfields_of(dt)
        for msg in names:
            for i, field in enumerate(BINDINGS[msg]):
                if field in q:
                    out.append((msg, i, _signal_order(msg)[i], q[field][1]))
    return out


SIGNALS = q_signals()


def test_every_float_signal_of_the_tcu_node_is_scaled():
    assert {s[2] for s in SIGNALS} == {"EngineSpeed", "ClutchSpeed", "WheelSpeed", "BearingPosition",
                                       "EngineTorqueEst", "AccelPedal", "EngineTorqueReq", "BearingPositionReq",
                                       "SyncTorqueReq", "KissPointEst"}


@pytest.mark.parametrize("msg,i,name,f", SIGNALS, ids=[s[2] for s in SIGNALS])
def test_received_raws_become_the_nearest_q_raw_for_every_raw(msg, i, name, f):
    """Every raw the signal's bits hold: round(raw * factor * 2^f), ties up, exactly."""
    tab = frame_table(MATRIX, msg, _signal_order(msg))
    sc = q_scaling(tab, [f if k == i else None for k in range(int(tab["n_sig"]))])
    bits, signed = int(tab["bits"][i]), int(tab["signed"][i])
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    scale = Fraction(repr(float(tab["scale"][i])))
    raws = range(lo, hi + 1)
    got = [q_from_raw(sc, i, r) for r in raws]
    want = [nearest_up(r * scale * 2**f) for r in raws]
    assert got == want


@pytest.mark.parametrize("msg,i,name,f", SIGNALS, ids=[s[2] for s in SIGNALS])
def test_sent_q_raws_become_the_nearest_dbc_raw(msg, i, name, f):
    """Q raws over the whole int32 range (the corners, ties and random): round(q 2^-f / factor),
    ties up, exactly (the encoder then clamps to the signal's range)."""
    tab = frame_table(MATRIX, msg, _signal_order(msg))
    sc = q_scaling(tab, [f if k == i else None for k in range(int(tab["n_sig"]))])
    scale = Fraction(repr(float(tab["scale"][i])))
    rng = np.random.default_rng(11)
    # a tie: q 2^-f / factor = k + 1/2, where the grid allows it
    ties = [nearest_up((k + Fraction(1, 2)) * scale * 2**f) for k in (-3, 0, 7)]
    qs = [-(2**31), 2**31 - 1, -1, 0, 1, *ties, *(int(x) for x in rng.integers(-(2**31), 2**31, 3000))]
    for q in qs:
        assert raw_from_q(sc, i, q) == nearest_up(Fraction(q, 2**f) / scale), q


def test_an_offset_is_scaled_too_and_a_factor_that_cannot_be_is_refused():
    tab = frame_table(MATRIX, "PLANT_Speeds", _signal_order("PLANT_Speeds"))
    tab["offset"][0] = -12.5
    sc = q_scaling(tab, [20, None, None])
    for raw in (0, 1, 999, 65535):
        assert q_from_raw(sc, 0, raw) == nearest_up((raw * Fraction(1, 50) - Fraction(25, 2)) * 2**20)
    for q in (0, 12345678, -(2**31)):
        assert raw_from_q(sc, 0, q) == nearest_up((Fraction(q, 2**20) + Fraction(25, 2)) * 50)
    assert q_from_raw(sc, 1, -7) == -7  # not a Q signal: its raw as is
    tab["offset"][0] = -3e6  # the offset term alone past int64 at this multiplier's shift
    with pytest.raises(CodecError, match="EngineSpeed: factor 0.02, offset -3000000.0 and Q.20: the in conversion does "
                                         "not fit an int64"):
        q_scaling(tab, [20, None, None], _signal_order("PLANT_Speeds"))
    tab["scale"][0] = 0.0
    with pytest.raises(CodecError, match="EngineSpeed: factor 0.0"):
        q_scaling(tab, [20, None, None], _signal_order("PLANT_Speeds"))


def test_a_dbc_that_scales_a_signal_the_tcu_takes_as_an_integer_is_refused_in_one_line(tmp_path):
    from hil.nodes.steps import tcu_node_state
    from hil.sim.rig import build_tcu_side
    from hil.sim.scenario import load_scenario

    text = DEFAULT_DBC.read_text().replace("SG_ GearEngaged : 12|3@1+ (1,0)", "SG_ GearEngaged : 12|3@1+ (2,0)")
    (tmp_path / "scaled.dbc").write_text(text)
    matrix = load_dbc(tmp_path / "scaled.dbc")
    with pytest.raises(CodecError, match=r"scaled.dbc: message PLANT_Actuation: signal GearEngaged: the TCU takes it as "
                                         r"an integer \(gear_meas\); it needs factor 1 and offset 0$"):
        tcu_node_state(matrix, build_tcu_side(load_scenario("upshift-2-3"), variant="fixed"))
