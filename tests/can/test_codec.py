"""Generated codecs: byte-for-byte and value-for-value equal to cantools for every message."""
import math

import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.can.codec import CodecError, FrameLengthError, MessageCodec
from hil.can.dbc import load_dbc
from hil.can.e2e import E2E_SIGNALS, E2EReceiver, E2ESender
from hil.can.framecodec import (
    RATE_BURST,
    decode_values,
    encode_values,
    frame_table,
    message_table,
    rx_check,
    rx_counts,
    rx_rate,
    rx_state,
    signal_names,
    tx_counts,
    tx_frame,
    tx_state,
)

MATRIX = load_dbc()
# twice the profile's default: 200 examples in `make test`, 20 in `make test-fast` (tests/conftest.py)
EXAMPLES = 2 * settings.default.max_examples
NAMES = sorted(MATRIX.messages)
CODECS = {name: MATRIX.codec(name) for name in NAMES}


def physical(layout):
    """Values anywhere in the range (rounding) and exactly on the raw grid, incl. half steps."""
    lo, hi = layout.minimum, layout.maximum
    raw_lo = math.ceil(round((lo - layout.offset) / layout.scale, 6))
    raw_hi = math.floor(round((hi - layout.offset) / layout.scale, 6))
    grid = st.integers(raw_lo, raw_hi).map(lambda r: r * layout.scale + layout.offset)
    half = st.integers(raw_lo, raw_hi - 1).map(lambda r: (r + 0.5) * layout.scale + layout.offset)
    return st.one_of(st.floats(lo, hi, allow_nan=False), grid, half)


def cantools_frame(message, values: dict) -> bytes:
    return message.encode({**values, "Crc": 0, "AliveCounter": 0}, strict=True)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(data=st.data())
def test_encode_equals_cantools_encode_for_random_values(name, data):
    codec = CODECS[name]
    values = tuple(data.draw(physical(s), label=s.name) for s in codec.layouts)
    as_dict = dict(zip(codec.names, values))
    expected = cantools_frame(codec.message, as_dict)
    assert bytes(codec.encode(values)) == expected
    assert bytes(codec.encode(as_dict)) == expected
    assert bytes(codec.encode(np.array(values, dtype=np.float64))) == expected
    assert sum(codec.n_clamped) == 0 and sum(codec.n_nonfinite) == 0


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(frame=st.binary(min_size=8, max_size=8))
def test_decode_equals_cantools_decode_for_random_frames(name, frame):
    codec = CODECS[name]
    ref = codec.message.decode(frame, decode_choices=False)
    for k in E2E_SIGNALS:
        del ref[k]
    assert codec.decode_dict(frame) == ref
    assert list(codec.decode(frame)) == [ref[n] for n in codec.names]


@pytest.mark.parametrize("name", NAMES)
def test_codec_covers_every_non_e2e_signal_in_dbc_order(name):
    msg = MATRIX.messages[name].message
    assert CODECS[name].names == tuple(s.name for s in msg.signals if s.name not in E2E_SIGNALS)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(data=st.data())
def test_out_of_range_values_are_clamped_like_encoding_the_range_limit(name, data):
    codec = MessageCodec(MATRIX.messages[name].message)
    values, clamped, expected_clamps = [], {}, 0
    for s in codec.layouts:
        choice = data.draw(st.sampled_from(["low", "high", "inside"]), label=s.name)
        span = s.maximum - s.minimum
        if choice == "low":
            v, c = s.minimum - data.draw(st.floats(1e-3, 1e6)) * span, s.minimum
        elif choice == "high":
            v, c = s.maximum + data.draw(st.floats(1e-3, 1e6)) * span, s.maximum
        else:
            v = c = data.draw(st.floats(s.minimum, s.maximum))
        if choice != "inside" and round((v - s.offset) / s.scale) in s.choices:
            c = v  # raw value in the value table: cantools accepts it, so do we
        else:
            expected_clamps += choice != "inside"
        values.append(v)
        clamped[s.name] = c
    assert bytes(codec.encode(values)) == cantools_frame(codec.message, clamped)
    assert sum(codec.n_clamped) == expected_clamps


