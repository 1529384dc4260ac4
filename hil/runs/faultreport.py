"""The `faults` report of a HIL run (metrics.json, docs/scenarios.md): for each [[faults]] entry,
what was injected, which detectors caught it and how fast, and what the car did.

Inputs: the run's signals (with the per-tick detector words `detectors_tcu` and
`detectors_plant`, bits in blocks.detectors), what the nodes injected (hil.nodes.inject, per
entry: frames or ticks seen in the window, affected, first and last tick), the CAN matrix
(periods and E2E timeouts) and the TCU's parameters (w_e_min, the phase bounds).

- A detector *fires* on a tick where its bit goes from 0 to 1 (or is set on tick 0). A fault's
  attribution window runs from its first injected tick to its last plus its detection bound
  plus `ATTRIBUTION_SLACK_S` (what a fault leaves behind: the resync after a counter jump, a
  state machine leaving INVALID). `detected` is a detector firing in it; `t_detect_s` the time
  from the first injected tick to the first firing.
- `bound_s`, the time detection may take: frame corruption is caught by the check of the first
  bad frame (one period, plus the tick the check waits for; a frozen counter: the second frame);
  a frame that does not come, a delay or a silent node by its E2E timeout plus one period plus a
  tick; a sender faster than its cycle by the rate check, RATE_BURST periods plus a tick; a value that a valid frame carries by the TCU's longest plausibility debounce
  (n_ratio_debounce, n_lock_debounce) plus a period and a tick, counted from the first injected
  tick: a stuck value becomes implausible only once the truth has moved away from it, so such a
  fault may well be `detected_late`.
- hazards after the first injected tick: the clutch locking up in a gear that is neither the one
  the car was last locked in (an aborted shift goes back there) nor the driver's request
  (`wrong_gear`), the engine below the TCU's w_e_min (`engine_below_w_e_min`), the drive
  lost (neutral, or the clutch carrying under 1 N m with the pedal pressed and a gear asked for)
  longer than the sum of the TCU's shift-phase bounds, safe state or not (`lost_drive`).
- `outcome`: `detected_safe` (detected within the bound, no hazard), `detected_late` (detected
  after the bound, or a hazard followed all the same), `undetected_harmless`,
  `undetected_hazard`.
- `t_safe_s`: first tick from the first injection on with the TCU in SAFE or the plant's
  TCU_Command timeout fallback; `t_recover_s`: from the last injected tick to the last tick with
  a detector active or a safe state (null if still so when the run ends).
- false alarms: firings outside every entry's attribution window, each counted in the entry
  whose injection follows it (before the first entry's: in the first), those after the last
  window in the last, and in `false_alarms` at the top level (where a run without faults
  reports them).
"""
from __future__ import annotations

import numpy as np

from blocks.codes import TICK_S
from blocks.detectors import DETECTORS
from controller.status import ST_SAFE
from hil.can.framecodec import RATE_BURST
from hil.sim.faults import NODE, SENSOR, SIGNAL

ATTRIBUTION_SLACK_S = 0.1
PLAUSIBILITY_BOUND_S = 0.05  # the TCU's plausibility debounce where its parameters do not say
_DEBOUNCES = ("n_ratio_debounce", "n_lock_debounce")  # ticks (controller.plausibility)
LOST_DRIVE_T_C_NM = 1.0
OUTCOMES = ("detected_safe", "detected_late", "undetected_harmless", "undetected_hazard")
SENSOR_MESSAGE = {"w_e": "PLANT_Speeds", "w_c": "PLANT_Speeds", "w_w": "PLANT_Speeds", "x_c": "PLANT_Actuation"}
_CORRUPTING = ("crc", "bitflip", "masquerade", "dlc", "counter_jump", "counter_random", "counter_reset", "repeat")
_PHASE_BOUNDS = ("t_open_max_s", "t_pull_max_s", "t_sync_max_s", "t_gts_max_s", "t_sc_max_s")
_PLANT_FALLBACK = "TCU_Command.timeout"


def _words(sig):
    """(node, per-tick detector word) for each node whose word the signals carry."""
    out = []
    for node, col in (("tcu", "detectors_tcu"), ("plant", "detectors_plant")):
        if col in sig.dtype.names:
            out.append((node, sig[col].astype(np.int64) & 0xFFFFFFFF))
    return out


def firings(sig) -> list[tuple[int, str]]:
    """(tick, detector name) of every firing of the run, in time order."""
    out = []
    for node, w in _words(sig):
        for name, nd, bit, _ in DETECTORS:
            if nd != node:
                continue
            on = (w & bit) != 0
            if not on.any():
                continue
            rise = np.flatnonzero(on & ~np.concatenate(([False], on[:-1])))
            out += [(int(k), name) for k in rise]
    out.sort()
    return out


