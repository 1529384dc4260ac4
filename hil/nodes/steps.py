"""The compiled calls of the HIL nodes: one per node per tick.

Between receiving its frames and sending its frames, a node does everything in one jitted
call on payload bytes: the E2E check and decode of what came in (hil.can.framecodec, tables
built from the DBC), the bookkeeping of counters, timeouts and faults, the model step, and the
encode and E2E protection of what goes out. Python only moves bytes between python-can and
the node's state (`st`, one structured array holding every record of the node: the blocks'
P/DW/U/Y, the ports' tables and E2E states, the receive buffer and the node's counters), so a
node does per tick what a raw python-can program does, plus this one call (bench/RESULTS.md).

- `plant_node_tick(st, n_rx, k, no_reply, sig, cmd_step)`: check the `n_rx` buffered frames
  (TCU_Command, TCU_Status); when the TCU has answered tick k (or `no_reply`: the wait is
  over without it), apply the latest good command or the timeout fallback, record row k,
  integrate tick k, then step the driver and encode the sensor frames of tick k + 1. Returns
  TICK_DONE | the frames of tick k + 1 to send (bit TX_SHIFT + port) | NEXT_REPLIED, or 0 when
  tick k is still waiting for its reply.
- `tcu_node_tick(st, n_rx, log)`: check the buffered sensor frames, step the controller on the
  latest good inputs (`inputs_valid` 0 unless every input is fresh), log the step, encode
  TCU_Status (at its period) and TCU_Command. Returns the frames to send (bit TX_SHIFT + port).

The record fields each signal carries are written out below in the interface table's order
(hil.can.interface); `check_bindings` compares the two when a node is built.
"""
from __future__ import annotations

import numpy as np

from blocks.codes import SAFE, TICK_MS
from blocks.detectors import (
    DET_TCU_GEAR,
    E2E_BLOCK,
    E2E_COUNTER,
    E2E_CRC,
    E2E_INVALID,
    E2E_LENGTH,
    E2E_LOST,
    E2E_RATE,
    E2E_TIMEOUT,
)
from blocks.jit import njit
from controller.precision import as_float, nested_record, q_fields
from controller.status import (
    FLT_GEAR_MISMATCH,
    FLT_INPUT_IMPLAUSIBLE,
    FLT_SAFE_LATCHED,
    ST_REFUSED_BUSY,
    ST_REFUSED_GEAR,
    ST_REFUSED_SPEED,
)
from controller.tcu import tcu_step
from hil.can.codec import CodecError
from hil.can.e2e import FAULT_GEAR_MISMATCH, FAULT_IMPLAUSIBLE, FAULT_SAFE_MODE, STATUS_REFUSED
from hil.can.e2esm import SM_INVALID
from hil.can.framecodec import (
    FRAME_TAB,
    RX_STATE,
    ST_BADLENGTH,
    ST_INITIAL,
    ST_OK,
    ST_OKSOMELOST,
    ST_REPEATED,
    ST_WRONGCRC,
    ST_WRONGSEQUENCE,
    TX_STATE,
    frame_table,
    rx_check,
    rx_fault_flags,
    rx_rate,
    rx_state,
    rx_tick,
    rx_valid,
    sm_usable,
    tx_frame,
    tx_state,
)
from hil.can.interface import INTERFACE
from hil.can.qscale import q_scaling
from hil.nodes.tcuio import received, send
from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_records, record_plant, run_ticks
from hil.sim.rig import build_rig
from hil.sim.scenario import load_scenario
from hil.sim.signals import SIGNALS_DTYPE
from plant.driver import driver_step
from plant.plant import ST_DISENGAGE_REFUSED, ST_ENGAGE_BLOCKED, ST_STALLED, plant_step

# ports of each node, in the order of their tables in the node state
PLANT_TX = ("PLANT_Speeds", "DRIVER", "PLANT_Actuation")  # also the send order within a tick
PLANT_RX = ("TCU_Command", "TCU_Status")
TCU_RX = ("PLANT_Speeds", "PLANT_Actuation", "DRIVER")
TCU_TX = ("TCU_Command", "TCU_Status")  # sent TCU_Status first, TCU_Command last
P_SPEEDS, P_DRIVER, P_ACTUATION = 0, 1, 2
P_COMMAND, P_STATUS = 0, 1
T_SPEEDS, T_ACTUATION, T_DRIVER = 0, 1, 2
T_COMMAND, T_STATUS = 0, 1