def test_infinities_clamp_and_nan_encodes_nearest_zero_and_is_counted():
    codec = MessageCodec(MATRIX.messages["TCU_Command"].message)
    values = {"GearCmd": 2, "EngineTorqueReq": math.inf, "BearingPositionReq": -math.inf,
              "SyncTorqueReq": math.nan, "Phase": 4}  # fmt: skip
    frame = codec.encode(values)
    expected = {"GearCmd": 2, "EngineTorqueReq": 250.0, "BearingPositionReq": 0.0, "SyncTorqueReq": 0.0, "Phase": 4}
    assert bytes(frame) == cantools_frame(codec.message, expected)
    assert codec.counts() == {"EngineTorqueReq.clamped": 1, "BearingPositionReq.clamped": 1, "SyncTorqueReq.nonfinite": 1}
    codec.reset_counts()
    assert codec.counts() == {}


def test_known_scalings_on_the_wire():
    # hand-packed: EngineSpeed 100 rad/s = raw 5000 = 0x1388 at bytes 2-3, little endian;
    # ClutchSpeed -1 rad/s = raw -50 = 0xFFCE; WheelSpeed 25.63 rad/s = raw 2563 = 0x0A03
    codec = CODECS["PLANT_Speeds"]
    assert bytes(codec.encode((100.0, -1.0, 25.63))) == bytes.fromhex("0000 8813 ceff 030a")
    assert codec.decode(bytes.fromhex("ffff 8813 ceff 030a")) == (100.0, -1.0, 25.63)


@pytest.mark.parametrize("n_bytes", [0, 7, 9])
def test_frame_of_wrong_length_is_rejected(n_bytes):
    with pytest.raises(FrameLengthError, match=rf"TCU_Command: frame of {n_bytes} bytes, expected 8"):
        CODECS["TCU_Command"].decode(bytes(n_bytes))


@pytest.mark.parametrize(
    "values, reason",
    [
        ({"EngineSpeed": 1.0, "ClutchSpeed": 1.0}, r"missing signals \['WheelSpeed'\]"),
        ({"EngineSpeed": 1.0, "ClutchSpeed": 1.0, "WheelSpeed": 1.0, "Crc": 3}, r"unknown signals \['Crc'\]"),
        ({"EngineSpeed": 1.0, "ClutchSpeed": 1.0, "WheelSped": 1.0}, r"unknown signals \['WheelSped'\], missing signals \['WheelSpeed'\]"),
        ((1.0, 2.0), r"expected 3 values \(EngineSpeed, ClutchSpeed, WheelSpeed\), got 2"),
        ((1.0, "fast", 2.0), r"non-numeric value for signals \['ClutchSpeed'\]"),
        (None, r"values must be a mapping or a sequence, got NoneType"),
    ],
)  # fmt: skip
def test_bad_values_fail_with_a_reason_naming_message_and_signal(values, reason):
    with pytest.raises(CodecError, match=r"message PLANT_Speeds: " + reason):
        CODECS["PLANT_Speeds"].encode(values)


SYNTHETIC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 291 MIXED: 8 A
 SG_ MotU12 : 7|12@0+ (0.5,-10) [-10|2037.5] "" B
 SG_ MotS9 : 27|9@0- (3,1) [-767|766] "" B
 SG_ IntelS7 : 40|7@1- (1,0) [-64|63] "" B
 SG_ MotGear : 23|3@0+ (1,0) [0|5] "" B
 SG_ IntelBig : 48|16@1+ (0.125,100) [100|8291.875] "" B
BO_ 292 SHORT: 3 A
 SG_ Few : 0|20@1- (0.01,0) [-5000|5000] "" B
