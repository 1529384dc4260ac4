"""The AUTOSAR E2E state machine (E2E_SMCheck of the E2E Library) of one received message.

Per message, the receiver feeds one profile status per received frame, and NONEWDATA once per
cycle time in which no frame came, into a window of the last `WindowSize` statuses; the state
moves NODATA -> INIT -> VALID <-> INVALID on the counts of OK and ERROR statuses in the window
(AUTOSAR R4.2 semantics, one window size for every state):

- NODATA: to INIT on any status but ERROR and NONEWDATA (the status is not added to the window);
- INIT: add; VALID if errors <= MaxErrorStateInit and oks >= MinOkStateInit, INVALID if errors
  > MaxErrorStateInit, else stay;
- VALID: add; INVALID unless errors <= MaxErrorStateValid and oks >= MinOkStateValid;
- INVALID: add; VALID if errors <= MaxErrorStateInvalid and oks >= MinOkStateInvalid.

A message's data is used only while its state is VALID (hil.can.framecodec.rx_valid).
The profile statuses come from the Profile 1/2 check (hil.can.e2e.E2EStatus) mapped as
E2E_P02MapStatusToSM does in its legacy behaviour: OK, OKSOMELOST and INITIAL -> OK; WRONGCRC
-> ERROR; REPEATED -> REPEATED; WRONGSEQUENCE -> WRONGSEQUENCE; and our BADLENGTH (not AUTOSAR:
a frame of the wrong DLC) -> ERROR. Only OK and ERROR are counted; REPEATED, WRONGSEQUENCE and
NONEWDATA count as neither, so they make a message INVALID by pushing its OKs out of the window.

The thresholds are DBC attributes next to the E2E ones (`E2EWindowSize`, `E2EMinOkStateInit`,
`E2EMaxErrorStateInit`, `E2EMinOkStateValid`, `E2EMaxErrorStateValid`, `E2EMinOkStateInvalid`,
`E2EMaxErrorStateInvalid`), read and checked by hil.can.e2e.e2e_config. Codes are AUTOSAR's
(E2E_PCheckStatusType, E2E_SMStateType). The functions take the frame table (`FRAME_TAB`) and
the receiver's state (`RX_STATE`) of hil.can.framecodec; they are jitted, and callable from
Python on the same records.
"""
from __future__ import annotations

from blocks.jit import njit

# E2E_PCheckStatusType
P_OK = 0x00
P_REPEATED = 0x01
P_WRONGSEQUENCE = 0x02
P_ERROR = 0x03
P_NOTAVAILABLE = 0x04
P_NONEWDATA = 0x05
P_NAMES = {P_OK: "OK", P_REPEATED: "REPEATED", P_WRONGSEQUENCE: "WRONGSEQUENCE", P_ERROR: "ERROR",
           P_NOTAVAILABLE: "NOTAVAILABLE", P_NONEWDATA: "NONEWDATA"}

# E2E_SMStateType
SM_VALID = 0x00
SM_DEINIT = 0x01
SM_NODATA = 0x02
SM_INIT = 0x03
SM_INVALID = 0x04
SM_NAMES = {SM_VALID: "VALID", SM_DEINIT: "DEINIT", SM_NODATA: "NODATA", SM_INIT: "INIT", SM_INVALID: "INVALID"}

MAX_WINDOW = 16

# the DBC attributes, in the order of E2EConfig.sm (hil.can.e2e)
SM_ATTRIBUTES = ("E2EWindowSize", "E2EMinOkStateInit", "E2EMaxErrorStateInit", "E2EMinOkStateValid",
                 "E2EMaxErrorStateValid", "E2EMinOkStateInvalid", "E2EMaxErrorStateInvalid")


