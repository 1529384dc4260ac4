"""Fault injection in the rig's own sending path: what a node really puts on the bus, whatever
the bus (virtual, udp_multicast, socketcan) and in one process or two.

A node's frames are encoded and E2E-protected in its compiled tick; `Injector.send` replaces
`Ports.send` and is a plain `Ports.send` (no per-frame Python) on every tick where no fault of
that node acts and no delayed frame waits. While one acts, each frame of its target goes through
the fault in Python: dropped, held back, its counter or CRC rewritten, bits flipped, protected
with another message's data ID, replaced by (or sent beside) an old frame, cut to another
length, or (a signal fault) decoded with the DBC codec, changed, re-encoded and re-protected
so that it is valid on the bus. A babbling node's flood goes out from the same path. Sensor
faults act in the plant node's compiled sensor read (`SensorFaults` writes their state per
tick); pause and kill are the runner's (hil.nodes.runner).

Random draws: `probability` from one numpy Generator per fault seeded by `seed`, one draw per
tick of the window and target; a hit's own draws (noise, bit positions, random counter,
jitter) from a Generator keyed by (seed, tick, target): the same seed hits the same frames
the same way on every bus.

Each fault counts, for the report (hil.runs.faultreport), the frames (or ticks) of its target
seen in its window, those affected, and the first and last tick it acted on.
"""
from __future__ import annotations

import math
import os
import signal

import can
import numpy as np

from blocks.codes import TICK_MS, TICK_S
from blocks.errors import InputError
from hil.can.e2e import p01_crc, p02_crc
from hil.nodes.steps import SF_AFFINE, SF_NONE, SF_VALUE
from hil.sim.faults import FRAME, NODE, SENSOR, SENSORS, SIGNAL, window_ticks

NODE_OF_SENDER = {"PLANT": "plant", "TCU": "tcu"}


class FaultSetupError(InputError):
    """A fault does not fit the CAN matrix (cycle time, length): one line naming it."""


def _where(scenario, f) -> str:
    return f"{scenario.source}: faults[{f.index}]"


BOOK_COLUMNS = ("seen", "affected", "first_tick", "last_tick")


def fault_table(n_faults: int) -> np.ndarray:
    """What a node's faults did, one row per [[faults]] entry (BOOK_COLUMNS; ticks -1: none),
    and a last row whose first column counts the frames the node's sender encoded (and
    counted as sent) minus those the faults put on the bus; a two-process node keeps it in a
    file mapped in memory, which outlives a killed node."""
    t = np.zeros((n_faults + 1, len(BOOK_COLUMNS)), np.int64)
    t[:n_faults, 2:] = -1
    return t


def table_results(table) -> list[dict]:
    """The rows of a fault table that saw something, as dicts with their entry's index."""
    return [{"index": i, **{c: int(v) for c, v in zip(BOOK_COLUMNS, row)}}
            for i, row in enumerate(table[:-1]) if row[0] or row[1] or row[2] >= 0]


def withheld(table) -> int:
    """Frames encoded (and counted sent) minus frames put on the bus, by the faults of a node."""
    return int(table[-1, 0])


class _Book:
    """What one fault did on one node: frames (or ticks) seen in its window, affected, when
    (its row of the node's fault table)."""

    def __init__(self, f, table):
        self.fault = f
        self.row = table[f.index]

    @property
    def seen(self) -> int:
        return int(self.row[0])

    @seen.setter
    def seen(self, v):
        self.row[0] = v

    @property
    def affected(self) -> int:
        return int(self.row[1])

    def hit(self, k):
        r = self.row
        r[1] += 1
        if r[2] < 0:
            r[2] = k
        r[3] = k


class _Draws:
    """The fault's random numbers: `hits(k, i)` for target i at tick k, `rng(k, i)` for a hit."""

    def __init__(self, f, a, b, n_targets):
        self.seed = f.seed
        self.a = a
        self.p = f.probability
        self.count = f.count
        self.u = None
        if self.p is not None and b > a:
            self.u = np.random.default_rng(f.seed).random((b - a, n_targets))

    def draw(self, k, i) -> bool:
        return self.u is None or self.u[k - self.a, i] < self.p

    def rng(self, k, i):
        return np.random.default_rng([self.seed, k, i])


def _protect(data, cfg, crc_cfg=None):
    """Write the E2E CRC of `data` (counter as it is) into its CRC byte; with the data ID of
    `crc_cfg` if given (a masquerade), else of `cfg`."""
    c = crc_cfg or cfg
    if c.profile == "P02":
        data[cfg.crc_byte] = p02_crc(data, c.data_id_list)
    else:
        data[cfg.crc_byte] = p01_crc(data, c.data_id, cfg.crc_byte)


