"""The PLANT node: the HIL simulator and time master.

Every tick k it (1) steps the driver, (2) publishes the sensor frames PLANT_Speeds and
PLANT_Actuation (and DRIVER at its DBC period), (3) waits for the TCU's TCU_Command (lock-step:
until it comes; real-time: until the next deadline), (4) applies the latest good command
(zero-order hold) and integrates tick k. It emulates the sensors, the clutch actuator, the
engine ECU and the driver; it never reads the TCU's internals.

Safe behaviour when the command is missing or bad (documented in docs/hil.md): a bad frame
(CRC, counter, length) is counted and dropped; the last good command is held; once TCU_Command
is not valid (its E2E state machine INVALID, or timed out: hil.can.e2esm, E2ETimeoutTime) the
emulated engine ECU drops the TCU's torque request to 0 N m and the synchronizer torque to 0, while the clutch actuator and the gearbox hold their
positions (a real actuator holds on loss of its command).

Per tick, Python receives and sends the frames; the rest, (4) and (1)-(2) of the next tick, is
one compiled call (hil.nodes.steps.plant_node_tick), made when the reply arrives.
"""
from __future__ import annotations

import time

import numpy as np

from blocks.detectors import DET_FOREIGN
from hil.can.bus import echoes_own_frames
from hil.nodes.ports import PLANT_TX, Ports
from hil.nodes.steps import (
    COMMAND_DTYPE,
    NEXT_REPLIED,
    P_COMMAND,
    PLANT_RX,
    TICK_DONE,
    plant_node_begin,
    plant_node_rx,
    plant_node_state,
    plant_node_tick,
)
from hil.sim.signals import SIGNALS_DTYPE

__all__ = ["COMMAND_DTYPE", "PLANT_RX", "PlantNode"]