# what the compiled code below reads or writes for each signal, in the interface table's order
BINDINGS = {
    "PLANT_Speeds": ("w_e_meas_rad_s", "w_c_meas_rad_s", "w_w_meas_rad_s"),
    "PLANT_Actuation": ("x_c_meas_mm", "T_e_est_nm", "gear_meas", "plant_flags"),
    "DRIVER": ("pedal", "gear_request"),
    "TCU_Command": ("T_e_ref_nm", "x_c_ref_mm", "T_s_ref_nm", "gear_cmd", "phase"),
    "TCU_Status": ("gear", "phase", "target_gear", "x_kiss_est_mm", "fault_flags", "shift_count", "status_flags"),
}

MAX_RX = 16  # frames buffered between two compiled calls (Python flushes a full buffer)
RX_ENTRY = 10  # bytes per buffered frame: port index, length, 8 data bytes
TICK_DONE = 1
NEXT_REPLIED = 2
TX_SHIFT = 8

COMMAND_DTYPE = np.dtype([("T_e_ref_nm", np.float64), ("x_c_ref_mm", np.float64), ("T_s_ref_nm", np.float64),
                          ("gear_cmd", np.int64), ("phase", np.int64)])
PLANT_NODE_DTYPE = np.dtype([
    ("k", np.int64), ("n_ticks", np.int64), ("cmd_index", np.int64), ("last_counter", np.int64),
    ("n_bad_since_good", np.int64), ("n_late", np.int64), ("n_safe_ticks", np.int64),
    # how far the TCU step a command comes from may be ahead of the plant's tick: 0 in lock-step
    # (the TCU steps only on the plant's frames, so more commands than ticks are a sender too
    # fast, not a TCU ahead); unbounded in real time, where the TCU's own clock may run ahead
    ("max_lead", np.int64),
    ("tx_period", np.int64, (len(PLANT_TX),)),
    ("det_events", np.int64),  # E2E detector events (blocks.detectors) since the last logged tick
    # sensor faults (hil.nodes.inject.SensorFaults writes them per tick while one acts), per
    # sensor in hil.sim.faults.SENSORS order: mode SF_NONE, SF_VALUE (reading := sf_value; NaN:
    # latch the first reading) or SF_AFFINE (reading := sf_gain * reading + sf_offset)
    ("sf_mode", np.int64, (4,)), ("sf_value", np.float64, (4,)), ("sf_gain", np.float64, (4,)),
    ("sf_offset", np.float64, (4,)),
])
SF_NONE, SF_VALUE, SF_AFFINE = 0, 1, 2
# the TCU node's log, one row per step (merged into the run's signals by the runner)
LOG_DTYPE = np.dtype([("phase", np.int64), ("target_gear", np.int64), ("w_e_ref", np.float64),
                      ("w_c_ref", np.float64), ("T_c_hat", np.float64), ("x_kiss_est", np.float64),
                      ("tcu_status", np.int64), ("inputs_valid", np.int64), ("fault_flags", np.int64),
                      ("loop_info", np.float64, (3, 4)),  # TCU_Y's: what each loop did, for signals.csv
                      ("detectors", np.uint32)])  # blocks.detectors bits active on this step
TCU_NODE_DTYPE = np.dtype([
    ("j", np.int64), ("n_invalid_steps", np.int64), ("shift_count", np.int64), ("last_target", np.int64),
    ("tx_period", np.int64, (len(TCU_TX),)),
    ("fault_latch", np.int64), ("status_latch", np.int64),  # TCU_Status bits since its last frame

    ("det_events", np.int64),  # E2E detector events (blocks.detectors) since the last step

])


def check_bindings() -> None:
    """The compiled code's signal-to-field bindings are the interface table's (a RuntimeError
    names the first difference: the code below must change with hil.can.interface)."""
    for name, fields in BINDINGS.items():
        want = tuple(s.field for s in INTERFACE[name].signals)
        if want != fields:
            raise RuntimeError(f"hil.nodes.steps: {name} binds {fields}, hil.can.interface says {want}")


