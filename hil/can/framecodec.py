"""The compiled frame codec: tables built from the DBC when it is loaded, and jitted functions
that read them to encode + E2E-protect a frame, or E2E-check + decode one, on payload bytes.

This is what the HIL nodes' one compiled call per tick runs (hil.nodes.steps). Nothing about the
layout is written here: every number in a table comes from the cantools `Message` through
`hil.can.codec.signal_layout` (start bit, length, byte order, signedness, scale, offset,
range, value table) and `hil.can.e2e.e2e_config` (profile, CRC byte, counter position,
DataIDs, MaxDeltaCounter, timeout). Semantics are those of `MessageCodec` (clamping to the
range and its counts, NaN encoded as the in-range value nearest 0, cantools' round half to
even, the value-table exemption) and of `E2ESender` / `E2EReceiver` (tests/can/test_codec.py
and test_e2e.py check them byte for byte against cantools and the Python classes).

- `frame_table(matrix, name, order)`: one message's table (`FRAME_TAB`, a record), its data
  signals in `order` (signal names: the nodes use the interface table's order) then any other
  data signal of the DBC (encoded as its default); `message_table` does it for a cantools
  message and an E2E configuration.
- `tx_state()`, `rx_state()`: the sender's and receiver's state records (`TX_STATE`,
  `RX_STATE`): the values to send or last received, the frame bytes, the alive counter, every
  E2E count.
- jitted: `tx_frame(tab, tx)` encodes `tx["values"]` (or `tx["raws"]`, the raw integers, with
  `tx["from_raws"]` 1) into `tx["data"]` and protects it; `rx_check(tab, rx, data, n, tick_ms)`
  checks a frame of `n` bytes and decodes it if usable, into `rx["values"]` and `rx["raws"]`;
  `rx_poll(tab, rx, tick_ms)` (timeout), `rx_valid`, `rx_fault_flags`.

A bit of a signal lands in the frame byte by byte (a table of (byte, bit, raw bit, count)
chunks per signal), so the same integer code runs jitted and under NUMBA_DISABLE_JIT=1 and no
64-bit frame integer can overflow. Limits (checked when a table is built, one line naming the
message and signal): at most MAX_SIGNALS data signals of at most 62 bits each, frames of at
most 8 bytes, at most MAX_CHOICES value-table entries per signal.
"""
from __future__ import annotations

import math

import numpy as np

from blocks.jit import njit
from hil.can.codec import CodecError, signal_layout
from hil.can.e2e import _H2F, _J1850, E2E_SIGNALS, FAULT_COUNTER, FAULT_CRC, FAULT_LENGTH, FAULT_TIMEOUT, E2EStatus
from hil.can.e2esm import (
    MAX_WINDOW,
    P_ERROR,
    P_OK,
    P_REPEATED,
    P_WRONGSEQUENCE,
    SM_INIT,
    SM_INVALID,
    SM_VALID,
    sm_check,
    sm_no_new_data,
    sm_reset,
)

MAX_SIGNALS = 8
MAX_BYTES = 8
MAX_CHUNKS = 9  # a signal of up to 62 bits touches at most 9 bytes
MAX_CHOICES = 16
P01, P02 = 1, 2
# frames of one message that may come back to back after a quiet spell before the rate check
# (`rx_rate`) calls one too fast: a node late by a few ticks sends its backlog at once (ours)
RATE_BURST = 4

