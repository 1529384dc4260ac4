"""A node's CAN ports on the Python side, built from the checked matrix.

The work on a frame (E2E check, decode, encode, protection, counts) is compiled and runs in the
node's one call per tick (hil.nodes.steps) on the port tables and states kept in the node's
state array `st`. What is left here is what a raw python-can program does: a received frame's
bytes go into the state's receive buffer (`Ports.push`), and each sent message is one reusable
`can.Message` whose bytes are copied from the state before `bus.send` (`Ports.send`). Every
port's id, length and cycle time (`period_ticks`, which the nodes obey) come from
`hil.can.dbc.CanMatrix`; the record field of each signal from the interface table
(hil.can.interface, bound in hil.nodes.steps).
"""
from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from blocks.codes import TICK_MS
from hil.can.framecodec import rx_counts, signal_names, tx_counts
from hil.can.interface import INTERFACE
from hil.nodes.steps import MAX_RX, PLANT_TX, RX_ENTRY, TCU_TX, TX_SHIFT, rx_offset, tx_offsets

__all__ = ["PLANT_TX", "TCU_TX", "Ports", "TxPort"]


@dataclass
class TxPort:
    """A sent message: its id, its reusable frame and where its bytes are in the node state."""

    name: str
    frame_id: int
    period_ticks: int
    msg: can.Message
    start: int
    stop: int


class Ports:
    """The ports of one node over its state `st` (hil.nodes.steps.*_node_state)."""

    def __init__(self, matrix, st, tx_names, rx_names, flush):
        self.matrix = matrix
        self.st = st
        self.tx_names = tuple(tx_names)
        self.rx_names = tuple(rx_names)
        self.mem = memoryview(st.view(np.uint8))
        self.rx_off = rx_offset(st)
        self.flush = flush  # checks the buffered frames when the buffer is full (compiled)
        self.tx = {}
        for name, off in zip(tx_names, tx_offsets(st)):
            spec = matrix.messages[name]
            msg = can.Message(arbitration_id=spec.frame_id, data=bytearray(spec.length), is_extended_id=False)
            self.tx[name] = TxPort(name, spec.frame_id, max(1, spec.cycle_ms // TICK_MS), msg, off, off + spec.length)
        self._tx_seq = tuple((1 << (TX_SHIFT + i), p.msg, p.start, p.stop) for i, p in enumerate(self.tx.values()))
        self.rx_slot = {matrix.messages[n].frame_id: i for i, n in enumerate(rx_names)}
        self.n_rx = 0

    def push(self, slot: int, data) -> None:
        """Put a received frame's bytes into the receive buffer (checked by the next call)."""
        n = self.n_rx
        if n == MAX_RX:
            self.flush(n)
            n = 0
        mem = self.mem
        o = self.rx_off + n * RX_ENTRY
        size = len(data)
        mem[o] = slot
        if size > 8:  # the length goes in as sent (the check counts it), the bytes up to 8
            mem[o + 1] = size if size < 256 else 255
            data = data[:8]
            size = 8
        else:
            mem[o + 1] = size
        mem[o + 2:o + 2 + size] = data
        self.n_rx = n + 1

    def send(self, bus, mask: int, order=None) -> None:
        """Send the frames whose bits are set in `mask` (returned by the compiled call), in
        port order or in `order` (port indices)."""
        mem = self.mem
        seq = self._tx_seq if order is None else order
        for bit, msg, a, b in seq:
            if mask & bit:
                msg.data[:] = mem[a:b]
                bus.send(msg)

    def sequence(self, indices):
        """A send order (for `send`) of the ports at `indices`."""
        return tuple(self._tx_seq[i] for i in indices)

    def counts(self) -> dict:
        """Frames sent and received per message with every E2E error count."""
        s = self.st[0]
        out = {}
        for i, name in enumerate(self.tx_names):
            tx = s["tx"][i]
            names = signal_names(self.matrix, name, _order(name))
            out[name] = {"sent": int(tx["n_sent"]), **tx_counts(names, tx)}
        for i, name in enumerate(self.rx_names):
            out[name] = rx_counts(s["rx"][i])
        return out


def _order(name):
    return tuple(s.name for s in INTERFACE[name].signals)
