"""AUTOSAR-style end-to-end protection of CAN frames: an 8-bit CRC and a 4-bit alive counter.

Two profiles of the AUTOSAR E2E protocol are supported, chosen per message in the DBC:

- ``P02`` (Profile 2, the matrix's choice): CRC-8H2F (poly 0x2F, init 0xFF, xor-out 0xFF) over
  bytes 1..n-1 followed by ``DataIDList[counter]``; CRC in byte 0, counter in the low nibble of
  byte 1; counter 0..15, incremented *before* each send (the first frame carries 1).
  ``cantools.autosar.end_to_end.compute_profile2_crc`` is the reference: the tests compare
  against it byte for byte; it is not called on the 1 kHz path because it costs about 20 us a
  frame (crccheck's bit-wise loop), where the 256-entry table below costs about 1 us.
- ``P01`` (Profile 1, DataIDMode BOTH), which cantools lacks: CRC-8 SAE J1850 (poly 0x1D) with
  start value 0x00 and no final xor (the net effect of the profile's 0xFF start and 0xFF xor
  around each partial call), over the DataID low byte, high byte, then every byte except the
  CRC byte; counter 0..14 (15 is invalid), written *then* incremented. Offsets come from the
  ``Crc`` / ``AliveCounter`` signals. Tested against the published vector (DataID 0x123, eight
  zero bytes, counter 0 -> CRC 0xCC).

Both CRC tables are generated from crccheck's CRC classes (cantools' own CRC dependency), so the
polynomials are not typed in twice.

DBC attributes (message level), read by :func:`e2e_config`:

- ``E2EProfile`` ENUM "None","P01","P02"
- ``E2EDataID`` INT 0..65535 (P01)
- ``E2EDataIDList`` STRING, 16 hex bytes separated by spaces, one per counter value (P02)
- ``E2EMaxDeltaCounter`` INT 1..14: largest counter step still accepted (step - 1 frames lost)
- ``E2ETimeoutTime`` INT ms: age of the last good frame after which the input is timed out
- ``E2EWindowSize``, ``E2EMinOkStateInit``, ``E2EMaxErrorStateInit``, ``E2EMinOkStateValid``,
  ``E2EMaxErrorStateValid``, ``E2EMinOkStateInvalid``, ``E2EMaxErrorStateInvalid`` INT: the
  thresholds of the message's E2E state machine (hil.can.e2esm, which checks them)

The nodes run the compiled sender and receiver (hil.can.framecodec), built from the same
E2EConfig and CRC tables; :class:`E2ESender` and :class:`E2EReceiver` here are their plain
Python model (scripts, and the tests' oracle). The receiver classifies every frame as in AUTOSAR (status values are
those of E2E_P02CheckStatusType where they exist) and counts every kind of error; it never
raises. Times are integer ticks in ms, passed in by the caller (no clock here).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import crccheck.crc

from blocks.errors import InputError
from hil.can.e2esm import SM_ATTRIBUTES, check_sm_config

E2E_SIGNAL_CRC = "Crc"
E2E_SIGNAL_COUNTER = "AliveCounter"
E2E_SIGNALS = (E2E_SIGNAL_CRC, E2E_SIGNAL_COUNTER)

PROFILES = ("None", "P01", "P02")
P02_DATA_ID_COUNT = 16


class E2EConfigError(InputError):
    """The E2E attributes or fields of a message in the DBC are missing or invalid."""


class E2EStatus(enum.IntEnum):
    """Result of checking one received frame (AUTOSAR E2E_P02CheckStatusType values)."""

    OK = 0x00
    WRONGCRC = 0x02
    INITIAL = 0x04  # first good frame after reset: nothing to compare the counter with
    REPEATED = 0x08  # same counter as the last good frame: stale data
    OKSOMELOST = 0x20  # counter advanced by 2..MaxDeltaCounter: frames lost, data fresh
    WRONGSEQUENCE = 0x40  # counter jumped further (or P01 counter 15): the receiver resyncs
    BADLENGTH = 0x80  # not AUTOSAR: the frame has the wrong number of bytes


#: statuses whose data may be used
USABLE = frozenset((E2EStatus.OK, E2EStatus.OKSOMELOST, E2EStatus.INITIAL))

# Bits of TCU_Status.FaultFlags (see the signal's comment in hil/amt.dbc), the one table: the
# E2E layer tells timeout, CRC, counter and length; the TCU node adds safe mode, implausible
# input and gear mismatch (hil.nodes.steps); bit 7 is reserved.
FAULT_TIMEOUT = 0x01
FAULT_CRC = 0x02
FAULT_COUNTER = 0x04
FAULT_SAFE_MODE = 0x08
FAULT_LENGTH = 0x10
FAULT_IMPLAUSIBLE = 0x20
FAULT_GEAR_MISMATCH = 0x40
FAULT_FLAG_BITS = (("timeout", FAULT_TIMEOUT), ("crc", FAULT_CRC), ("counter", FAULT_COUNTER),
                   ("safe_mode", FAULT_SAFE_MODE), ("length", FAULT_LENGTH), ("implausible", FAULT_IMPLAUSIBLE),
                   ("gear_mismatch", FAULT_GEAR_MISMATCH))
# TCU_Status.StatusFlags: bit0 shift request refused; bits 1-7 reserved
STATUS_REFUSED = 0x01


def _crc8_table(crc_cls) -> tuple[int, ...]:
    """Register-transition table of a non-reflected CRC-8: after byte b, reg = table[reg ^ b]."""
    return tuple(crc_cls.calc(bytes([i]), initvalue=0) ^ crc_cls.xor_output() for i in range(256))


_H2F = _crc8_table(crccheck.crc.Crc8Autosar)
_J1850 = _crc8_table(crccheck.crc.Crc8SaeJ1850)


def crc8_h2f(data) -> int:
    """CRC-8H2F of AUTOSAR's CRC library (Crc_CalculateCRC8H2F with a first call)."""
    reg = 0xFF
    for b in data:
        reg = _H2F[reg ^ b]
    return reg ^ 0xFF