def _get_counter(data, cfg) -> int:
    return (data[cfg.counter_bit // 8] >> (cfg.counter_bit % 8)) & 0x0F


def _set_counter(data, cfg, c) -> None:
    b, sh = cfg.counter_bit // 8, cfg.counter_bit % 8
    data[b] = (data[b] & ~(0x0F << sh) & 0xFF) | ((c & 0x0F) << sh)


class _FrameFault:
    """One frame or signal fault on one message of the node."""

    def __init__(self, f, msg_name, target_i, matrix, n_ticks, book, draws):
        self.f = f
        self.kind = f.kind
        self.name = msg_name
        self.i = target_i
        self.spec = matrix.messages[msg_name]
        self.cfg = self.spec.e2e
        self.mod = self.cfg.counter_modulo
        self.a, self.b = window_ticks(f, n_ticks, TICK_S)
        self.book = book
        self.draws = draws
        self.state = None  # the kind's memory (frozen counter, stuck value, ...)
        self.history = {}  # tick -> frame, for repeat
        p = f.params
        self.period = 1
        if f.kind == "cycle":
            own = self.spec.cycle_ms
            if p["cycle_ms"] % own or p["cycle_ms"] < own:
                raise FaultSetupError(f"{_where_text(f)}.cycle_ms = {p['cycle_ms']} ms: must be a multiple of "
                                      f"{msg_name}'s {own} ms cycle (DBC)")
            self.period = p["cycle_ms"] // TICK_MS  # ticks
            self.anchor = None  # the window's first frame: the new cycle counts from it
        if f.kind == "dlc" and p["dlc"] == self.spec.length:
            raise FaultSetupError(f"{_where_text(f)}.dlc = {p['dlc']} is {msg_name}'s own length (DBC): choose another")
        if f.kind == "masquerade":
            self.other = matrix.messages[p["as_message"]].e2e
        if f.target_class == SIGNAL:
            self.codec = matrix.codec(msg_name)
            self.sig_i = self.codec.index[f.target[1]]
            sig = matrix.messages[msg_name].message.get_signal_by_name(f.target[1])
            self.sig_max = float(sig.maximum) if sig.maximum is not None else float("inf")
        self.lo = self.a - (p.get("age_ticks") or 0) if f.kind == "repeat" else self.a  # repeat keeps a history first

    def apply(self, k, data, out, later):
        """Frame `data` (bytearray, protected) of tick k: append what is sent now to `out`,
        (due tick, frame) pairs to `later`."""
        f = self.f
        if self.kind == "repeat":
            self.history[k] = bytes(data)
            self.history.pop(k - f.params["age_ticks"] - 1, None)
        if not self.a <= k < self.b:
            out.append(data)
            return
        book = self.book
        book.seen += 1
        if self.kind == "cycle":  # a slower sender: every period-th frame, its counter one up per frame sent
            if self.anchor is None:
                self.anchor = k
            if (k - self.anchor) % self.period:
                book.hit(k)
                return
            if self.state is None:
                self.state = _get_counter(data, self.cfg)
            else:
                self.state = (self.state + 1) % self.mod
            _set_counter(data, self.cfg, self.state)
            _protect(data, self.cfg)
            out.append(data)
            return
        if self.kind == "fast_cycle":  # a faster sender: `factor` valid frames, the counter one up per frame sent
            book.hit(k)
            if self.state is None:
                self.state = _get_counter(data, self.cfg) - 1
            for _ in range(f.params["factor"]):
                self.state = (self.state + 1) % self.mod
                frame = bytearray(data)
                _set_counter(frame, self.cfg, self.state)
                _protect(frame, self.cfg)
                out.append(frame)
            return
        if self.kind in ("counter_reset", "counter_jump") and self.state is None:
            c = _get_counter(data, self.cfg)
            first = 1 if self.cfg.profile == "P02" else 0
            self.state = (first - c) % self.mod if self.kind == "counter_reset" else f.params["jump"]
        if (f.count is not None and book.affected >= f.count) or not self.draws.draw(k, self.i):
            out.append(data)
            return
        book.hit(k)
        kind = self.kind
        cfg = self.cfg
        if kind in ("stop", "drop"):
            return
        if kind == "delay":
            d = f.params["delay_ticks"]
            j = f.params["jitter_ticks"]
            if j:
                d += int(self.draws.rng(k, self.i).integers(0, j + 1))
            later.append((k + d, bytes(data)))
            return
        if kind == "counter_freeze":
            if self.state is None:
                self.state = _get_counter(data, cfg)
            _set_counter(data, cfg, self.state)
            _protect(data, cfg)
        elif kind in ("counter_jump", "counter_reset"):
            _set_counter(data, cfg, (_get_counter(data, cfg) + self.state) % self.mod)
            _protect(data, cfg)
        elif kind == "counter_random":
            _set_counter(data, cfg, int(self.draws.rng(k, self.i).integers(0, self.mod)))
            _protect(data, cfg)
        elif kind == "crc":
            data[cfg.crc_byte] ^= 0xFF
        elif kind == "bitflip":
            n_bits = len(data) * 8
            crc0 = cfg.crc_byte * 8
            bits = [b for b in range(n_bits) if not crc0 <= b < crc0 + 8]
            for b in self.draws.rng(k, self.i).choice(bits, size=f.params["bits"], replace=False):
                data[int(b) // 8] ^= 1 << (int(b) % 8)
        elif kind == "masquerade":
            _protect(data, cfg, self.other)
        elif kind == "repeat":
            old = self.history.get(k - f.params["age_ticks"])
            if old is None:  # nothing that old was sent: the frame goes as it is
                out.append(data)
                return
            if f.params["insert"]:
                out.append(data)
            out.append(bytearray(old))
            return
        elif kind == "dlc":
            n = f.params["dlc"]
            data = data[:n] if n < len(data) else data + bytearray(n - len(data))
        else:  # a signal fault: decode, change, re-encode with the DBC codec, re-protect
            data = self._signal(k, data)
        out.append(data)

    def _signal(self, k, data):
        f = self.f
        values = list(self.codec.decode(data))
        i = self.sig_i
        x = float(values[i])
        kind = self.kind
        v = f.params.get("value")
        if kind == "stuck":
            if self.state is None:
                self.state = x if v is None else v
            x = self.state
        elif kind == "offset":
            x += v
        elif kind == "gain":
            x *= v
        elif kind == "noise":
            x += f.params["sigma"] * float(self.draws.rng(k, self.i).standard_normal())
        elif kind == "out_of_range":
            x = self.sig_max if v is None else v
        values[i] = x
        new = self.codec.encode(values)
        _set_counter(new, self.cfg, _get_counter(data, self.cfg))
        _protect(new, self.cfg)
        return new


def _where_text(f) -> str:
    return f"faults[{f.index}] ({f.kind} on {f.target_text})"


class Injector:
    """The fault-aware send of one node (`node`: "plant" or "tcu") over its `ports`."""

    def __init__(self, faults, matrix, node: str, ports, n_ticks: int, table=None, own_process: bool = False):
        """`own_process`: the node runs in a process of its own, and its pause and kill faults
        are its own SIGSTOP and SIGKILL at their first tick (the supervisor sends SIGCONT)."""
        self.ports = ports
        self.table = fault_table(len(faults)) if table is None else table
        self.books = []
        self.by_msg: dict[str, list] = {}
        self.floods = []
        lo, hi = n_ticks, -1
        mine = set(ports.tx_names)
        for f in faults:
            if f.target_class in (FRAME, SIGNAL):
                names = f.target if f.target_class == FRAME else f.target[:1]
                names_here = [n for n in names if n in mine]
                if not names_here:
                    continue
                book = _Book(f, self.table)
                self.books.append(book)
                a, b = window_ticks(f, n_ticks, TICK_S)
                draws = _Draws(f, a, b, len(names))
                for i, n in enumerate(names):
                    if n in mine:
                        ff = _FrameFault(f, n, i, matrix, n_ticks, book, draws)
                        self.by_msg.setdefault(n, []).append(ff)
                        lo, hi = min(lo, ff.lo), max(hi, b)
            elif f.target_class == NODE and f.kind == "flood" and f.target[0] == node:
                book = _Book(f, self.table)
                self.books.append(book)
                a, b = window_ticks(f, n_ticks, TICK_S)
                msg = can.Message(arbitration_id=f.params["flood_id"], data=bytearray(8), is_extended_id=False)
                self.floods.append((a, b, f.params["frames_per_tick"], msg, book))
                lo, hi = min(lo, a), max(hi, b)
        self.events = []  # (tick, signal, fault) of this process's own pause and kill, in time order
        if own_process:
            for f in node_faults(faults, node):
                a, b = window_ticks(f, n_ticks, TICK_S)
                self.events.append((a, signal.SIGKILL if f.kind == "kill" else signal.SIGSTOP, f, b))
                self.books.append(_Book(f, self.table))
            self.events.sort(key=lambda e: e[0])
        self.lo, self.hi = lo, hi
        self.later: list = []  # (due tick, message name, frame) of delayed frames
        self._msg = {n: can.Message(arbitration_id=p.frame_id, data=bytearray(p.stop - p.start), is_extended_id=False)
                     for n, p in ports.tx.items()}
        self._name_of_bit = {(1 << (8 + i)): n for i, n in enumerate(ports.tx_names)}

    @property
    def active(self) -> bool:
        return bool(self.books)

    def send(self, bus, mask: int, order, k: int) -> None:
        """`Ports.send` of tick k, through the faults that act at k."""
        ports = self.ports
        if self.events and k >= self.events[0][0]:
            self._signal_self(k)
        if not self.later and not self.lo <= k < self.hi:
            ports.send(bus, mask, order)
            return
        mem = ports.mem
        seq = ports._tx_seq if order is None else order
        for bit, msg, a, b in seq:
            if not mask & bit:
                continue
            name = self._name_of_bit[bit]
            faults = self.by_msg.get(name)
            if not faults:
                msg.data[:] = mem[a:b]
                bus.send(msg)
                continue
            frames = [bytearray(mem[a:b])]
            self.table[-1, 0] += 1
            later = []
            for ff in faults:
                out = []
                for data in frames:
                    ff.apply(k, data, out, later)
                frames = out
            for due, data in later:
                self.later.append((due, name, data))
            for data in frames:
                self._send_bytes(bus, name, data)
        if self.later:
            due_now = [x for x in self.later if x[0] <= k]
            if due_now:
                self.later = [x for x in self.later if x[0] > k]
                for _, name, data in due_now:
                    self._send_bytes(bus, name, data)
        for a, b, n, msg, book in self.floods:
            if a <= k < b:
                book.seen += 1
                book.hit(k)
                msg.data[:2] = (k & 0xFFFF).to_bytes(2, "little")
                self.table[-1, 0] -= n
                for _ in range(n):
                    bus.send(msg)

    def _signal_self(self, k):
        """This node's own pause or kill, due at tick k: its fault-table row first (the table is a
        mapped file, so a killed node's row is kept), then the signal."""
        _, sig, f, b = self.events.pop(0)
        row = self.table[f.index]
        row[2] = k
        if sig == signal.SIGKILL:
            row[0] = row[1] = b - k
            row[3] = b - 1
        os.kill(os.getpid(), sig)

    def _send_bytes(self, bus, name, data):
        self.table[-1, 0] -= 1
        msg = self._msg[name]
        msg.data = bytearray(data)
        msg.dlc = len(data)
        bus.send(msg)

class SensorFaults:
    """The plant's sensor faults: writes each sensor's fault state into the plant node's state
    (hil.nodes.steps `sf_*`) for the tick about to be measured."""

    def __init__(self, faults, n_ticks: int, table=None):
        self.table = fault_table(len(faults)) if table is None else table
        self.items = []
        lo, hi = n_ticks, -1
        for f in faults:
            if f.target_class != SENSOR:
                continue
            a, b = window_ticks(f, n_ticks, TICK_S)
            self.items.append((f, SENSORS.index(f.target[0]), a, b, _Draws(f, a, b, 1), _Book(f, self.table)))
            lo, hi = min(lo, a), max(hi, b + 1)
        self.lo, self.hi = lo, hi
        self.k = -1

    def update(self, node, k: int) -> None:
        """Set the fault state of tick k's readings in `node` (the plant node's `node` record);
        once per tick, however often the node's call for it is made."""
        if not self.lo <= k < self.hi or k == self.k:
            return
        self.k = k
        for f, i, a, b, draws, book in self.items:
            if not a <= k < b:
                if k == b:
                    node["sf_mode"][i] = SF_NONE
                continue
            book.seen += 1
            on = (f.count is None or book.affected < f.count) and draws.draw(k, 0)
            kind = f.kind
            if on and kind == "intermittent":
                on = (k - a) % (f.params["on_ms"] + f.params["off_ms"]) // TICK_MS >= f.params["on_ms"] // TICK_MS
            if not on:
                node["sf_mode"][i] = SF_NONE
                continue
            book.hit(k)
            if kind == "stuck":
                if node["sf_mode"][i] != SF_VALUE:
                    node["sf_mode"][i] = SF_VALUE
                    v = f.params["value"]
                    if book.affected == 1:
                        node["sf_value"][i] = math.nan if v is None else v
            elif kind in ("dropout", "intermittent"):
                node["sf_mode"][i] = SF_VALUE
                node["sf_value"][i] = f.params.get("value", 0.0) or 0.0
            else:
                node["sf_mode"][i] = SF_AFFINE
                node["sf_gain"][i] = f.params["value"] if kind == "gain" else 1.0
                if kind == "offset":
                    node["sf_offset"][i] = f.params["value"]
                elif kind == "noise":
                    node["sf_offset"][i] = f.params["sigma"] * float(draws.rng(k, 0).standard_normal())
                else:
                    node["sf_offset"][i] = 0.0


def node_faults(faults, node: str):
    """The pause and kill faults of `node`, in file order."""
    return [f for f in faults if f.target_class == NODE and f.kind in ("pause", "kill") and f.target[0] == node]


def sender_node(matrix, f) -> str | None:
    """The node that sends a frame or signal fault's (first) message."""
    if f.target_class not in (FRAME, SIGNAL):
        return None
    return NODE_OF_SENDER.get(matrix.messages[f.target[0]].sender)