def _active(sig, name) -> np.ndarray:
    for node, w in _words(sig):
        for n, nd, bit, _ in DETECTORS:
            if n == name and nd == node:
                return (w & bit) != 0
    return np.zeros(len(sig), bool)


def bound_s(f, matrix, tcu_p=None) -> float:
    """The time detection of fault `f` may take (see the module docstring)."""
    if f.target_class == NODE:
        listener = "TCU_Command" if f.target[0] == "tcu" else "PLANT_Speeds"
        spec = matrix.messages[listener]
        if f.kind == "flood":
            return spec.e2e.timeout_ms * 1e-3 + spec.cycle_ms * 1e-3 + TICK_S
        return spec.e2e.timeout_ms * 1e-3 + TICK_S
    if f.target_class in (SIGNAL, SENSOR):
        msg = f.target[0] if f.target_class == SIGNAL else SENSOR_MESSAGE[f.target[0]]
        names = tcu_p.dtype.names if tcu_p is not None else ()
        deb = [int(tcu_p[k]) for k in _DEBOUNCES if k in names]
        debounce_s = max(deb) * TICK_S if deb else PLAUSIBILITY_BOUND_S
        return debounce_s + matrix.messages[msg].cycle_ms * 1e-3 + TICK_S
    out = []
    for name in f.target:
        spec = matrix.messages[name]
        period = spec.cycle_ms * 1e-3
        if f.kind in _CORRUPTING:
            out.append(period + TICK_S)
        elif f.kind == "counter_freeze":
            out.append(2 * period + TICK_S)
        elif f.kind == "fast_cycle":  # the rate check (hil.can.framecodec.rx_rate) once its burst is spent
            out.append(RATE_BURST * period + TICK_S)
        else:  # stop, drop, delay, cycle: the frames that do not come
            out.append(spec.e2e.timeout_ms * 1e-3 + period + TICK_S)
    return min(out)


def _safe(sig) -> np.ndarray:
    st = sig["tcu_status"].astype(np.int64)
    return ((st >= 0) & ((st & ST_SAFE) != 0)) | _active(sig, _PLANT_FALLBACK)


def hazards(sig, k0: int, tcu_p) -> list[dict]:
    """The hazards from tick k0 on (see the module docstring), first of each kind."""
    out = []
    n = len(sig)
    if k0 < 0 or k0 >= n:
        return out
    s = sig[k0:]
    # the gear the car was last locked in before k0 (none: -1)
    before = np.flatnonzero((sig["locked"][:k0] != 0) & (sig["gear"][:k0] > 0))
    last = int(sig["gear"][before[-1]]) if before.size else -1
    locked = (s["locked"] != 0) & (s["gear"] > 0)
    # a lock-up is a tick locked after one that was not (the run's first tick is no lock-up)
    prev = np.concatenate(([bool(sig["locked"][k0 - 1]) and sig["gear"][k0 - 1] > 0] if k0 > 0 else locked[:1], locked[:-1]))
    for k in np.flatnonzero(locked):
        g = int(s["gear"][k])
        if not prev[k] and g != last and g != int(s["gear_request"][k]):
            out.append({"kind": "wrong_gear", "t_s": round(float(s["t"][k]), 6), "gear": g,
                        "gear_before": last, "gear_request": int(s["gear_request"][k])})
            break
        last = g
    w_min = float(tcu_p["w_e_min_rad_s"])
    low = np.flatnonzero(s["w_e"] < w_min)
    if low.size:
        out.append({"kind": "engine_below_w_e_min", "t_s": round(float(s["t"][low[0]]), 6),
                    "w_e_rad_s": round(float(s["w_e"][low].min()), 3), "w_e_min_rad_s": w_min})
    bound = float(sum(float(tcu_p[b]) for b in _PHASE_BOUNDS))
    # a safe state does not excuse it: a car left in neutral at full pedal has lost its drive
    lost = ((s["gear"] == 0) | (np.abs(s["T_c"]) < LOST_DRIVE_T_C_NM)) & (s["pedal"] > 0) & (s["gear_request"] != 0)
    run = _longest_run(lost)
    if run[1] * TICK_S > bound:
        out.append({"kind": "lost_drive", "t_s": round(float(s["t"][run[0]]), 6),
                    "duration_s": round(run[1] * TICK_S, 6), "bound_s": round(bound, 6)})
    return out