VAL_ 291 MotGear 7 "None" 0 "Neutral" ;
"""


@pytest.fixture(scope="module")
def synthetic_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("dbc") / "synthetic.dbc"
    path.write_text(SYNTHETIC)
    return cantools.database.load_file(str(path), strict=True)


@settings(max_examples=EXAMPLES, deadline=None)
@given(frame=st.binary(min_size=8, max_size=8), data=st.data())
def test_big_endian_and_offset_signals_match_cantools(synthetic_db, frame, data):
    msg = synthetic_db.get_message_by_name("MIXED")
    codec = MessageCodec(msg, skip=())
    assert codec.decode_dict(frame) == msg.decode(frame, decode_choices=False)
    values = {s.name: data.draw(physical(s), label=s.name) for s in codec.layouts}
    assert bytes(codec.encode(values)) == msg.encode(values, strict=True)


def test_value_table_codes_outside_the_range_are_not_clamped(synthetic_db):
    msg = synthetic_db.get_message_by_name("MIXED")
    codec = MessageCodec(msg, skip=())
    values = {"MotU12": 0.0, "MotS9": 1.0, "IntelS7": 0, "MotGear": 7, "IntelBig": 100.0}
    assert bytes(codec.encode(values)) == msg.encode(values, strict=True)
    assert codec.decode_dict(codec.encode(values))["MotGear"] == 7
    codec.encode({**values, "MotGear": 6})  # 6 is neither in range nor a code
    assert codec.counts() == {"MotGear.clamped": 1}


@settings(max_examples=EXAMPLES, deadline=None)
@given(frame=st.binary(min_size=3, max_size=3))
def test_frames_shorter_than_eight_bytes(synthetic_db, frame):
    msg = synthetic_db.get_message_by_name("SHORT")
    codec = MessageCodec(msg, skip=())
    assert codec.decode_dict(frame) == msg.decode(frame, decode_choices=False)
    with pytest.raises(FrameLengthError):
        codec.decode(frame + b"\x00")


def test_unsupported_layouts_are_rejected(tmp_path):
    path = tmp_path / "bad.dbc"
    path.write_text(
        'VERSION ""\nNS_ :\nBS_:\nBU_: A B\n'
        'BO_ 1 FLT: 8 A\n SG_ F : 0|32@1- (1,0) [0|0] "" B\n'
        'BO_ 2 MUX: 8 A\n SG_ Sel M : 0|8@1+ (1,0) [0|0] "" B\n SG_ X m1 : 8|8@1+ (1,0) [0|0] "" B\n'
        'BO_ 3 RANGE: 8 A\n SG_ R : 0|8@1+ (0.1,0) [0|30] "" B\n'
        "SIG_VALTYPE_ 1 F : 1;\n"
    )
    db = cantools.database.load_file(str(path), strict=True)
    with pytest.raises(CodecError, match="signal F: float signals are not supported"):
        MessageCodec(db.get_message_by_name("FLT"))
    with pytest.raises(CodecError, match="MUX: containers and multiplexed messages are not supported"):
        MessageCodec(db.get_message_by_name("MUX"))
    with pytest.raises(CodecError, match=r"signal R: maximum 30 needs raw value 300, outside the 8-bit range 0..255"):
        MessageCodec(db.get_message_by_name("RANGE"))


# -- the compiled codec (hil.can.framecodec): the same bytes and values from its tables ---------

TABLES = {name: frame_table(MATRIX, name) for name in NAMES}


def signal_names_of(msg):
    return tuple(s.name for s in msg.signals)


def compiled_encode(tab, values):
    tx = tx_state(tab)
    tx["values"][: len(values)] = values
    encode_values(tab, tx)
    return bytes(tx["data"][: tab["length"]]), tx


def compiled_decode(tab, frame, raws=False):
    data = np.zeros(8, np.uint8)
    data[: len(frame)] = np.frombuffer(frame, np.uint8)
    out, raw = np.zeros(8), np.zeros(8, np.int64)
    decode_values(tab, data, out, raw)
    return tuple(int(r) for r in raw[: tab["n_sig"]]) if raws else tuple(out[: tab["n_sig"]])


def compiled_encode_raws(tab, raws):
    tx = tx_state(tab)
    tx["from_raws"] = 1
    tx["raws"][: len(raws)] = raws
    encode_values(tab, tx)
    return bytes(tx["data"][: tab["length"]]), tx


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(data=st.data())
def test_compiled_encode_equals_cantools_for_random_values(name, data):
    codec = CODECS[name]
    assert signal_names(MATRIX, name) == codec.names
    values = tuple(data.draw(physical(s), label=s.name) for s in codec.layouts)
    frame, tx = compiled_encode(TABLES[name], values)
    assert frame == cantools_frame(codec.message, dict(zip(codec.names, values)))
    assert tx_counts(codec.names, tx) == {}


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(frame=st.binary(min_size=8, max_size=8))
def test_compiled_decode_equals_cantools_for_random_frames(name, frame):
    codec = CODECS[name]
    ref = codec.message.decode(frame, decode_choices=False)
    assert compiled_decode(TABLES[name], frame) == tuple(ref[n] for n in codec.names)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(frame=st.binary(min_size=8, max_size=8))
def test_compiled_decode_gives_the_raw_integers_cantools_gives_unscaled(name, frame):
    """The raws a fixed-point receiver reads (hil.nodes.tcuio): cantools' decode(scaling=False)."""
    codec = CODECS[name]
    ref = codec.message.decode(frame, decode_choices=False, scaling=False)
    assert compiled_decode(TABLES[name], frame, raws=True) == tuple(ref[n] for n in codec.names)


