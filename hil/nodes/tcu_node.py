"""The TCU node: the controller under test, behind its CAN ports.

It steps once per plant tick: on the PLANT_Actuation frame (the last sensor frame of a tick,
good or bad: a corrupted frame still marks a tick), or, when that frame was lost, on the next
tick's PLANT_Speeds (so that its step count stays the plant's tick count), and replies with
TCU_Command; TCU_Status goes out
at its DBC period. Its inputs come only from the frames: every port checks counter, CRC, length
and timeout, and `inputs_valid` is 0 unless every input is fresh and good, which sends the
controller to its SAFE phase (docs/controller.md). Its time is its own step count (1 ms each).

Python buffers the frames of a tick and sends the replies; the checks, the decode, the step,
the log and the encoding of the replies are one compiled call per step
(hil.nodes.steps.tcu_node_tick).
"""
from __future__ import annotations

import time

import numpy as np

from blocks.detectors import DET_FOREIGN
from hil.can.bus import echoes_own_frames
from hil.nodes.ports import TCU_TX, Ports
from hil.nodes.steps import (
    LOG_DTYPE,
    T_ACTUATION,
    T_COMMAND,
    T_SPEEDS,
    T_STATUS,
    TCU_RX,
    tcu_node_rx,
    tcu_node_state,
    tcu_node_tick,
)

__all__ = ["LOG_DTYPE", "TCU_RX", "TRIGGER", "TcuNode"]

TRIGGER = "PLANT_Actuation"
# the TCU's own clock steps once this many ticks passed without a step (hil.nodes.tcu_node.serve)
OWN_CLOCK_SLACK = 1.5
STATUS_DTYPE = np.dtype([("gear", np.int64), ("phase", np.int64), ("target_gear", np.int64),
                         ("x_kiss_est_mm", np.float64), ("fault_flags", np.int64), ("shift_count", np.int64),
                         ("status_flags", np.int64)])


