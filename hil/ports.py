"""A node's CAN ports: one per message it sends or receives, built from the DBC at start-up.

A `TxPort` encodes values with the DBC-derived codec and protects the frame (counter + CRC); an
`RxPort` checks counter, CRC, length and timeout of each frame (hil.e2e.E2EReceiver) and only
then decodes it; a bad frame is counted and its data never used. `period_ticks` is the
message's `GenMsgCycleTime` in ticks: the nodes obey it.

BINDING says which record field feeds or receives each DBC signal. It holds names only; the
layout (bits, scale, offset, range) stays in the DBC.
"""
from __future__ import annotations

import can

from hil.codec import MessageCodec
from hil.e2e import USABLE, E2EReceiver, E2ESender, E2EStatus, e2e_config

TICK_MS = 1

# message -> ((DBC signal, record field), ...)
BINDING = {
    "PLANT_Speeds": (("EngineSpeed", "w_e_meas_rad_s"), ("ClutchSpeed", "w_c_meas_rad_s"), ("WheelSpeed", "w_w_meas_rad_s")),
    "PLANT_Actuation": (("BearingPosition", "x_c_meas_mm"), ("EngineTorqueEst", "T_e_est_nm"),
                        ("GearEngaged", "gear_meas"), ("PlantFlags", "plant_flags")),
    "DRIVER": (("AccelPedal", "pedal"), ("GearRequest", "gear_request")),
    "TCU_Command": (("EngineTorqueReq", "T_e_ref_nm"), ("BearingPositionReq", "x_c_ref_mm"),
                    ("SyncTorqueReq", "T_s_ref_nm"), ("GearCmd", "gear_cmd"), ("Phase", "phase")),
    "TCU_Status": (("Gear", "gear"), ("Phase", "phase"), ("TargetGear", "target_gear"),
                   ("KissPointEst", "x_kiss_est_mm"), ("FaultFlags", "fault_flags"),
                   ("ShiftCount", "shift_count"), ("StatusFlags", "status_flags")),
}
# send order within a tick: PLANT_Speeds opens the tick, PLANT_Actuation (the TCU's trigger) closes it
PLANT_TX = ("PLANT_Speeds", "DRIVER", "PLANT_Actuation")
TCU_TX = ("TCU_Command", "TCU_Status")


class _Port:
    def __init__(self, db, name: str, where: str = ""):
        msg = db.get_message_by_name(name)
        self.name = name
        self.frame_id = msg.frame_id
        self.codec = MessageCodec(msg, where=where)
        self.e2e = e2e_config(msg, db.dbc, where=where)
        self.period_ticks = max(1, int(round((msg.cycle_time or TICK_MS) / TICK_MS)))
        bound = dict(BINDING[name])
        self.fields = tuple(bound[n] for n in self.codec.names)


class TxPort(_Port):
    def __init__(self, db, name, where=""):
        super().__init__(db, name, where)
        self.sender = E2ESender(self.e2e)
        self.corrupt_next = False  # fault injection: send the next frame with a wrong CRC

    def frame(self, values) -> can.Message:
        """A protected frame of `values` (sequence in codec order, or mapping by signal name)."""
        data = self.sender.protect(self.codec.encode(values))
        if self.corrupt_next:
            data[0] ^= 0xFF
            self.corrupt_next = False
        return can.Message(arbitration_id=self.frame_id, data=data, is_extended_id=False)

    def frame_from(self, record) -> can.Message:
        return self.frame([record[f] for f in self.fields])


class RxPort(_Port):
    def __init__(self, db, name, where=""):
        super().__init__(db, name, where)
        self.receiver = E2EReceiver(self.e2e)
        self.values = None  # last usable decoded values, codec order
        self.n_fresh = 0  # usable frames since the consumer last looked
        self.last_status = E2EStatus.INITIAL

    def accept(self, data, tick_ms: int) -> bool:
        """Check a received frame; decode it only if usable. Returns True if its data is new."""
        status = self.receiver.check(data, tick_ms)
        self.last_status = status
        if status in USABLE:
            self.values = self.codec.decode(data)
            self.n_fresh += 1
            return True
        return False

    def valid(self, tick_ms: int) -> bool:
        """Usable data and not timed out at `tick_ms`."""
        self.receiver.poll(tick_ms)
        return self.values is not None and not self.receiver.timed_out

    def store(self, record) -> None:
        """Write the last usable values into the bound fields that `record` has."""
        if self.values is None:
            return
        names = record.dtype.names
        for f, v in zip(self.fields, self.values):
            if f in names:
                record[f] = v


def rx_ports(db, names, where=""):
    return {p.frame_id: p for p in (RxPort(db, n, where) for n in names)}


def tx_ports(db, names, where=""):
    return {n: TxPort(db, n, where) for n in names}


def port_counts(tx: dict, rx: dict) -> dict:
    """Frames sent and received per message with every E2E error count."""
    out = {}
    for port in tx.values():
        out[port.name] = {"sent": port.sender.n_sent, **port.codec.counts()}
    for port in rx.values():
        r = port.receiver
        out[port.name] = {
            "received": r.n_frames, "ok": r.n_ok + r.n_initial + r.n_some_lost, "lost": r.n_lost,
            "repeated": r.n_repeated, "wrong_sequence": r.n_wrong_sequence, "crc_errors": r.n_wrong_crc,
            "bad_length": r.n_bad_length, "timeouts": r.n_timeouts,
        }
    return out
