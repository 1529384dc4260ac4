"""The bound on the time to detect of each detector (blocks.detectors), from the DBC (cycle
times, E2ETimeoutTime, the E2E state machine's thresholds) and the TCU's parameters (debounces).

`detect_bound_ms(matrix, tcu_p, name, kind=None)`: the longest time, in ms, from the first
faulty (or missing) frame or sample of a fault to the first tick its detector `name` is set in
its node's word, if the fault is of the kind the detector sees. `kind` narrows the bound of a
message's `invalid` detector: "error" (CRC, length: counted as ERROR) or anything else
(repeated, frozen or jumping counter, silence: not OK). `safe_bound_ms(tcu_p)`: from the first
tick with bad inputs to the TCU's SAFE phase. The reasoning is docs/hil.md's (Detectors).
"""
from __future__ import annotations

from blocks.codes import TICK_MS
from blocks.detectors import BY_NAME, E2E_KINDS
from hil.can.framecodec import RATE_BURST

# the message each TCU detector's inputs arrive in (the bound adds one of its cycles)
_SIGNAL_MESSAGE = {"tcu.range": "PLANT_Speeds", "tcu.rate_w_e": "PLANT_Speeds", "tcu.rate_w_c": "PLANT_Speeds",
                   "tcu.rate_w_w": "PLANT_Speeds", "tcu.rate_x_c": "PLANT_Actuation", "tcu.ratio": "PLANT_Speeds",
                   "tcu.lock": "PLANT_Speeds", "tcu.gear": "PLANT_Actuation", "tcu.frozen_w_c": "PLANT_Speeds"}
# tcu.frozen_w_c: n_frozen ticks once the physics moves the shaft (synchronizing; in gear, once
# the wheels have moved w_frozen_rad_s through the ratio: not a fixed time)
_DEBOUNCE = {"tcu.ratio": "n_ratio_debounce", "tcu.lock": "n_lock_debounce", "tcu.frozen_w_c": "n_frozen"}


def detect_bound_ms(matrix, tcu_p, name: str, kind: str | None = None) -> int:
    """Bound on the time to detect (ms) of detector `name`; KeyError for an unknown name."""
    if name not in BY_NAME:
        raise KeyError(f"no detector {name!r} (blocks.detectors.DETECTORS)")
    if name.endswith(".foreign"):
        return TICK_MS  # set on the tick (the TCU: the step) the frame is received in
    if name.startswith("tcu."):
        cycle = matrix.messages[_SIGNAL_MESSAGE[name]].cycle_ms
        n = int(tcu_p[_DEBOUNCE[name]]) if name in _DEBOUNCE else 1
        return cycle + (n - 1) * TICK_MS
    message, det = name.rsplit(".", 1)
    e2e = matrix.messages[message].e2e
    cycle = matrix.messages[message].cycle_ms
    assert det in E2E_KINDS
    if det in ("crc", "counter", "length"):
        return cycle  # the faulty frame's own tick
    if det == "lost":
        return cycle * e2e.max_delta_counter  # the next good frame, at most MaxDeltaCounter - 1 lost
    if det == "timeout":
        return e2e.timeout_ms + TICK_MS
    if det == "rate":
        return RATE_BURST * cycle  # a sender at twice the cycle owes one cycle more each cycle
    window, _, _, min_ok_valid, max_err_valid, _, _ = e2e.sm
    not_ok = window - min_ok_valid + 1  # statuses that are not OK push the OKs out
    frames = min(max_err_valid + 1, not_ok) if kind == "error" else not_ok
    return frames * cycle


def safe_bound_ms(tcu_p) -> int:
    """From the first TCU step with bad inputs to its SAFE phase (n_fault_debounce ticks)."""
    return int(tcu_p["n_fault_debounce"]) * TICK_MS