def unscaled_frame(message, raws) -> bytes:
    names = [s.name for s in message.signals if s.name not in E2E_SIGNALS]
    return message.encode({**dict(zip(names, raws)), "Crc": 0, "AliveCounter": 0}, scaling=False, strict=True)


def _raw_range(layout):
    lo, hi = ((v - layout.offset) / layout.scale for v in (layout.minimum, layout.maximum))
    return int(np.rint(lo)), int(np.rint(hi))


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=EXAMPLES, deadline=None)
@given(data=st.data())
def test_compiled_encode_of_raw_integers_equals_cantools_unscaled(name, data):
    """A fixed-point sender's raws, in range: the frame cantools encodes with scaling=False;
    out of range: clamped to the raws the range's clamping gives, and counted."""
    codec = CODECS[name]
    inside = tuple(data.draw(st.integers(*_raw_range(s)), label=s.name) for s in codec.layouts)
    frame, tx = compiled_encode_raws(TABLES[name], inside)
    assert frame == unscaled_frame(codec.message, inside) and tx_counts(codec.names, tx) == {}
    i = data.draw(st.integers(0, len(inside) - 1), label="signal out of range")
    lo, hi = _raw_range(codec.layouts[i])
    wild = list(inside)
    wild[i] = data.draw(st.one_of(st.integers(hi + 1, hi + 10**6), st.integers(lo - 10**6, lo - 1)), label="raw")
    frame, tx = compiled_encode_raws(TABLES[name], wild)
    clamped = list(inside)
    clamped[i] = hi if wild[i] > hi else lo
    assert frame == unscaled_frame(codec.message, clamped)
    assert tx_counts(codec.names, tx) == {f"{codec.names[i]}.clamped": 1}


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_compiled_encode_clamps_and_counts_like_the_generated_codec(name, data):
    codec = MessageCodec(MATRIX.messages[name].message)
    values = []
    for s in codec.layouts:
        span = s.maximum - s.minimum
        values.append(data.draw(st.one_of(
            st.floats(s.minimum, s.maximum), st.floats(s.maximum, s.maximum + 1e6 * span),
            st.floats(s.minimum - 1e6 * span, s.minimum), st.sampled_from([math.nan, math.inf, -math.inf]),
            st.sampled_from(sorted(c * s.scale + s.offset for c in s.choices) or [0.0])), label=s.name))
    frame, tx = compiled_encode(TABLES[name], values)
    assert frame == bytes(codec.encode(values))
    assert tx_counts(codec.names, tx) == codec.counts()