def _longest_run(x) -> tuple[int, int]:
    """(start, length) of the longest stretch of True in x."""
    if not x.any():
        return 0, 0
    d = np.diff(np.concatenate(([0], x.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    i = int(np.argmax(ends - starts))
    return int(starts[i]), int(ends[i] - starts[i])


def _r(x):
    return None if x is None else round(float(x), 6)


def fault_report(scenario, sig, injected, matrix, tcu_p) -> dict:
    """{"faults": [one dict per entry], "false_alarms": {...}} of a run (module docstring)."""
    n = len(sig)
    fire = firings(sig)
    safe = _safe(sig)
    any_det = np.zeros(n, bool)
    for _, w in _words(sig):
        any_det |= w != 0
    entries, windows = [], []
    for f, inj in zip(scenario.faults, injected or [{}] * len(scenario.faults)):
        k0, k1 = inj.get("first_tick", -1), inj.get("last_tick", -1)
        b = bound_s(f, matrix, tcu_p)
        win = (k0, k1 + round((b + ATTRIBUTION_SLACK_S) / TICK_S)) if k0 >= 0 else None
        windows.append(win)
        fired = {}
        if win is not None:
            for k, name in fire:
                if win[0] <= k <= win[1] and name not in fired:
                    fired[name] = k
        t_det = (min(fired.values()) - k0) * TICK_S if fired else None
        hz = hazards(sig, k0, tcu_p) if k0 >= 0 else []
        if fired:
            outcome = "detected_safe" if t_det <= b + 1e-9 and not hz else "detected_late"
        else:
            outcome = "undetected_hazard" if hz else "undetected_harmless"
        seen, aff = inj.get("seen", 0), inj.get("affected", 0)
        t_safe = None
        if k0 >= 0:
            s = np.flatnonzero(safe[k0:])
            t_safe = s[0] * TICK_S if s.size else None
        t_rec = None
        if 0 <= k1 < n - 1:  # a fault to the run's end (a kill) has no recovery
            busy = np.flatnonzero((any_det | safe)[k1 + 1:])
            t_rec = (busy[-1] + 1) * TICK_S if busy.size else 0.0
            if busy.size and k1 + 1 + busy[-1] == n - 1:
                t_rec = None
        entries.append({
            "target": f.target_text, "kind": f.kind, "class": f.target_class,
            "t_start": f.t_start_s, "t_end": f.t_end_s,
            "injected": int(aff), "seen": int(seen),
            "probability_requested": f.probability,
            "probability_realised": _r(aff / seen) if seen else None,
            "t_first_injection_s": _r(k0 * TICK_S) if k0 >= 0 else None,
            "t_last_injection_s": _r(k1 * TICK_S) if k1 >= 0 else None,
            "detected": bool(fired), "t_detect_s": _r(t_det), "bound_s": _r(b),
            "detectors": [{"name": nm, "t_s": _r(k * TICK_S), "after_s": _r((k - k0) * TICK_S)}
                          for nm, k in sorted(fired.items(), key=lambda x: x[1])],
            "outcome": outcome, "hazards": hz,
            "t_safe_s": _r(t_safe), "t_recover_s": _r(t_rec),
            "false_alarms": 0,
            **({k: v for k, v in inj.items() if k == "wall_s"}),
        })
    # false alarms: firings outside every window, charged to the entry whose injection follows
    alarms = [(k, nm) for k, nm in fire if not any(w is not None and w[0] <= k <= w[1] for w in windows)]
    starts = [w[0] if w is not None else None for w in windows]
    for k, _ in alarms:
        later = [i for i, s0 in enumerate(starts) if s0 is not None and s0 > k]
        if entries:
            i = min(later, key=lambda i: starts[i]) if later else len(entries) - 1
            entries[i]["false_alarms"] += 1
    return {"faults": entries,
            "false_alarms": {"count": len(alarms),
                             "first": [{"name": nm, "t_s": _r(k * TICK_S)} for k, nm in alarms[:10]]}}


def format_fault_table(report: dict) -> str:
    """The faults report as the table `amt-hil run` prints."""
    rows = [("#", "target", "kind", "injected", "detected", "t_detect ms", "bound ms", "outcome", "first detector")]
    for i, e in enumerate(report["faults"]):
        first = e["detectors"][0]["name"] if e["detectors"] else "-"
        rows.append((str(i), e["target"], e["kind"], f"{e['injected']}/{e['seen']}", "yes" if e["detected"] else "no",
                     "-" if e["t_detect_s"] is None else f"{e['t_detect_s'] * 1e3:.0f}",
                     f"{e['bound_s'] * 1e3:.0f}", e["outcome"], first))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    fa = report["false_alarms"]
    lines.append(f"false alarms (outside every fault's window): {fa['count']}"
                 + (f", first {fa['first'][0]['name']} at {fa['first'][0]['t_s']} s" if fa["count"] else ""))
    return "\n".join(lines)