def crc8_sae_j1850(data) -> int:
    """CRC-8 SAE J1850 of AUTOSAR's CRC library (Crc_CalculateCRC8 with a first call)."""
    reg = 0xFF
    for b in data:
        reg = _J1850[reg ^ b]
    return reg ^ 0xFF


def p02_crc(data, data_id_list) -> int:
    """Profile 2 CRC of a frame; the counter is read from the low nibble of byte 1."""
    reg = 0xFF
    for i in range(1, len(data)):
        reg = _H2F[reg ^ data[i]]
    return _H2F[reg ^ data_id_list[data[1] & 0x0F]] ^ 0xFF


def p01_crc(data, data_id: int, crc_byte: int = 0) -> int:
    """Profile 1 CRC (DataIDMode BOTH) of a frame whose CRC sits in byte `crc_byte`."""
    reg = _J1850[_J1850[data_id & 0xFF] ^ (data_id >> 8)]
    for i in range(len(data)):
        if i != crc_byte:
            reg = _J1850[reg ^ data[i]]
    return reg


@dataclass(frozen=True)
class E2EConfig:
    """E2E protection of one message, read from the DBC by :func:`e2e_config`."""

    message: str
    profile: str  # "P01" or "P02"
    length: int  # frame length in bytes
    crc_byte: int  # byte holding the CRC
    counter_bit: int  # bit offset (Intel numbering) of the 4-bit counter
    data_id: int  # P01: 16-bit DataID
    data_id_list: tuple[int, ...]  # P02: DataID per counter value
    max_delta_counter: int
    timeout_ms: int
    # the state machine's thresholds, in the order of hil.can.e2esm.SM_ATTRIBUTES (WindowSize,
    # MinOkStateInit, MaxErrorStateInit, MinOkStateValid, MaxErrorStateValid, MinOkStateInvalid,
    # MaxErrorStateInvalid), and the cycle time in ms that paces NONEWDATA
    sm: tuple[int, ...] = (3, 1, 0, 1, 1, 2, 0)
    cycle_ms: int = 1

    @property
    def counter_modulo(self) -> int:
        return 15 if self.profile == "P01" else 16


def _attr(message, name):
    attrs = message.dbc.attributes if message.dbc is not None else {}
    return attrs[name].value if name in attrs else None