FRAME_TAB = np.dtype([
    ("frame_id", np.int64), ("length", np.int64), ("n_sig", np.int64),
    # E2E: profile (P01/P02), CRC byte, counter byte and shift, modulo, MaxDeltaCounter, timeout
    ("profile", np.int64), ("crc_byte", np.int64), ("ctr_byte", np.int64), ("ctr_shift", np.int64),
    ("modulo", np.int64), ("max_delta", np.int64), ("timeout_ms", np.int64),
    ("reg0", np.int64), ("data_ids", np.int64, (16,)),
    # E2E state machine (hil.can.e2esm): cycle time (paces NONEWDATA), window and thresholds
    ("cycle_ms", np.int64), ("sm_window", np.int64), ("sm_min_ok_init", np.int64), ("sm_max_err_init", np.int64),
    ("sm_min_ok_valid", np.int64), ("sm_max_err_valid", np.int64), ("sm_min_ok_invalid", np.int64),
    ("sm_max_err_invalid", np.int64),
    ("crc_table", np.int64, (256,)),  # CRC-8H2F (P02) or SAE J1850 (P01) register transitions
    # per signal
    ("scale", np.float64, (MAX_SIGNALS,)), ("offset", np.float64, (MAX_SIGNALS,)),
    ("lo", np.float64, (MAX_SIGNALS,)), ("hi", np.float64, (MAX_SIGNALS,)), ("default", np.float64, (MAX_SIGNALS,)),
    # the range in raw integers: what clamping `lo` and `hi` encodes (`tx["raws"]` are clamped to it)
    ("raw_lo", np.int64, (MAX_SIGNALS,)), ("raw_hi", np.int64, (MAX_SIGNALS,)),
    ("bits", np.int64, (MAX_SIGNALS,)), ("signed", np.int64, (MAX_SIGNALS,)), ("identity", np.int64, (MAX_SIGNALS,)),
    ("n_chunks", np.int64, (MAX_SIGNALS,)), ("chunks", np.int64, (MAX_SIGNALS, MAX_CHUNKS, 4)),
    ("n_choices", np.int64, (MAX_SIGNALS,)), ("choices", np.int64, (MAX_SIGNALS, MAX_CHOICES)),
])

TX_STATE = np.dtype([
    ("values", np.float64, (MAX_SIGNALS,)),  # physical values to send, table order
    # or their raw integers, when `from_raws` is 1 (a fixed-point sender: no float on its path)
    ("raws", np.int64, (MAX_SIGNALS,)), ("from_raws", np.int64),
    ("data", np.uint8, (MAX_BYTES,)),        # the last protected frame
    ("counter", np.int64), ("n_sent", np.int64),
    ("n_clamped", np.int64, (MAX_SIGNALS,)), ("n_nonfinite", np.int64, (MAX_SIGNALS,)),
])

RX_STATE = np.dtype([
    ("values", np.float64, (MAX_SIGNALS,)),  # the last usable decoded values, table order
    ("raws", np.int64, (MAX_SIGNALS,)),      # and their raw integers (a fixed-point receiver's)
    ("has_values", np.int64), ("n_fresh", np.int64),  # usable frames since the consumer last looked
    ("status", np.int64), ("counter", np.int64), ("synced", np.int64), ("last_ok_tick", np.int64),
    ("timed_out", np.int64),
    ("n_frames", np.int64), ("n_ok", np.int64), ("n_initial", np.int64), ("n_repeated", np.int64),
    ("n_lost", np.int64), ("n_some_lost", np.int64), ("n_wrong_sequence", np.int64),
    ("n_wrong_crc", np.int64), ("n_bad_length", np.int64), ("n_timeouts", np.int64),
    # E2E state machine: state, status window, its top and counts; last frame / NONEWDATA ticks;
    # entries into INVALID
    ("sm_state", np.int64), ("sm_window", np.int64, (MAX_WINDOW,)), ("sm_top", np.int64),
    ("sm_ok", np.int64), ("sm_err", np.int64), ("last_rx_tick", np.int64), ("last_nd_tick", np.int64),
    ("n_invalid", np.int64),
    # rate policing (`rx_rate`): cycles of credit owed, the tick it was last updated, frames refused
    ("rate_debt_ms", np.int64), ("rate_tick", np.int64), ("n_too_fast", np.int64),
])

ST_OK = int(E2EStatus.OK)
ST_WRONGCRC = int(E2EStatus.WRONGCRC)
ST_INITIAL = int(E2EStatus.INITIAL)
ST_REPEATED = int(E2EStatus.REPEATED)
ST_OKSOMELOST = int(E2EStatus.OKSOMELOST)
ST_WRONGSEQUENCE = int(E2EStatus.WRONGSEQUENCE)
ST_BADLENGTH = int(E2EStatus.BADLENGTH)