def check_sm_config(values: dict) -> str | None:
    """The reason a set of thresholds (attribute name -> int) is not a usable state machine, or
    None. AUTOSAR's constraints: 1 <= WindowSize <= MAX_WINDOW; every threshold within the
    window; MinOkStateValid >= 1 (VALID must need an OK); hysteresis MinOkStateValid <=
    MinOkStateInit <= MinOkStateInvalid and MaxErrorStateValid >= MaxErrorStateInit >=
    MaxErrorStateInvalid."""
    w = values["E2EWindowSize"]
    if not isinstance(w, int) or not 1 <= w <= MAX_WINDOW:
        return f"attribute E2EWindowSize = {w!r}: allowed 1..{MAX_WINDOW}"
    for name in SM_ATTRIBUTES[1:]:
        v = values[name]
        lo = 1 if name.startswith("E2EMinOk") else 0
        if not isinstance(v, int) or not lo <= v <= w:
            return f"attribute {name} = {v!r}: allowed {lo}..{w} (E2EWindowSize)"
    ok = [values[n] for n in ("E2EMinOkStateValid", "E2EMinOkStateInit", "E2EMinOkStateInvalid")]
    err = [values[n] for n in ("E2EMaxErrorStateValid", "E2EMaxErrorStateInit", "E2EMaxErrorStateInvalid")]
    if not ok[0] <= ok[1] <= ok[2]:
        return f"attributes E2EMinOkStateValid {ok[0]} <= E2EMinOkStateInit {ok[1]} <= E2EMinOkStateInvalid {ok[2]} do not hold"
    if not err[0] >= err[1] >= err[2]:
        return (f"attributes E2EMaxErrorStateValid {err[0]} >= E2EMaxErrorStateInit {err[1]} >= "
                f"E2EMaxErrorStateInvalid {err[2]} do not hold")
    return None


@njit
def sm_reset(rx):
    """E2E_SMCheckInit: NODATA, the window full of NOTAVAILABLE, counts zero."""
    rx["sm_state"] = SM_NODATA
    for i in range(MAX_WINDOW):
        rx["sm_window"][i] = P_NOTAVAILABLE
    rx["sm_top"] = 0
    rx["sm_ok"] = 0
    rx["sm_err"] = 0


@njit
def _add(tab, rx, status):
    """E2E_SMAddStatus: the status into the window, the oldest out, counts updated."""
    i = rx["sm_top"]
    old = rx["sm_window"][i]
    if old == P_OK:
        rx["sm_ok"] -= 1
    elif old == P_ERROR:
        rx["sm_err"] -= 1
    rx["sm_window"][i] = status
    if status == P_OK:
        rx["sm_ok"] += 1
    elif status == P_ERROR:
        rx["sm_err"] += 1
    rx["sm_top"] = i + 1 if i + 1 < tab["sm_window"] else 0


@njit
def sm_check(tab, rx, status):
    """E2E_SMCheck: one profile status (P_*) through the state machine; returns the state."""
    st = rx["sm_state"]
    if st == SM_NODATA:
        if status != P_ERROR and status != P_NONEWDATA:
            rx["sm_state"] = SM_INIT
    elif st == SM_INIT:
        _add(tab, rx, status)
        if rx["sm_err"] <= tab["sm_max_err_init"] and rx["sm_ok"] >= tab["sm_min_ok_init"]:
            rx["sm_state"] = SM_VALID
        elif rx["sm_err"] > tab["sm_max_err_init"]:
            rx["sm_state"] = SM_INVALID
    elif st == SM_VALID:
        _add(tab, rx, status)
        if not (rx["sm_err"] <= tab["sm_max_err_valid"] and rx["sm_ok"] >= tab["sm_min_ok_valid"]):
            rx["sm_state"] = SM_INVALID
    elif st == SM_INVALID:
        _add(tab, rx, status)
        if rx["sm_err"] <= tab["sm_max_err_invalid"] and rx["sm_ok"] >= tab["sm_min_ok_invalid"]:
            rx["sm_state"] = SM_VALID
    return rx["sm_state"]


@njit
def sm_no_new_data(tab, rx, tick_ms):
    """Feed NONEWDATA once per cycle time without a received frame (called every tick after the
    tick's frames were checked); returns the state."""
    cyc = tab["cycle_ms"]
    if tick_ms - rx["last_rx_tick"] >= cyc and tick_ms - rx["last_nd_tick"] >= cyc:
        rx["last_nd_tick"] = tick_ms
        sm_check(tab, rx, P_NONEWDATA)
    return rx["sm_state"]