def _attr_default(message, db_dbc, name):
    value = _attr(message, name)
    if value is None and db_dbc is not None and name in db_dbc.attribute_definitions:
        value = db_dbc.attribute_definitions[name].default_value
    return value


def e2e_config(message, db_dbc=None, where: str = "") -> E2EConfig | None:
    """E2E configuration of a cantools `message`, or None if its E2EProfile is "None".

    `db_dbc` (``db.dbc``) supplies attribute defaults; `where` (the DBC's file name) prefixes
    error messages. Raises E2EConfigError with a one-line reason naming message and attribute.
    """
    pre = f"{where}: message {message.name}"
    profile = _attr_default(message, db_dbc, "E2EProfile")
    if isinstance(profile, int):  # cantools gives ENUM values as their index
        if not 0 <= profile < len(PROFILES):
            raise E2EConfigError(f"{pre}: attribute E2EProfile = {profile}: allowed {', '.join(PROFILES)}")
        profile = PROFILES[profile]
    if profile is None or profile == "None":
        return None
    if profile not in PROFILES:
        raise E2EConfigError(f"{pre}: attribute E2EProfile = {profile!r}: allowed {', '.join(PROFILES)}")

    names = {s.name: s for s in message.signals}
    for name, length in ((E2E_SIGNAL_CRC, 8), (E2E_SIGNAL_COUNTER, 4)):
        s = names.get(name)
        if s is None:
            raise E2EConfigError(f"{pre}: E2E profile {profile} needs a signal '{name}' ({length} bit)")
        if s.length != length or s.byte_order != "little_endian" or s.is_signed or s.is_float:
            raise E2EConfigError(f"{pre}: signal {name} must be {length} bit unsigned little-endian (Intel)")
    crc_bit = names[E2E_SIGNAL_CRC].start
    counter_bit = names[E2E_SIGNAL_COUNTER].start
    if crc_bit % 8 != 0:
        raise E2EConfigError(f"{pre}: signal Crc starts at bit {crc_bit}: must start on a byte boundary")
    if counter_bit % 4 != 0:
        raise E2EConfigError(f"{pre}: signal AliveCounter starts at bit {counter_bit}: must start on a nibble boundary")
    if profile == "P02" and (crc_bit, counter_bit) != (0, 8):
        raise E2EConfigError(
            f"{pre}: profile P02 needs Crc at bit 0 and AliveCounter at bit 8, found {crc_bit} and {counter_bit}"
        )
    if message.length < 2:
        raise E2EConfigError(f"{pre}: length {message.length} bytes: E2E protection needs at least 2")

    data_id = 0
    data_id_list: tuple[int, ...] = ()
    if profile == "P01":
        data_id = _attr_default(message, db_dbc, "E2EDataID")
        if not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
            raise E2EConfigError(f"{pre}: attribute E2EDataID = {data_id!r}: allowed 0..65535 (profile P01)")
    else:
        text = _attr_default(message, db_dbc, "E2EDataIDList") or ""
        try:
            data_id_list = tuple(int(tok, 16) for tok in str(text).split())
        except ValueError:
            data_id_list = ()
        if len(data_id_list) != P02_DATA_ID_COUNT or not all(0 <= d <= 0xFF for d in data_id_list):
            raise E2EConfigError(
                f"{pre}: attribute E2EDataIDList = {text!r}: expected 16 hex bytes 00..FF separated by spaces (profile P02)"
            )

    max_delta = _attr_default(message, db_dbc, "E2EMaxDeltaCounter")
    if not isinstance(max_delta, int) or not 1 <= max_delta <= 14:
        raise E2EConfigError(f"{pre}: attribute E2EMaxDeltaCounter = {max_delta!r}: allowed 1..14")
    timeout_ms = _attr_default(message, db_dbc, "E2ETimeoutTime")
    cycle = message.cycle_time
    if not isinstance(timeout_ms, int) or timeout_ms <= 0 or (cycle and timeout_ms < cycle):
        raise E2EConfigError(
            f"{pre}: attribute E2ETimeoutTime = {timeout_ms!r} ms: allowed {cycle or 1}..65535 (at least the cycle time)"
        )
    sm_values = {name: _attr_default(message, db_dbc, name) for name in SM_ATTRIBUTES}
    missing = [n for n, v in sm_values.items() if v is None]
    if missing:
        raise E2EConfigError(f"{pre}: missing attribute {missing[0]} (the E2E state machine's thresholds)")
    reason = check_sm_config(sm_values)
    if reason:
        raise E2EConfigError(f"{pre}: {reason}")
    return E2EConfig(
        message=message.name,
        profile=profile,
        length=message.length,
        crc_byte=crc_bit // 8,
        counter_bit=counter_bit,
        data_id=data_id,
        data_id_list=data_id_list,
        max_delta_counter=max_delta,
        timeout_ms=timeout_ms,
        sm=tuple(sm_values[n] for n in SM_ATTRIBUTES),
        cycle_ms=cycle if cycle else 1,
    )