def _signal_order(name):
    return tuple(s.name for s in INTERFACE[name].signals)


def _ports(matrix, names):
    tabs = np.zeros(len(names), FRAME_TAB)
    periods = []
    for i, n in enumerate(names):
        tabs[i] = frame_table(matrix, n, _signal_order(n))
        periods.append(max(1, matrix.messages[n].cycle_ms // TICK_MS))
    return tabs, periods


# One dtype object per layout of a node state: numba's dispatcher finds the compiled call of
# an array fast only for the dtype object it first saw (an equal but new dtype object costs
# ~13 us a call), so every node of a process shares the first one.
_DTYPES: dict = {}


def _node_state(fields, matrix, tx_names, rx_names):
    tx_tab, tx_period = _ports(matrix, tx_names)
    rx_tab, _ = _ports(matrix, rx_names)
    dtype = np.dtype([(n, r.dtype, np.shape(r)) for n, r in fields] + [
        ("tx_tab", FRAME_TAB, (len(tx_names),)), ("tx", TX_STATE, (len(tx_names),)),
        ("rx_tab", FRAME_TAB, (len(rx_names),)), ("rx", RX_STATE, (len(rx_names),)),
        ("rxbuf", np.uint8, (MAX_RX, RX_ENTRY)),
    ])
    st = np.zeros(1, _DTYPES.setdefault(dtype, dtype))
    s = st[0]
    for n, r in fields:
        s[n] = r
    s["tx_tab"] = tx_tab
    s["rx_tab"] = rx_tab
    for i in range(len(tx_names)):
        s["tx"][i] = tx_state(tx_tab[i])
    for i in range(len(rx_names)):
        s["rx"][i] = rx_state()
    return st, tx_period


def plant_node_state(matrix, side, n_ticks: int):
    """The plant node's state: plant and driver records (copied from `side`), the command it
    holds, its ports and counters. Returns the one-element array."""
    check_bindings()
    node = np.zeros(1, PLANT_NODE_DTYPE)[0]
    cmd = np.zeros(1, COMMAND_DTYPE)[0]
    fields = [("pp", side.plant_p), ("pdw", side.plant_dw), ("pu", side.plant_u), ("py", side.plant_y),
              ("dp", side.drv_p), ("ddw", side.drv_dw), ("dy", side.drv_y), ("cmd", cmd), ("node", node)]
    st, period = _node_state(fields, matrix, PLANT_TX, PLANT_RX)
    n = st[0]["node"]
    n["n_ticks"] = n_ticks
    n["max_lead"] = n_ticks
    n["cmd_index"] = -1
    n["last_counter"] = -1
    n["tx_period"][:] = period
    return st


def tcu_node_state(matrix, side):
    """The TCU node's state: the TCU's records (copied from `side`, of any variant), its ports
    and counters; for a fixed-point TCU also each port's Q scaling (hil.can.qscale), and its
    senders in raw mode. Returns the one-element array."""
    check_bindings()
    node = np.zeros(1, TCU_NODE_DTYPE)[0]
    q_rx = np.stack([_q_port(matrix, name, side.tcu_u.dtype) for name in TCU_RX])
    q_tx = np.stack([_q_port(matrix, name, side.tcu_y.dtype) for name in TCU_TX])
    fields = [("tp", side.tcu_p), ("tdw", side.tcu_dw), ("tu", side.tcu_u), ("ty", side.tcu_y), ("node", node),
              ("q_rx", q_rx), ("q_tx", q_tx)]
    st, period = _node_state(fields, matrix, TCU_TX, TCU_RX)
    s = st[0]
    s["node"]["last_target"] = -1
    s["node"]["tx_period"][:] = period
    s["tx"]["from_raws"] = int(bool(q_fields(side.tcu_y.dtype)))
    return st


def _q_port(matrix, name, dtype):
    """Port `name`'s Q scaling for TCU records of `dtype`: each bound field's fraction bits
    (None for a float record's fields and for integer fields, which must be DBC signals of
    factor 1 and offset 0: their raw is their value)."""
    q = q_fields(dtype)
    where = f"{matrix.path}: message {name}: "
    sigs = _signal_order(name)
    tab = frame_table(matrix, name, sigs)
    fracs = []
    for i, field in enumerate(BINDINGS[name]):
        if field in q:
            fracs.append(q[field][1])
            continue
        fracs.append(None)
        is_int = field not in dtype.names or dtype.fields[field][0].kind in "iu"
        if is_int and tab["identity"][i] != 1:
            raise CodecError(f"{where}signal {sigs[i]}: the TCU takes it as an integer ({field}); "
                             "it needs factor 1 and offset 0")
    try:
        return q_scaling(tab, fracs, sigs)
    except CodecError as e:
        raise CodecError(f"{where}{e}") from None


def rx_offset(st) -> int:
    """Byte offset of the receive buffer in the node state (Python writes frames there)."""
    return st.dtype.fields["rxbuf"][1]


def tx_offsets(st) -> list[int]:
    """Byte offset of each sender's frame bytes in the node state."""
    base = st.dtype.fields["tx"][1]
    return [base + i * TX_STATE.itemsize + TX_STATE.fields["data"][1] for i in range(st.dtype.fields["tx"][0].shape[0])]


# -- compiled ---------------------------------------------------------------------------------

@njit
def _usable(status):
    return status == ST_OK or status == ST_OKSOMELOST or status == ST_INITIAL


@njit
def _e2e_event(port, status):
    """The detector bit (blocks.detectors) of a frame check's status at receive port `port`."""
    base = port * E2E_BLOCK
    if status == ST_WRONGCRC:
        return 1 << (base + E2E_CRC)
    if status == ST_REPEATED or status == ST_WRONGSEQUENCE:
        return 1 << (base + E2E_COUNTER)
    if status == ST_OKSOMELOST:
        return 1 << (base + E2E_LOST)
    if status == ST_BADLENGTH:
        return 1 << (base + E2E_LENGTH)
    return 0


@njit
def _e2e_states(s, n_ports):
    """The state detector bits of every receive port: timed out, state machine INVALID (after
    rx_tick)."""
    d = 0
    for i in range(n_ports):
        if s["rx"][i]["timed_out"] == 1:
            d |= 1 << (i * E2E_BLOCK + E2E_TIMEOUT)
        if s["rx"][i]["sm_state"] == SM_INVALID:
            d |= 1 << (i * E2E_BLOCK + E2E_INVALID)
    return d


@njit
def _check_frame(s, node, slot, entry, tick):
    """One buffered frame (`entry`: port, length, bytes) through its port's E2E check and rate
    check at `tick`; their detector events into the node's word. Returns the E2E status."""
    status = rx_check(s["rx_tab"][slot], s["rx"][slot], entry[2:], entry[1], tick)
    node["det_events"] |= _e2e_event(slot, status)
    if rx_rate(s["rx_tab"][slot], s["rx"][slot], tick):
        node["det_events"] |= 1 << (slot * E2E_BLOCK + E2E_RATE)
    return status


@njit
def _plant_rx(s, n_rx, k):
    """Check the buffered frames received during tick k; count the TCU's replies."""
    buf = s["rxbuf"]
    node = s["node"]
    for f in range(n_rx):
        slot = buf[f, 0]
        status = _check_frame(s, node, slot, buf[f], k)
        if slot == P_COMMAND:
            if _usable(status):
                # the alive counter says which TCU step this command came from, across lost frames
                c = s["rx"][P_COMMAND]["counter"]
                last = node["last_counter"]
                step = 1 if last < 0 else (c - last) % s["rx_tab"][P_COMMAND]["modulo"]
                node["last_counter"] = c
                node["cmd_index"] = min(node["cmd_index"] + step, k + node["max_lead"])
                node["n_bad_since_good"] = 0
            else:
                node["n_bad_since_good"] += 1  # a reply came, unusable; its slot is counted on resync


@njit
def _sensed(node, i, reading):
    """Sensor i's reading after its fault, if one acts (see PLANT_NODE_DTYPE)."""
    mode = node["sf_mode"][i]
    if mode == SF_NONE:
        return reading
    if mode == SF_VALUE:
        if np.isnan(node["sf_value"][i]):
            node["sf_value"][i] = reading
        return node["sf_value"][i]
    return node["sf_gain"][i] * reading + node["sf_offset"][i]


@njit
def _plant_prep(s, k):
    """Driver step and the sensor frames of tick k; returns the mask of frames to send."""
    if k > 0:
        driver_step(s["dp"], s["ddw"], s["dy"])
    py = s["py"]
    dy = s["dy"]
    per = s["node"]["tx_period"]
    due = 0
    if k % per[P_SPEEDS] == 0:
        v = s["tx"][P_SPEEDS]["values"]
        node = s["node"]
        v[0] = _sensed(node, 0, py["w_e_meas_rad_s"])
        v[1] = _sensed(node, 1, py["w_c_meas_rad_s"])
        v[2] = _sensed(node, 2, py["w_w_meas_rad_s"])
        tx_frame(s["tx_tab"][P_SPEEDS], s["tx"][P_SPEEDS])
        due |= 1 << P_SPEEDS
    if k % per[P_DRIVER] == 0:
        v = s["tx"][P_DRIVER]["values"]
        v[0] = dy["pedal"]
        v[1] = dy["gear_request"]
        tx_frame(s["tx_tab"][P_DRIVER], s["tx"][P_DRIVER])
        due |= 1 << P_DRIVER
    if k % per[P_ACTUATION] == 0:
        st = py["status"]
        flags = 0
        if st & ST_STALLED:
            flags |= 1
        if st & ST_ENGAGE_BLOCKED:
            flags |= 2
        if st & ST_DISENGAGE_REFUSED:
            flags |= 4
        v = s["tx"][P_ACTUATION]["values"]
        v[0] = _sensed(s["node"], 3, py["x_c_meas_mm"])
        v[1] = py["T_e_est_nm"]
        v[2] = py["gear_meas"]
        v[3] = flags
        tx_frame(s["tx_tab"][P_ACTUATION], s["tx"][P_ACTUATION])
        due |= 1 << P_ACTUATION
    return due << TX_SHIFT


@njit
def plant_node_begin(st):
    """Before tick 0: the held command is what the plant was reset to; the frames of tick 0."""
    s = st[0]
    pu = s["pu"]
    py = s["py"]
    pu["T_e_ref_nm"] = py["T_e_nm"]
    pu["x_c_ref_mm"] = py["x_c_mm"]
    pu["T_s_ref_nm"] = 0.0
    pu["gear_cmd"] = py["gear"]
    r = _plant_prep(s, 0)
    if s["node"]["cmd_index"] + s["node"]["n_bad_since_good"] >= 0:
        r |= NEXT_REPLIED
    return r


@njit
def plant_node_rx(st, n_rx, k):
    """Only check buffered frames (a full buffer while waiting)."""
    _plant_rx(st[0], n_rx, k)


@njit
def plant_node_tick(st, n_rx, k, no_reply, sig, cmd_step):
    s = st[0]
    node = s["node"]
    _plant_rx(s, n_rx, k)
    if node["cmd_index"] + node["n_bad_since_good"] < k:
        if no_reply == 0:
            return 0
        node["n_late"] += 1
    for i in range(len(PLANT_RX)):
        rx_tick(s["rx_tab"][i], s["rx"][i], k)
    pu = s["pu"]
    cmd = s["cmd"]
    crx = s["rx"][P_COMMAND]
    ctab = s["rx_tab"][P_COMMAND]
    if crx["n_fresh"] > 0 and sm_usable(crx):
        crx["n_fresh"] = 0
        v = crx["values"]
        cmd["T_e_ref_nm"] = v[0]
        cmd["x_c_ref_mm"] = v[1]
        cmd["T_s_ref_nm"] = v[2]
        cmd["gear_cmd"] = int(v[3])
        cmd["phase"] = int(v[4])
        pu["T_e_ref_nm"] = cmd["T_e_ref_nm"]
        pu["x_c_ref_mm"] = cmd["x_c_ref_mm"]
        pu["T_s_ref_nm"] = cmd["T_s_ref_nm"]
        pu["gear_cmd"] = cmd["gear_cmd"]
    elif not rx_valid(ctab, crx, k) and k > ctab["timeout_ms"]:
        # TCU_Command not valid (E2E state machine INVALID or timed out): the engine ECU drops
        # the torque request, the synchronizer lets go; actuator and gearbox hold (docs/hil.md)
        node["n_safe_ticks"] += 1
        pu["T_e_ref_nm"] = 0.0
        pu["T_s_ref_nm"] = 0.0
    row = sig[k]
    row["detectors_plant"] = node["det_events"] | _e2e_states(s, len(PLANT_RX))
    node["det_events"] = 0
    row["phase"] = cmd["phase"]
    cmd_step[k] = node["cmd_index"]
    record_plant(row, k, s["py"], pu, s["dy"])
    plant_step(s["pp"], s["pdw"], pu, s["py"])
    node["k"] = k + 1
    r = TICK_DONE
    if k + 1 < node["n_ticks"]:
        r |= _plant_prep(s, k + 1)
    if node["cmd_index"] + node["n_bad_since_good"] >= k + 1:
        r |= NEXT_REPLIED
    return r


@njit
def _status_faults(e2e_flags, ty):
    """TCU_Status.FaultFlags of one step (hil.can.e2e FAULT_*, the one table): the receivers'
    E2E bits and the controller's faults, each on its own bit."""
    f = e2e_flags
    if ty["phase"] == SAFE or ty["fault_flags"] & FLT_SAFE_LATCHED:
        f |= FAULT_SAFE_MODE
    if ty["fault_flags"] & FLT_INPUT_IMPLAUSIBLE or ty["detectors"] & ~DET_TCU_GEAR != 0:
        f |= FAULT_IMPLAUSIBLE
    if ty["fault_flags"] & FLT_GEAR_MISMATCH:
        f |= FAULT_GEAR_MISMATCH
    return f


@njit
def _tcu_rx(s, n_rx, j):
    buf = s["rxbuf"]
    node = s["node"]
    for f in range(n_rx):
        slot = buf[f, 0]
        _check_frame(s, node, slot, buf[f], j)


@njit
def tcu_node_rx(st, n_rx):
    s = st[0]
    _tcu_rx(s, n_rx, s["node"]["j"])


@njit
def _tcu_inputs(s, j):
    """The TCU's inputs from its receive ports' latest usable frames (those not valid keep
    their last values); returns 1 if every input is valid, and the ports' fault bits."""
    tu = nested_record(s["tu"])
    rx = s["rx"]
    tabs = s["rx_tab"]
    sc = s["q_rx"]
    valid = 1
    faults = 0
    for i in range(len(TCU_RX)):
        rx_tick(tabs[i], rx[i], j)
        if rx_valid(tabs[i], rx[i], j):
            r, q = rx[i], sc[i]
            if i == T_SPEEDS:
                tu["w_e_meas_rad_s"] = received(tu["w_e_meas_rad_s"], r, q, 0)
                tu["w_c_meas_rad_s"] = received(tu["w_c_meas_rad_s"], r, q, 1)
                tu["w_w_meas_rad_s"] = received(tu["w_w_meas_rad_s"], r, q, 2)
            elif i == T_ACTUATION:
                tu["x_c_meas_mm"] = received(tu["x_c_meas_mm"], r, q, 0)
                tu["T_e_est_nm"] = received(tu["T_e_est_nm"], r, q, 1)
                tu["gear_meas"] = received(tu["gear_meas"], r, q, 2)
                # PlantFlags (3): the TCU's inputs have no field for it
            else:
                tu["pedal"] = received(tu["pedal"], r, q, 0)
                tu["gear_request"] = received(tu["gear_request"], r, q, 1)
        else:
            valid = 0
        faults |= rx_fault_flags(rx[i])
    tu["inputs_valid"] = valid
    return valid, faults


@njit
def tcu_node_tick(st, n_rx, log):
    s = st[0]
    node = s["node"]
    j = node["j"]
    _tcu_rx(s, n_rx, j)
    valid, faults = _tcu_inputs(s, j)
    if valid == 0:
        node["n_invalid_steps"] += 1
    ty = nested_record(s["ty"])
    status = tcu_step(nested_record(s["tp"]), nested_record(s["tdw"]), nested_record(s["tu"]), ty)
    node["shift_count"] = ty["shift_count"] & 0xFF  # completed lock-ups
    fault_flags = _status_faults(faults, ty)
    node["fault_latch"] |= fault_flags
    if status & (ST_REFUSED_SPEED | ST_REFUSED_BUSY | ST_REFUSED_GEAR):
        node["status_latch"] |= STATUS_REFUSED
    due = 0
    if j % node["tx_period"][T_STATUS] == 0:
        # what happened on any step since the last frame goes out, not only this step's
        tx, q = s["tx"][T_STATUS], s["q_tx"][T_STATUS]
        send(tx, q, 0, ty["gear"])
        send(tx, q, 1, ty["phase"])
        send(tx, q, 2, ty["target_gear"])
        send(tx, q, 3, ty["x_kiss_est_mm"])
        send(tx, q, 4, node["fault_latch"])
        send(tx, q, 5, node["shift_count"])
        send(tx, q, 6, node["status_latch"])
        node["fault_latch"] = 0
        node["status_latch"] = 0
        tx_frame(s["tx_tab"][T_STATUS], tx)
        due |= 1 << T_STATUS
    if j % node["tx_period"][T_COMMAND] == 0:
        tx, q = s["tx"][T_COMMAND], s["q_tx"][T_COMMAND]
        send(tx, q, 0, ty["T_e_ref_nm"])
        send(tx, q, 1, ty["x_c_ref_mm"])
        send(tx, q, 2, ty["T_s_ref_nm"])
        send(tx, q, 3, ty["gear_cmd"])
        send(tx, q, 4, ty["phase"])
        tx_frame(s["tx_tab"][T_COMMAND], tx)
        due |= 1 << T_COMMAND
    if j < len(log):
        row = log[j]
        row["phase"] = ty["phase"]
        row["target_gear"] = ty["target_gear"]
        row["w_e_ref"] = as_float(ty["w_e_ref_rad_s"])
        row["w_c_ref"] = as_float(ty["w_c_ref_rad_s"])
        row["T_c_hat"] = as_float(ty["T_c_hat_nm"])
        row["x_kiss_est"] = as_float(ty["x_kiss_est_mm"])
        row["tcu_status"] = status
        row["inputs_valid"] = valid
        row["fault_flags"] = fault_flags
        _log_loops(row["loop_info"], ty["loop_info"])
        row["detectors"] = node["det_events"] | _e2e_states(s, len(TCU_RX)) | ty["detectors"]
    node["det_events"] = 0
    node["j"] = j + 1
    return due << TX_SHIFT


@njit
def _log_loops(out, li):
    for a in range(out.shape[0]):
        for b in range(out.shape[1]):
            out[a, b] = as_float(li[a, b])


def compile_all(scenario_name: str = "upshift-2-3", tcu_variant: str = "float64") -> None:
    """Compile (or load from the cache) every jitted function the sim and the HIL nodes use,
    by running a few ticks of each path, with the TCU in `tcu_variant`; for a cache to be warm
    before a slow machine (the vcan VM) or a real-time run needs it."""
    from hil.can.dbc import load_dbc

    rig = build_rig(load_scenario(scenario_name), tcu_variant=tcu_variant)
    ps, ts = rig.plant, rig.tcu
    sig = np.zeros(20, SIGNALS_DTYPE)
    run_ticks(*loop_records(rig), sig, 0, 10, DRIVER_PERIOD_TICKS)
    matrix = load_dbc()
    pst = plant_node_state(matrix, ps, 20)
    plant_node_begin(pst)
    plant_node_rx(pst, 0, 0)
    plant_node_tick(pst, 0, 0, 1, sig, np.zeros(20, np.int64))
    tst = tcu_node_state(matrix, ts)
    tcu_node_rx(tst, 0)
    tcu_node_tick(tst, 0, np.zeros(1, LOG_DTYPE))


def compile_float32() -> None:
    """`compile_all` with the float32 TCU (the vcan VM's warm-up target for its runs)."""
    compile_all(tcu_variant="float32")


def compile_fixed() -> None:
    """`compile_all` with the fixed-point TCU (the vcan VM's warm-up target for its runs)."""
    compile_all(tcu_variant="fixed")