def test_compiled_codec_on_big_endian_offset_short_and_value_table_signals(synthetic_db):
    mixed = synthetic_db.get_message_by_name("MIXED")
    short = synthetic_db.get_message_by_name("SHORT")
    for msg in (mixed, short):
        codec = MessageCodec(msg, skip=())
        assert signal_names_of(msg) == codec.names
        tab = message_table(msg, skip=())
        rng = np.random.default_rng(7)
        for _ in range(300):
            frame = rng.integers(0, 256, msg.length, dtype=np.uint8).tobytes()
            assert compiled_decode(tab, frame) == codec.decode(frame)
            values = [float(rng.uniform(s.minimum, s.maximum)) for s in codec.layouts]
            assert compiled_encode(tab, values)[0] == bytes(codec.encode(values)) == msg.encode(
                dict(zip(codec.names, values)), strict=True)
    codec = MessageCodec(mixed, skip=())
    tab = message_table(mixed, skip=())
    values = {"MotU12": 0.0, "MotS9": 1.0, "IntelS7": 0, "MotGear": 7, "IntelBig": 100.0}
    ordered = [values[n] for n in codec.names]  # MotGear 7: a value-table code outside [0|5], not clamped
    assert compiled_encode(tab, ordered)[0] == bytes(codec.encode(values)) == mixed.encode(values, strict=True)
    frame, tx = compiled_encode(tab, [{**values, "MotGear": 6}[n] for n in codec.names])
    assert tx_counts(codec.names, tx) == {"MotGear.clamped": 1}


@pytest.mark.parametrize("name", NAMES)
def test_compiled_sender_equals_e2e_sender_and_cantools_for_every_counter(name):
    from cantools.autosar.end_to_end import compute_profile2_crc

    codec, tab = CODECS[name], TABLES[name]
    spec = MATRIX.messages[name]
    py_tx = E2ESender(spec.e2e)
    tx = tx_state(tab)
    rng = np.random.default_rng(3)
    for _ in range(40):
        values = [float(rng.uniform(s.minimum, s.maximum)) for s in codec.layouts]
        tx["values"][: len(values)] = values
        tx_frame(tab, tx)
        want = bytes(py_tx.protect(codec.encode(values)))
        assert bytes(tx["data"][:8]) == want
        assert want[0] == compute_profile2_crc(want, spec.e2e.data_id_list[want[1] & 0x0F])
    assert tx["n_sent"] == py_tx.n_sent and tx["counter"] == py_tx.counter


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(ops=st.lists(st.tuples(st.sampled_from(["next", "repeat", "skip1", "skip5", "flip", "short", "long"]),
                              st.integers(0, 63)), min_size=1, max_size=40))