class _E2EFrame:
    """What sender and receiver of one message derive from its E2EConfig, and its CRC."""

    __slots__ = ("config", "_p02", "_byte", "_shift", "_ids", "_reg0", "_crc_byte")

    def __init__(self, config: E2EConfig):
        self.config = config
        self._p02 = config.profile == "P02"
        self._byte = config.counter_bit // 8
        self._shift = config.counter_bit % 8
        self._ids = config.data_id_list
        self._crc_byte = config.crc_byte
        self._reg0 = _J1850[_J1850[config.data_id & 0xFF] ^ (config.data_id >> 8)]

    def _crc(self, data) -> int:
        """CRC of `data` as it belongs in its CRC byte (P02: over bytes 1.. and the DataID of the
        frame's counter; P01: DataID, then every byte but the CRC byte)."""
        if self._p02:
            reg = 0xFF
            for i in range(1, len(data)):
                reg = _H2F[reg ^ data[i]]
            return _H2F[reg ^ self._ids[data[1] & 0x0F]] ^ 0xFF
        reg = self._reg0
        skip = self._crc_byte
        for i in range(len(data)):
            if i != skip:
                reg = _J1850[reg ^ data[i]]
        return reg


class E2ESender(_E2EFrame):
    """Alive counter of one sent message; :meth:`protect` fills counter and CRC of a frame.

    Not the nodes' path: they run the compiled sender (hil.can.framecodec.tx_frame). This one
    is its model in plain Python, for scripts that build protected frames and as the tests'
    oracle (tests/can/test_codec.py: byte for byte, counters included; both against cantools)."""

    __slots__ = ("counter", "n_sent")

    def __init__(self, config: E2EConfig):
        super().__init__(config)
        self.reset()

    def reset(self):
        self.counter = 0
        self.n_sent = 0

    def protect(self, data: bytearray) -> bytearray:
        """Write the next counter value and the CRC into `data` (in place) and return it.

        `data` must have the configured length (the codec's frames do).
        """
        self.n_sent += 1
        if self._p02:
            c = (self.counter + 1) & 0x0F  # incremented before the send: the first frame has 1
            self.counter = c
        else:
            c = self.counter  # written, then incremented; 15 is not a P01 counter value
            self.counter = c + 1 if c < 14 else 0
        k = self._byte
        data[k] = (data[k] & ~(0x0F << self._shift) & 0xFF) | (c << self._shift)
        data[self._crc_byte] = self._crc(data)
        return data