def _chunks(layout, length: int) -> list[tuple[int, int, int, int]]:
    """(byte, bit in byte, first raw bit, bit count) of each byte the signal touches."""
    out = []
    for i in range(layout.length):
        pos = layout.shift + i  # in the frame read as one integer (little or big endian)
        byte = (length - 1 - pos // 8) if layout.big_endian else pos // 8
        bit = pos % 8
        if out and out[-1][0] == byte and out[-1][1] + out[-1][3] == bit:
            b, o, r, n = out[-1]
            out[-1] = (b, o, r, n + 1)
        else:
            out.append((byte, bit, i, 1))
    return out


def frame_table(matrix, name: str, order=()) -> np.void:
    """The table of message `name` of the checked `matrix` (hil.can.dbc.CanMatrix)."""
    spec = matrix.messages[name]
    return message_table(spec.message, spec.e2e, order, where=f"{matrix.path}: ")


def message_table(msg, e2e=None, order=(), skip=E2E_SIGNALS, where: str = "") -> np.void:
    """The table of cantools message `msg` with E2E configuration `e2e` (hil.can.e2e.E2EConfig;
    None: no protection, `protect` and the CRC check are not to be used), its data signals
    (all but `skip`) in `order` first."""
    pre = f"{where}message {msg.name}: "
    if msg.is_container or msg.is_multiplexed():
        raise CodecError(f"{pre}containers and multiplexed messages are not supported")
    data = [s for s in msg.signals if s.name not in skip]
    by_name = {s.name: s for s in data}
    missing = [n for n in order if n not in by_name]
    if missing:
        raise CodecError(f"{pre}no signal {missing[0]}")
    signals = [by_name[n] for n in order] + [s for s in data if s.name not in order]
    if len(signals) > MAX_SIGNALS:
        raise CodecError(f"{pre}{len(signals)} data signals: the compiled codec takes at most {MAX_SIGNALS}")
    if msg.length > MAX_BYTES:
        raise CodecError(f"{pre}{msg.length} bytes: the compiled codec takes at most {MAX_BYTES}")
    t = np.zeros(1, FRAME_TAB)[0]
    t["frame_id"] = msg.frame_id
    t["length"] = msg.length
    t["n_sig"] = len(signals)
    if e2e is not None:
        t["profile"] = P02 if e2e.profile == "P02" else P01
        t["crc_byte"] = e2e.crc_byte
        t["ctr_byte"] = e2e.counter_bit // 8
        t["ctr_shift"] = e2e.counter_bit % 8
        t["modulo"] = e2e.counter_modulo
        t["max_delta"] = e2e.max_delta_counter
        t["timeout_ms"] = e2e.timeout_ms
        t["crc_table"][:] = _H2F if e2e.profile == "P02" else _J1850
        t["reg0"] = _J1850[_J1850[e2e.data_id & 0xFF] ^ (e2e.data_id >> 8)]
        if e2e.data_id_list:
            t["data_ids"][:] = e2e.data_id_list
        t["cycle_ms"] = e2e.cycle_ms
        (t["sm_window"], t["sm_min_ok_init"], t["sm_max_err_init"], t["sm_min_ok_valid"], t["sm_max_err_valid"],
         t["sm_min_ok_invalid"], t["sm_max_err_invalid"]) = e2e.sm
    for i, sig in enumerate(signals):
        lay = signal_layout(sig, msg.length, pre)
        if lay.length > 62:
            raise CodecError(f"{pre}signal {sig.name}: {lay.length} bits: the compiled codec takes at most 62")
        if len(lay.choices) > MAX_CHOICES:
            raise CodecError(f"{pre}signal {sig.name}: {len(lay.choices)} value-table entries: at most {MAX_CHOICES}")
        t["scale"][i] = lay.scale
        t["offset"][i] = lay.offset
        t["lo"][i] = lay.minimum
        t["hi"][i] = lay.maximum
        t["default"][i] = lay.default
        t["raw_lo"][i], t["raw_hi"][i] = (int(np.rint((v - lay.offset) / lay.scale)) for v in (lay.minimum, lay.maximum))
        t["bits"][i] = lay.length
        t["signed"][i] = int(lay.signed)
        t["identity"][i] = int(lay.identity)
        ch = _chunks(lay, msg.length)
        t["n_chunks"][i] = len(ch)
        t["chunks"][i, : len(ch)] = ch
        t["n_choices"][i] = len(lay.choices)
        t["choices"][i, : len(lay.choices)] = sorted(int(c) for c in lay.choices)
    return t


def signal_names(matrix, name: str, order=()) -> tuple[str, ...]:
    """The data signals of `name` in the table's order (`frame_table` with the same `order`)."""
    data = [s.name for s in matrix.messages[name].message.signals if s.name not in E2E_SIGNALS]
    return tuple(order) + tuple(n for n in data if n not in order)


def tx_state(tab) -> np.void:
    """A fresh sender state for table `tab`, its values at each signal's default."""
    s = np.zeros(1, TX_STATE)[0]
    s["values"][:] = tab["default"]
    return s


def rx_state() -> np.void:
    s = np.zeros(1, RX_STATE)[0]
    s["status"] = ST_INITIAL
    sm_reset(s)
    return s


def tx_counts(names, tx) -> dict:
    """`MessageCodec.counts()` of a sender state: clamped and NaN counts by signal name."""
    out = {}
    for i, n in enumerate(names):
        if tx["n_clamped"][i]:
            out[f"{n}.clamped"] = int(tx["n_clamped"][i])
        if tx["n_nonfinite"][i]:
            out[f"{n}.nonfinite"] = int(tx["n_nonfinite"][i])
    return out


def rx_counts(rx) -> dict:
    """A receiver's counts as the nodes report them (hil.nodes.ports.port_counts)."""
    return {
        "received": int(rx["n_frames"]), "ok": int(rx["n_ok"] + rx["n_initial"] + rx["n_some_lost"]),
        "lost": int(rx["n_lost"]), "repeated": int(rx["n_repeated"]), "wrong_sequence": int(rx["n_wrong_sequence"]),
        "crc_errors": int(rx["n_wrong_crc"]), "bad_length": int(rx["n_bad_length"]), "timeouts": int(rx["n_timeouts"]),
        "invalid": int(rx["n_invalid"]), "too_fast": int(rx["n_too_fast"]),
    }


# -- compiled ----------------------------------------------------------------------------------

@njit
def _in_choices(tab, i, raw):
    for c in range(tab["n_choices"][i]):
        if tab["choices"][i, c] == raw:
            return True
    return False


@njit
def _raw_of(tab, i, v):
    return int(np.rint((v - tab["offset"][i]) / tab["scale"][i]))


@njit
def encode_values(tab, tx):
    """`tx["values"]` into `tx["data"]` (E2E fields 0), clamping as MessageCodec.encode does;
    `tx["raws"]` instead when `tx["from_raws"]` is 1, clamped to the raws clamping the range
    gives (a value-table entry exempt, as there)."""
    data = tx["data"]
    for b in range(MAX_BYTES):
        data[b] = 0
    for i in range(tab["n_sig"]):
        if tx["from_raws"] == 1:
            _put(tab, data, i, _clamped_raw(tab, tx, i))
            continue
        v = tx["values"][i]
        lo = tab["lo"][i]
        hi = tab["hi"][i]
        if not (lo <= v <= hi):
            if math.isnan(v):
                tx["n_nonfinite"][i] += 1
                v = tab["default"][i]
            elif not (tab["n_choices"][i] > 0 and math.isfinite(v) and _in_choices(tab, i, _raw_of(tab, i, v))):
                tx["n_clamped"][i] += 1
                v = lo if v < lo else hi
        _put(tab, data, i, _raw_of(tab, i, v))


@njit
def _clamped_raw(tab, tx, i):
    r = tx["raws"][i]
    if not (tab["raw_lo"][i] <= r <= tab["raw_hi"][i]) and not (tab["n_choices"][i] > 0 and _in_choices(tab, i, r)):
        tx["n_clamped"][i] += 1
        r = tab["raw_lo"][i] if r < tab["raw_lo"][i] else tab["raw_hi"][i]
    return r


@njit
def _put(tab, data, i, raw):
    """Signal i's raw integer into its bits of `data`."""
    raw &= (1 << tab["bits"][i]) - 1
    for c in range(tab["n_chunks"][i]):
        byte = tab["chunks"][i, c, 0]
        n = tab["chunks"][i, c, 3]
        data[byte] = data[byte] | (((raw >> tab["chunks"][i, c, 2]) & ((1 << n) - 1)) << tab["chunks"][i, c, 1])


@njit
def frame_crc(tab, data):
    """The CRC of frame `data` as it belongs in its CRC byte (hil.can.e2e._E2EFrame._crc)."""
    ct = tab["crc_table"]
    n = tab["length"]
    if tab["profile"] == P02:
        reg = 0xFF
        for i in range(1, n):
            reg = ct[reg ^ data[i]]
        return ct[reg ^ tab["data_ids"][data[1] & 0x0F]] ^ 0xFF
    reg = tab["reg0"]
    skip = tab["crc_byte"]
    for i in range(n):
        if i != skip:
            reg = ct[reg ^ data[i]]
    return reg


@njit
def protect(tab, tx):
    """The next alive counter and the CRC into `tx["data"]` (E2ESender.protect)."""
    tx["n_sent"] += 1
    if tab["profile"] == P02:
        c = (tx["counter"] + 1) & 0x0F
        tx["counter"] = c
    else:
        c = tx["counter"]
        tx["counter"] = c + 1 if c < 14 else 0
    data = tx["data"]
    k = tab["ctr_byte"]
    sh = tab["ctr_shift"]
    data[k] = (data[k] & (~(0x0F << sh) & 0xFF)) | (c << sh)
    data[tab["crc_byte"]] = frame_crc(tab, data)


@njit
def tx_frame(tab, tx):
    """Encode `tx["values"]` and protect the frame: `tx["data"][:length]` is ready to send."""
    encode_values(tab, tx)
    protect(tab, tx)


@njit
def decode_values(tab, data, out, raws):
    """The data signals of frame `data` into `out` (MessageCodec.decode, table order) and
    their raw integers into `raws`."""
    for i in range(tab["n_sig"]):
        raw = 0
        for c in range(tab["n_chunks"][i]):
            n = tab["chunks"][i, c, 3]
            raw |= ((data[tab["chunks"][i, c, 0]] >> tab["chunks"][i, c, 1]) & ((1 << n) - 1)) << tab["chunks"][i, c, 2]
        bits = tab["bits"][i]
        if tab["signed"][i] == 1 and raw >= (1 << (bits - 1)):
            raw -= 1 << bits
        raws[i] = raw
        if tab["identity"][i] == 1:
            out[i] = raw
        else:
            v = raw * tab["scale"][i]
            off = tab["offset"][i]
            if off != 0.0:
                v += off
            out[i] = v


@njit
def _p_status(status):
    """The profile status of a check status (E2E_P02MapStatusToSM, legacy behaviour; our
    BADLENGTH is an ERROR)."""
    if status == ST_OK or status == ST_OKSOMELOST or status == ST_INITIAL:
        return P_OK
    if status == ST_REPEATED:
        return P_REPEATED
    if status == ST_WRONGSEQUENCE:
        return P_WRONGSEQUENCE
    return P_ERROR


@njit
def rx_check(tab, rx, data, n, tick_ms):
    """Classify the frame `data[:n]` received at `tick_ms` (E2EReceiver.check), feed its status
    to the message's E2E state machine and decode it into `rx["values"]` if usable (then
    n_fresh += 1). Returns the E2EStatus value."""
    status = _classify(tab, rx, data, n, tick_ms)
    before = rx["sm_state"]
    rx["last_rx_tick"] = tick_ms
    if sm_check(tab, rx, _p_status(status)) == SM_INVALID and before != SM_INVALID:
        rx["n_invalid"] += 1
    return status


@njit
def rx_rate(tab, rx, tick_ms):
    """Rate policing of a received message (ours; a token bucket, as CAN gateways police a
    message's rate): each frame costs one DBC cycle time of credit and credit comes back with
    time, up to RATE_BURST cycles. A frame that finds no credit came faster than the cycle time
    allows (a babbling sender, or the bus delivering a backlog): counted in n_too_fast, returns
    1. The frame is still checked and used as E2E judges it; this says only that it came too
    soon. Every frame counts, good or bad: bus load is frames."""
    cyc = tab["cycle_ms"]
    if cyc <= 0:
        return 0
    debt = rx["rate_debt_ms"] - (tick_ms - rx["rate_tick"])
    if debt < 0:
        debt = 0
    rx["rate_tick"] = tick_ms
    if debt + cyc > RATE_BURST * cyc:
        rx["rate_debt_ms"] = debt
        rx["n_too_fast"] += 1
        return 1
    rx["rate_debt_ms"] = debt + cyc
    return 0


@njit
def rx_tick(tab, rx, tick_ms):
    """Once a tick, after the tick's frames were checked: NONEWDATA into the state machine if a
    cycle passed without a frame, and the timeout. Returns the state machine's state."""
    before = rx["sm_state"]
    st = sm_no_new_data(tab, rx, tick_ms)
    if st == SM_INVALID and before != SM_INVALID:
        rx["n_invalid"] += 1
    rx_poll(tab, rx, tick_ms)
    return st


@njit
def _classify(tab, rx, data, n, tick_ms):
    rx["n_frames"] += 1
    if n != tab["length"]:
        rx["n_bad_length"] += 1
        rx["status"] = ST_BADLENGTH
        return ST_BADLENGTH
    if frame_crc(tab, data) != data[tab["crc_byte"]]:
        rx["n_wrong_crc"] += 1
        rx["status"] = ST_WRONGCRC
        return ST_WRONGCRC
    c = (data[tab["ctr_byte"]] >> tab["ctr_shift"]) & 0x0F
    mod = tab["modulo"]
    if c >= mod:
        rx["n_wrong_sequence"] += 1
        rx["status"] = ST_WRONGSEQUENCE
        return ST_WRONGSEQUENCE
    if rx["synced"] == 0:
        rx["synced"] = 1
        rx["n_initial"] += 1
        status = ST_INITIAL
    else:
        delta = (c - rx["counter"]) % mod
        if delta == 1:
            rx["n_ok"] += 1
            status = ST_OK
        elif delta == 0:
            rx["n_repeated"] += 1
            rx["status"] = ST_REPEATED
            return ST_REPEATED
        elif delta <= tab["max_delta"]:
            rx["n_some_lost"] += 1
            rx["n_lost"] += delta - 1
            status = ST_OKSOMELOST
        else:
            rx["n_wrong_sequence"] += 1
            rx["counter"] = c
            rx["status"] = ST_WRONGSEQUENCE
            return ST_WRONGSEQUENCE
    rx["counter"] = c
    rx["last_ok_tick"] = tick_ms
    rx["timed_out"] = 0
    rx["status"] = status
    decode_values(tab, data, rx["values"], rx["raws"])
    rx["has_values"] = 1
    rx["n_fresh"] += 1
    return status


@njit
def rx_poll(tab, rx, tick_ms):
    """1 while no usable frame came for more than E2ETimeoutTime ms (E2EReceiver.poll)."""
    if tick_ms - rx["last_ok_tick"] > tab["timeout_ms"] and rx["timed_out"] == 0:
        rx["timed_out"] = 1
        rx["n_timeouts"] += 1
    return rx["timed_out"]


@njit
def sm_usable(rx):
    """The message's data may be used: its E2E state machine is VALID, or (the start-up
    exception) still in its first INIT with no error in the window. INIT is only reached from
    NODATA, so this admits the first good frames after start only: without it every node would
    wait a window of frames (two DRIVER frames, 10 ms) before its first step, and the rig's
    tick 0 would differ from the simulation's. Once VALID has been left, only VALID counts."""
    st = rx["sm_state"]
    return st == SM_VALID or (st == SM_INIT and rx["sm_err"] == 0)


@njit
def rx_valid(tab, rx, tick_ms):
    """Usable data, not timed out at `tick_ms` and the E2E state machine VALID (sm_usable): the
    only data a node may use."""
    rx_poll(tab, rx, tick_ms)
    return rx["has_values"] == 1 and rx["timed_out"] == 0 and sm_usable(rx)


@njit
def rx_fault_flags(rx):
    """FaultFlags bits of a receiver: timeout (now), CRC, counter, length (seen)."""
    flags = FAULT_TIMEOUT if rx["timed_out"] == 1 else 0
    if rx["n_wrong_crc"] > 0:
        flags |= FAULT_CRC
    if rx["n_repeated"] > 0 or rx["n_wrong_sequence"] > 0:
        flags |= FAULT_COUNTER
    if rx["n_bad_length"] > 0:
        flags |= FAULT_LENGTH
    return flags