def test_compiled_receiver_classifies_and_counts_like_e2e_receiver(name, ops):
    """A random stream of good, repeated, lost, corrupted and wrong-length frames: the same
    status, decoded values and counts from the compiled receiver as from E2EReceiver + codec."""
    codec, tab = CODECS[name], TABLES[name]
    spec = MATRIX.messages[name]
    sender = E2ESender(spec.e2e)
    py_rx, rx = E2EReceiver(spec.e2e), rx_state()
    frames = [bytes(sender.protect(codec.encode([s.default for s in codec.layouts]))) for _ in range(64)]
    k = 0
    last = None
    for tick, (op, bit) in enumerate(ops):
        if op == "repeat" and last is not None:
            frame = last
        else:
            k += {"skip1": 2, "skip5": 6}.get(op, 1)
            frame = frames[k % 64]
        if op == "flip":
            frame = bytearray(frame)
            frame[bit // 8] ^= 1 << (bit % 8)
        elif op == "short":
            frame = frame[:-1]
        elif op == "long":
            frame = frame + b"\0"
        last = bytes(frame)
        data = np.zeros(8, np.uint8)
        data[: min(8, len(frame))] = np.frombuffer(bytes(frame[:8]), np.uint8)
        got = rx_check(tab, rx, data, len(frame), tick)
        want = py_rx.check(bytes(frame), tick)
        assert got == int(want), (tick, op)
    counts = py_rx.counts()
    assert rx_counts(rx) == {
        "too_fast": int(rx["n_too_fast"]),  # the rate check is not E2E's (test_rate_check_...)
        "received": counts["n_frames"], "ok": counts["n_ok"] + counts["n_initial"] + counts["n_some_lost"],
        "lost": counts["n_lost"], "repeated": counts["n_repeated"], "wrong_sequence": counts["n_wrong_sequence"],
        "crc_errors": counts["n_wrong_crc"], "bad_length": counts["n_bad_length"], "timeouts": counts["n_timeouts"],
        "invalid": int(rx["n_invalid"])}  # the state machine's count: the Python receiver has none
    assert rx["counter"] == py_rx.counter and rx["last_ok_tick"] == py_rx.last_ok_tick


@pytest.mark.parametrize("name", NAMES)
def test_rate_check_passes_the_dbc_cycle_and_a_burst_and_refuses_a_faster_sender(name):
    """rx_rate, a token bucket of RATE_BURST cycles: a sender at its cycle (and one late by a
    few cycles sending its backlog at once) is never too fast; one at twice its cycle is
    refused from its RATE_BURST-th cycle on, one frame in two after that."""
    tab = TABLES[name]
    cyc = int(tab["cycle_ms"])
    rx = rx_state()
    for t in range(0, 200 * cyc, cyc):
        assert rx_rate(tab, rx, t) == 0
    late = 200 * cyc + (RATE_BURST - 1) * cyc  # RATE_BURST - 1 cycles late: the backlog and this cycle's frame
    assert [rx_rate(tab, rx, late) for _ in range(RATE_BURST)] == [0] * RATE_BURST
    assert rx["n_too_fast"] == 0
    rx = rx_state()
    flagged = []
    for t in range(0, 20 * cyc, cyc):
        flagged += [rx_rate(tab, rx, t), rx_rate(tab, rx, t)]
    first = flagged.index(1)
    assert first // 2 == RATE_BURST - 1  # the first refused frame is in the RATE_BURST-th cycle
    assert sum(flagged[first:]) == (len(flagged) - first + 1) // 2 and rx["n_too_fast"] == sum(flagged)


def test_compiled_profile_p01_sender_and_receiver_equal_the_python_ones():
    """P01 (no message of hil/amt.dbc uses it): counter 0..14 written then incremented, the
    J1850 CRC over the DataID and the data; the wrap 14 -> 0 accepted, 15 a wrong sequence."""
    from hil.can.e2e import E2EConfig

    cfg = E2EConfig(message="TCU_Command", profile="P01", length=8, crc_byte=0, counter_bit=8, data_id=0x123,
                    data_id_list=(), max_delta_counter=3, timeout_ms=5)
    codec = CODECS["TCU_Command"]
    tab = message_table(codec.message, cfg)
    py_tx, tx = E2ESender(cfg), tx_state(tab)
    py_rx, rx = E2EReceiver(cfg), rx_state()
    rng = np.random.default_rng(5)
    for tick in range(40):
        values = [float(rng.uniform(s.minimum, s.maximum)) for s in codec.layouts]
        tx["values"][: len(values)] = values
        tx_frame(tab, tx)
        want = bytes(py_tx.protect(codec.encode(values)))
        assert bytes(tx["data"]) == want
        assert rx_check(tab, rx, tx["data"].copy(), 8, tick) == int(py_rx.check(want, tick))
    bad = bytearray(want)
    bad[1] = (bad[1] & 0xF0) | 15
    data = np.frombuffer(bytes(bad), np.uint8).copy()
    assert rx_check(tab, rx, data, 8, 41) == int(py_rx.check(bytes(bad), 41))  # CRC first