class E2EReceiver(_E2EFrame):
    """Check state of one received message: counter history, timeout and error counts.

    Not the nodes' path: they run the compiled receiver (hil.can.framecodec.rx_check, rx_poll).
    This one is its model in plain Python, the oracle of its state machine in the tests (every
    status and count compared on random frame sequences, tests/can/test_codec.py), and what a
    script uses to check a recorded trace's frames.

    ``check(data, tick_ms)`` classifies a frame (:class:`E2EStatus`); ``poll(tick_ms)`` says
    whether the input is timed out (no usable frame for more than E2ETimeoutTime ms).
    The counts (``n_*``) only grow until :meth:`reset`.
    """

    __slots__ = (
        "status", "counter", "synced", "last_ok_tick", "timed_out",
        "n_frames", "n_ok", "n_initial", "n_repeated", "n_lost", "n_some_lost",
        "n_wrong_sequence", "n_wrong_crc", "n_bad_length", "n_timeouts",
        "_mod", "_max_delta", "_len",
    )  # fmt: skip

    def __init__(self, config: E2EConfig, tick_ms: int = 0):
        super().__init__(config)
        self._mod = config.counter_modulo
        self._max_delta = config.max_delta_counter
        self._len = config.length
        self.reset(tick_ms)

    def reset(self, tick_ms: int = 0):
        """Forget the counter history and zero the counts; the timeout runs from `tick_ms`."""
        self.status = E2EStatus.INITIAL
        self.counter = 0
        self.synced = False
        self.last_ok_tick = tick_ms
        self.timed_out = False
        self.n_frames = 0  # every frame seen, good or bad
        self.n_ok = 0
        self.n_initial = 0
        self.n_repeated = 0
        self.n_lost = 0  # frames missing between accepted frames (OKSOMELOST)
        self.n_some_lost = 0  # OKSOMELOST events
        self.n_wrong_sequence = 0
        self.n_wrong_crc = 0
        self.n_bad_length = 0
        self.n_timeouts = 0  # transitions into the timed-out state

    def _crc_ok(self, data) -> bool:
        return self._crc(data) == data[self._crc_byte]

    def check(self, data, tick_ms: int) -> E2EStatus:
        """Classify the frame `data` received at `tick_ms`; its data is usable if in USABLE."""
        self.n_frames += 1
        if len(data) != self._len:
            self.n_bad_length += 1
            self.status = E2EStatus.BADLENGTH
            return self.status
        if not self._crc_ok(data):
            self.n_wrong_crc += 1
            self.status = E2EStatus.WRONGCRC
            return self.status
        c = (data[self._byte] >> self._shift) & 0x0F
        if c >= self._mod:  # P01: 15 is not a counter value
            self.n_wrong_sequence += 1
            self.status = E2EStatus.WRONGSEQUENCE
            return self.status
        if not self.synced:
            self.synced = True
            self.n_initial += 1
            status = E2EStatus.INITIAL
        else:
            delta = (c - self.counter) % self._mod
            if delta == 1:
                self.n_ok += 1
                status = E2EStatus.OK
            elif delta == 0:
                self.n_repeated += 1
                self.status = E2EStatus.REPEATED
                return self.status
            elif delta <= self._max_delta:
                self.n_some_lost += 1
                self.n_lost += delta - 1
                status = E2EStatus.OKSOMELOST
            else:
                # Resync on this counter so that one glitch costs one frame, not a wrap-around.
                self.n_wrong_sequence += 1
                self.counter = c
                self.status = E2EStatus.WRONGSEQUENCE
                return self.status
        self.counter = c
        self.last_ok_tick = tick_ms
        self.timed_out = False
        self.status = status
        return status

    def poll(self, tick_ms: int) -> bool:
        """True while no usable frame arrived for more than E2ETimeoutTime ms (counts onsets)."""
        if tick_ms - self.last_ok_tick > self.config.timeout_ms:
            if not self.timed_out:
                self.timed_out = True
                self.n_timeouts += 1
        return self.timed_out

    @property
    def valid(self) -> bool:
        """The last frame was usable and the input is not timed out."""
        return self.status in USABLE and not self.timed_out

    def fault_flags(self) -> int:
        """FaultFlags bits this receiver contributes: timeout (now), CRC/counter/length (seen)."""
        flags = FAULT_TIMEOUT if self.timed_out else 0
        if self.n_wrong_crc:
            flags |= FAULT_CRC
        if self.n_repeated or self.n_wrong_sequence:
            flags |= FAULT_COUNTER
        if self.n_bad_length:
            flags |= FAULT_LENGTH
        return flags

    def counts(self) -> dict:
        """Every count by name (for logs and metrics.json)."""
        return {k: getattr(self, k) for k in self.__slots__ if k.startswith("n_")}


def fault_flags(receivers) -> int:
    """OR of the FaultFlags bits of several receivers (the controller adds FAULT_SAFE_MODE)."""
    flags = 0
    for rx in receivers:
        flags |= rx.fault_flags()
    return flags