class TcuNode:
    def __init__(self, matrix, bus, side, max_steps: int):
        self.bus = bus
        self.st = tcu_node_state(matrix, side)
        s = self.st[0]
        # the records now live in the node state: `side` shows them there (a reset of
        # side.tcu_* before the first step, as `amt-hil node tcu` does, reaches the node)
        side.tcu_p, side.tcu_dw, side.tcu_u, side.tcu_y = s["tp"], s["tdw"], s["tu"], s["ty"]
        self.side = side
        self.ports = Ports(matrix, self.st, TCU_TX, TCU_RX, lambda n: tcu_node_rx(self.st, n))
        self.tx = self.ports.tx
        self._rx_slot = self.ports.rx_slot
        # a frame of an id outside the receive ports is foreign (the DBC is the whole bus:
        # blocks.detectors.DET_FOREIGN), the node's own ids included, which another node must
        # not send; except on a bus that hands the node its own frames back (udp_multicast),
        # where those are its echoes
        self._echoes = echoes_own_frames(bus)
        self._own_ids = frozenset(p.frame_id for p in self.ports.tx.values()) if self._echoes else frozenset()
        self._send_order = self.ports.sequence((T_STATUS, T_COMMAND))  # the command last: the plant starts its next tick on it
        self.trigger_id = matrix.messages[TRIGGER].frame_id
        self.speeds_id = matrix.messages[TCU_RX[T_SPEEDS]].frame_id
        assert TCU_RX[T_ACTUATION] == TRIGGER
        self._tick_open = False  # a tick's first sensor frame came, its trigger not yet
        self._init_tick_counters(matrix)
        self._frames = 0  # frames handled since the last own_tick
        self.n_own_steps = 0  # steps made by the TCU's own clock (no frame came)
        self.last_frame_step = -1  # the last step made on a plant frame
        self.log = np.zeros(max_steps, LOG_DTYPE)
        self.max_steps = max_steps
        self.injector = None  # hil.nodes.inject.Injector, if the scenario has faults on this node
        self.fault_table = None
        self.j = 0
        self.n_unknown = 0
        # load the compiled call before the first tick, on a scratch copy of the state
        tcu_node_tick(self.st.copy(), 0, np.zeros(0, LOG_DTYPE))
        tcu_node_rx(self.st.copy(), 0)

    @property
    def n_invalid_steps(self) -> int:
        return int(self.st[0]["node"]["n_invalid_steps"])

    @property
    def shift_count(self) -> int:
        return int(self.st[0]["node"]["shift_count"])

    def step(self) -> None:
        """One controller step on the latest good inputs; sends TCU_Status (at its period)
        and TCU_Command."""
        ports = self.ports
        if self._ctr_next >= 0:
            self._ctr_next = (self._ctr_next + 1) % self._ctr_mod
        mask = tcu_node_tick(self.st, ports.n_rx, self.log)
        ports.n_rx = 0
        self._tick_open = False
        if self.injector is None:
            ports.send(self.bus, mask, self._send_order)
        else:
            self.injector.send(self.bus, mask, self._send_order, self.j)
        self.j += 1

    def _handle(self, msg) -> int:
        """Buffer a received frame; step on a tick's trigger (or on the next tick's first frame
        when the trigger was lost). Returns the steps made."""
        slot = self._rx_slot.get(msg.arbitration_id)
        if slot is None:
            self.n_unknown += 1
            if msg.arbitration_id not in self._own_ids:
                self.st[0]["node"]["det_events"] |= DET_FOREIGN  # logged with the next step's word
            return 0
        self._frames += 1
        data = msg.data
        at = self._ctr_at[slot]
        steps = 0 if at is None else self._catch_up(slot, at, data)
        if slot == T_SPEEDS:
            if self._tick_open:  # the last tick's trigger was lost: step for that tick first
                self.step()
                steps += 1
            self._tick_open = True
        self.ports.push(slot, data)
        if slot == T_ACTUATION:
            self.step()
            steps += 1
        if steps:
            self.last_frame_step = self.j - 1
        return steps

    def _init_tick_counters(self, matrix) -> None:
        """Which plant tick a sensor frame belongs to, from its alive counter: PLANT_Speeds and
        PLANT_Actuation are sent every tick, so their counters count the plant's ticks (modulo
        their profile's). Used only when both messages are 1-tick messages of one modulus.
        `_ctr_at[slot]`: (byte, shift) of a counted port's counter, None for the others."""
        specs = [matrix.messages[TCU_RX[i]] for i in (T_SPEEDS, T_ACTUATION)]
        e2e = [sp.e2e for sp in specs]
        self._ctr_at = [None] * len(TCU_RX)
        if all(sp.cycle_ms == 1 for sp in specs) and len({(c.counter_modulo, c.max_delta_counter) for c in e2e}) == 1:
            for slot, c in zip((T_SPEEDS, T_ACTUATION), e2e):
                self._ctr_at[slot] = (c.counter_bit // 8, c.counter_bit % 8)
            self._ctr_mod = e2e[0].counter_modulo
            self._ctr_max_delta = e2e[0].max_delta_counter
        self._last_ctr = [-1] * len(TCU_RX)
        self._ctr_next = -1  # the counter of the tick of the next step (-1: no frame yet)

    def _catch_up(self, slot, at, data) -> int:
        """Steps for the ticks whose every sensor frame was lost, before a frame of a later tick
        is handled: without them a lost trigger followed by a lost PLANT_Speeds would leave the
        TCU a step behind the plant for good. A counter is trusted only when it advanced by
        1..E2EMaxDeltaCounter since the same message's last frame (not a frozen, jumping or
        corrupted one; the E2E check still judges the frame). Returns the steps made."""
        byte, shift = at
        if len(data) <= byte:
            return 0
        c = (data[byte] >> shift) & 0x0F
        last = self._last_ctr[slot]
        self._last_ctr[slot] = c
        nxt = self._ctr_next
        if nxt < 0:
            self._ctr_next = c
            return 0
        m = self._ctr_mod
        ahead = (c - nxt) % m
        if ahead == 0 or last < 0:  # the tick expected (the common case), or no history yet
            return 0
        d = self._ctr_max_delta
        if not 1 <= (c - last) % m <= d or ahead > d:
            return 0
        for _ in range(ahead):
            self.step()
        self._tick_open = False
        return ahead

    def own_tick(self) -> int:
        """The TCU's own clock, one tick of it (the one-process path calls it once per plant
        tick): if no frame came since the last call, step anyway, so that a silent plant is
        seen (its messages' NONEWDATA and timeouts) and the TCU goes safe. Returns the steps."""
        quiet = self._frames == 0
        self._frames = 0
        if quiet and self.j > 0:
            self._own_step()
            return 1
        return 0

    def _own_step(self) -> None:
        self.n_own_steps += 1
        self.step()

    def poll(self, timeout_s: float = 0.0) -> int:
        """Handle every frame waiting (the first wait up to `timeout_s`); step on each trigger.
        Returns the number of steps made."""
        steps = 0
        recv = self.bus.recv
        msg = recv(timeout=timeout_s)
        while msg is not None:
            steps += self._handle(msg)
            msg = recv(timeout=0.0)
        return steps

    def serve(self, stopped, idle_s: float, until_step: int = -1, own_clock_s: float = 0.0) -> str:
        """The node's loop in a process of its own: block in recv and handle each frame as it
        comes, as a raw python-can program does, and look at `stopped()` only when the bus has
        been quiet for `idle_s`. Returns "stopped", or "step" once `until_step` (>= 0) steps
        are made (the supervision tests' fault injection).

        `own_clock_s` > 0 (real time: the tick): the TCU's own watchdog clock. Once it has made
        its first step, a step is also made whenever `OWN_CLOCK_SLACK` ticks pass without one,
        and then every tick while the bus stays quiet, so a silent or dead plant is seen (its
        messages' NONEWDATA, E2E state machine and timeouts) and the TCU goes safe. The slack
        keeps the clock out of the way while the plant's frames come: a step on a trigger
        moves the next own step a slack later."""
        recv = self.bus.recv
        handle = self._handle
        own = self._own_ids
        clock = time.perf_counter
        slack = OWN_CLOCK_SLACK * own_clock_s
        next_own = float("inf")
        last_frame = clock()
        while True:
            timeout = idle_s if next_own == float("inf") else max(0.0, min(idle_s, next_own - clock()))
            msg = recv(timeout=timeout)
            now = clock()
            if msg is None:
                if now >= next_own:
                    self._own_step()
                    next_own += own_clock_s
                    if next_own < now:  # a descheduled process catches up one tick at a time
                        next_own = now + own_clock_s
                    if 0 <= until_step <= self.j:
                        return "step"
                if now - last_frame >= idle_s and stopped():
                    return "stopped"
                continue
            # only the others' frames are the bus's activity: on a bus that echoes its senders
            # (udp_multicast) the TCU's own frames, sent every tick by its own clock, would
            # keep a bus the plant has left looking busy for ever
            if msg.arbitration_id not in own:
                last_frame = now
            steps = handle(msg)
            if steps and own_clock_s > 0:
                next_own = now + slack
            if steps and 0 <= until_step <= self.j:
                return "step"

    def install_faults(self, faults, matrix, n_ticks: int, table=None, own_process: bool = False) -> None:
        """Inject `faults` (hil.sim.faults) that act on this node's frames; what they did goes
        into `table` (hil.nodes.inject.fault_table)."""
        from hil.nodes.inject import Injector, fault_table

        self.fault_table = fault_table(len(faults)) if table is None else table
        inj = Injector(faults, matrix, "tcu", self.ports, n_ticks, self.fault_table, own_process)
        self.injector = inj if inj.active else None
        if self._echoes:
            self._own_ids |= {m.arbitration_id for _, _, _, m, _ in inj.floods}  # its own flood's echoes

    def fault_results(self) -> list[dict]:
        from hil.nodes.inject import table_results

        return table_results(self.fault_table)

    def withheld(self) -> int:
        """Frames counted as sent that the faults kept off the bus (minus those they added)."""
        from hil.nodes.inject import withheld

        return withheld(self.fault_table) if self.fault_table is not None else 0

    def counts(self) -> dict:
        return self.ports.counts()

    def overflows(self) -> dict | None:
        """A fixed-point TCU's saturating stores so far (controller.fixedrecords.overflow_counts);
        None for a float TCU."""
        if self.side.variant != "fixed":
            return None
        from controller.fixedrecords import overflow_counts

        s = self.st[0]
        return overflow_counts({"dw": s["tdw"], "u": s["tu"], "y": s["ty"]})