class PlantNode:
    def __init__(self, matrix, bus, side, n_ticks: int):
        self.bus = bus
        self.n_ticks = n_ticks
        self.st = plant_node_state(matrix, side, n_ticks)
        s = self.st[0]
        # the records now live in the node state: `side` shows them there
        side.plant_p, side.plant_dw, side.plant_u, side.plant_y = s["pp"], s["pdw"], s["pu"], s["py"]
        side.drv_p, side.drv_dw, side.drv_y = s["dp"], s["ddw"], s["dy"]
        self.side = side
        self.cmd = s["cmd"]
        self.ports = Ports(matrix, self.st, PLANT_TX, PLANT_RX, lambda n: plant_node_rx(self.st, n, self.k))
        self.tx = self.ports.tx
        self._rx_slot = self.ports.rx_slot
        # a frame of an id outside the receive ports is foreign (the DBC is the whole bus:
        # blocks.detectors.DET_FOREIGN), the node's own ids included, which another node must
        # not send; except on a bus that hands the node its own frames back (udp_multicast),
        # where those are its echoes
        self._echoes = echoes_own_frames(bus)
        self._own_ids = frozenset(p.frame_id for p in self.ports.tx.values()) if self._echoes else frozenset()
        self.sig = np.zeros(n_ticks, SIGNALS_DTYPE)
        # index of the TCU step whose command is applied at each tick (from the alive counter)
        self.cmd_step = np.full(n_ticks, -1, np.int64)
        self.rtt_s = np.full(n_ticks, np.nan)
        self.n_unknown = 0
        self.k = 0
        self._t_pub = 0.0
        self._rtt_k = -1
        self._drains = False  # empty the receive queue every tick (lock_step)
        self._node = s["node"]
        self.injector = None  # hil.nodes.inject.Injector, if the scenario has faults on this node
        self.fault_table = None
        self.sensor_faults = None  # hil.nodes.inject.SensorFaults
        self._warm_up()
        self._r = plant_node_begin(self.st)  # the frames of tick 0

    def _warm_up(self) -> None:
        """Load the compiled calls before the first tick (a real-time run's first deadline
        must not wait for the numba cache), on a scratch copy so the state is untouched."""
        scratch = self.st.copy()
        plant_node_begin(scratch)
        plant_node_rx(scratch, 0, 0)
        plant_node_tick(scratch, 0, 0, 1, np.zeros(1, SIGNALS_DTYPE), np.zeros(1, np.int64))

    @property
    def n_late(self) -> int:
        return int(self.st[0]["node"]["n_late"])

    @property
    def n_safe_ticks(self) -> int:
        return int(self.st[0]["node"]["n_safe_ticks"])

    # -- one tick, in three parts (the runner interleaves them with the TCU on a virtual bus)

    def publish(self, k: int) -> None:
        """The sensor frames of tick k (encoded by the last compiled call)."""
        self._t_pub = time.perf_counter()
        if self.injector is None:
            self.ports.send(self.bus, self._r)
        else:
            self.injector.send(self.bus, self._r, None, k)

    def _tick(self, k: int, no_reply: int) -> bool:
        if self.sensor_faults is not None:
            self.sensor_faults.update(self._node, k + 1)  # the readings this call takes for tick k + 1
        r = plant_node_tick(self.st, self.ports.n_rx, k, no_reply, self.sig, self.cmd_step)
        self.ports.n_rx = 0
        if r & TICK_DONE:
            self._r = r
            return True
        return False

    def _buffer(self, msg) -> int:
        """Put a received frame into the receive buffer; returns its port (-1: not ours)."""
        slot = self._rx_slot.get(msg.arbitration_id)
        if slot is None:
            self.n_unknown += 1
            if msg.arbitration_id not in self._own_ids:
                self._node["det_events"] |= DET_FOREIGN  # logged with this tick's word
            return -1
        self.ports.push(slot, msg.data)
        return slot

    def _drain(self) -> None:
        """Buffer every frame waiting, for the next call, as an ECU empties its receive FIFO
        every task: a sender faster than its cycle is then seen at its rate (the rate check,
        hil.can.framecodec.rx_rate), not as a growing backlog of stale commands."""
        recv = self.bus.recv
        msg = recv(timeout=0.0)
        while msg is not None:
            self._buffer(msg)
            msg = recv(timeout=0.0)

    def lock_step(self) -> None:
        """The plant waits for each tick's reply (hil.nodes.runner lockstep mode): a command
        comes from a TCU step no later than the tick it arrives in, and the receive queue is
        emptied every tick (`_drain`). Not in real time: there the TCU's own clock may run a
        few ticks ahead, and frames checked as they come would be logged at plant ticks before
        the TCU tick a fault report counts from (measured: a bit flip's CRC errors logged 1-3
        ticks before the first flipped frame's TCU tick); there the plant takes one reply a
        tick, as before, and the rate check sees a faster TCU_Command only once its backlog
        is received."""
        self._node["max_lead"] = 0
        self._drains = True

    def handle(self, msg, k: int) -> bool:
        """Buffer a received frame; if it is a TCU_Command (good or bad), make the compiled
        call, which integrates tick k if the TCU has answered it. True if it did."""
        if self._buffer(msg) != P_COMMAND:
            return False
        if self._rtt_k != k and k < self.n_ticks:
            self._rtt_k = k
            self.rtt_s[k] = time.perf_counter() - self._t_pub
        return self._tick(k, 0)

    def await_command(self, k: int, timeout_s: float) -> bool:
        """Receive until the TCU's reply to tick k arrives (then tick k is integrated) or
        `timeout_s` passes. True if it came."""
        if self._r & NEXT_REPLIED:  # answered already (the alive counter ran ahead)
            if self._drains:
                self._drain()
            return self._tick(k, 0)
        recv = self.bus.recv
        deadline = time.perf_counter() + timeout_s
        msg = recv(timeout=timeout_s)
        while msg is not None:
            if self.handle(msg, k):
                if self._drains:
                    self._drain()
                return True
            msg = recv(timeout=max(0.0, deadline - time.perf_counter()))
        return False

    def apply_and_step(self, k: int, got_reply: bool) -> None:
        """Without a reply: apply the last good command (or the safe fallback), record row k,
        integrate tick k (with a reply await_command did it)."""
        if not got_reply:
            self._tick(k, 1)
        self.k = k + 1

    def install_faults(self, faults, matrix, table=None, own_process: bool = False) -> None:
        """Inject `faults` (hil.sim.faults) that act on this node's frames and sensors; what
        they did goes into `table` (hil.nodes.inject.fault_table)."""
        from hil.nodes.inject import Injector, SensorFaults, fault_table

        self.fault_table = fault_table(len(faults)) if table is None else table
        inj = Injector(faults, matrix, "plant", self.ports, self.n_ticks, self.fault_table, own_process)
        self.injector = inj if inj.active else None
        if self._echoes:
            self._own_ids |= {m.arbitration_id for _, _, _, m, _ in inj.floods}  # its own flood's echoes
        sf = SensorFaults(faults, self.n_ticks, self.fault_table)
        self.sensor_faults = sf if sf.items else None

    def fault_results(self) -> list[dict]:
        """What each fault did here (hil.nodes.inject)."""
        from hil.nodes.inject import table_results

        return table_results(self.fault_table)

    def withheld(self) -> int:
        """Frames counted as sent that the faults kept off the bus (minus those they added)."""
        from hil.nodes.inject import withheld

        return withheld(self.fault_table) if self.fault_table is not None else 0

    def counts(self) -> dict:
        return self.ports.counts()
