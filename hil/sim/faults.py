"""The `[[faults]]` of a scenario: what is disturbed, how, and when (docs/scenarios.md).

A fault has a target (a message, a list of messages, a signal "MESSAGE.Signal", a sensor or a
node), a kind with its parameters, and when it acts: the window [t_start, t_end), at most
`count` frames (or ticks) in it, each hit with `probability`. Its random draws come from a
numpy Generator seeded by `seed` and indexed by the tick, never by the wall clock, so a seed
gives the same faults on every bus, in one process or two (hil.nodes.inject does the
injecting). Names are checked against the nodes' interface (hil.can.interface); the layout
(ids, cycle times, ranges) is the DBC's and is checked when the nodes are built.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hil.can.interface import INTERFACE

SENSORS = ("w_e", "w_c", "w_w", "x_c")  # the plant's measured quantities, in PLANT_Speeds / PLANT_Actuation
NODES = ("tcu", "plant")

# kind -> (target class, {parameter: (type, lo, hi, default or REQUIRED, meaning)})
REQUIRED = object()
FRAME, SIGNAL, SENSOR, NODE = "frame", "signal", "sensor", "node"
_I, _F, _S, _B = "integer", "number", "string", "boolean"
KINDS: dict[str, dict] = {
    "stop": {FRAME: {}},
    "drop": {FRAME: {}},
    "delay": {FRAME: {"delay_ticks": (_I, 1, 1000, REQUIRED, "ticks each frame is held back"),
                      "jitter_ticks": (_I, 0, 1000, 0, "extra delay, uniform 0..jitter_ticks per frame")}},
    "cycle": {FRAME: {"cycle_ms": (_I, 1, 10000, REQUIRED, "new cycle time, a multiple of the DBC's")}},
    "fast_cycle": {FRAME: {"factor": (_I, 2, 16, 2, "frames sent for each frame of the sender: its cycle runs this many times too fast")}},
    "counter_freeze": {FRAME: {}},
    "counter_jump": {FRAME: {"jump": (_I, 1, 14, 5, "counter steps added from t_start")}},
    "counter_random": {FRAME: {}},
    "counter_reset": {FRAME: {}},
    "crc": {FRAME: {}},
    "bitflip": {FRAME: {"bits": (_I, 1, 8, 1, "bits flipped per frame outside the CRC byte")}},
    "masquerade": {FRAME: {"as_message": (_S, None, None, REQUIRED, "message whose E2E data ID protects the frame")}},
    "repeat": {FRAME: {"age_ticks": (_I, 1, 1000, 1, "how old the frame sent again is, in ticks"),
                       "insert": (_B, None, None, False, "true: sent beside the new frame; false: instead of it")}},
    "dlc": {FRAME: {"dlc": (_I, 0, 8, REQUIRED, "data length sent, not the DBC's")}},
    "stuck": {SIGNAL: {"value": (_F, -1e6, 1e6, None, "the value; default the one at t_start")},
              SENSOR: {"value": (_F, -1e6, 1e6, None, "the reading; default the one at t_start")}},
    "offset": {SIGNAL: {"value": (_F, -1e6, 1e6, REQUIRED, "added to the value")},
               SENSOR: {"value": (_F, -1e6, 1e6, REQUIRED, "added to the reading")}},
    "gain": {SIGNAL: {"value": (_F, -100.0, 100.0, REQUIRED, "the value is multiplied by it")},
             SENSOR: {"value": (_F, -100.0, 100.0, REQUIRED, "the reading is multiplied by it")}},
    "noise": {SIGNAL: {"sigma": (_F, 0.0, 1e6, REQUIRED, "standard deviation of the added gaussian noise")},
              SENSOR: {"sigma": (_F, 0.0, 1e6, REQUIRED, "standard deviation of the added gaussian noise")}},
    "out_of_range": {SIGNAL: {"value": (_F, -1e6, 1e6, None, "the value sent; default the DBC range's maximum")}},
    "dropout": {SENSOR: {"value": (_F, -1e6, 1e6, 0.0, "the reading of a lost sensor")}},
    "intermittent": {SENSOR: {"on_ms": (_I, 1, 100000, REQUIRED, "contact made this long"),
                              "off_ms": (_I, 1, 100000, REQUIRED, "then lost this long (reading 0)")}},
    "pause": {NODE: {}},
    "kill": {NODE: {}},
    "flood": {NODE: {"flood_id": (_I, 0, 0x7FF, 0, "11-bit id of the babbling frames (0: the highest priority)"),
                     "frames_per_tick": (_I, 1, 64, 4, "babbling frames sent per tick")}},
}
COMMON = ("target", "kind", "t_start", "t_end", "probability", "seed", "count")
SEED_MAX = 2**32 - 1
# kinds that act once or on a whole node: a probability or a count means nothing there
_NO_DRAWS = ("counter_reset", "pause", "kill", "cycle", "fast_cycle", "stop", "counter_jump")


@dataclass(frozen=True)
class Fault:
    """One `[[faults]]` entry, checked. Times in s; `t_end_s` None = to the end of the run."""

    index: int
    target: tuple[str, ...]  # message names, or (message, signal), or (sensor,), or (node,)
    target_text: str  # as written (a list joined with ",")
    target_class: str  # FRAME, SIGNAL, SENSOR or NODE
    kind: str
    t_start_s: float
    t_end_s: float | None = None
    probability: float | None = None
    seed: int = 0
    count: int | None = None
    params: dict = field(default_factory=dict)

    def doc(self) -> dict:
        """The entry as a TOML table (the resolved scenario.toml)."""
        d = {"target": list(self.target) if self.target_class == FRAME and len(self.target) > 1 else self.target_text,
             "kind": self.kind, "t_start": self.t_start_s}
        if self.t_end_s is not None:
            d["t_end"] = self.t_end_s
        if self.probability is not None:
            d["probability"] = self.probability
        d["seed"] = self.seed
        if self.count is not None:
            d["count"] = self.count
        d.update({k: v for k, v in self.params.items() if v is not None})
        return d


def _target(reader, where: str, raw):
    """(names, text, class) of a target, or a one-line failure."""
    allowed = (f"a message ({', '.join(INTERFACE)}), a list of messages, \"MESSAGE.Signal\", "
               f"a sensor ({', '.join(SENSORS)}) or a node ({', '.join(NODES)})")
    if isinstance(raw, list):
        if not raw or not all(isinstance(x, str) for x in raw):
            reader.fail(f"{where}.target must be {allowed}, got {raw!r}")
        for x in raw:
            if x not in INTERFACE:
                reader.fail(f"{where}.target: {x!r} is not a message (allowed: {', '.join(INTERFACE)})")
        if len(set(raw)) != len(raw):
            reader.fail(f"{where}.target lists a message twice: {raw!r}")
        return tuple(raw), ",".join(raw), FRAME
    if not isinstance(raw, str):
        reader.fail(f"{where}.target must be {allowed}, got {raw!r}")
    if raw in INTERFACE:
        return (raw,), raw, FRAME
    if raw in SENSORS:
        return (raw,), raw, SENSOR
    if raw in NODES:
        return (raw,), raw, NODE
    if "." in raw:
        msg, sig = raw.split(".", 1)
        if msg not in INTERFACE:
            reader.fail(f"{where}.target = {raw!r}: {msg!r} is not a message (allowed: {', '.join(INTERFACE)})")
        names = [s.name for s in INTERFACE[msg].signals]
        if sig not in names:
            reader.fail(f"{where}.target = {raw!r}: {msg} has no data signal {sig!r} (allowed: {', '.join(names)})")
        return (msg, sig), raw, SIGNAL
    reader.fail(f"{where}.target = {raw!r} must be {allowed}")


def read_faults(reader, raw, duration_s: float) -> tuple[Fault, ...]:
    """Check the `faults` array of a scenario document with `reader` (hil.sim.scenario._Reader,
    whose `fail` raises the one-line ScenarioError) and return the faults in file order."""
    if not isinstance(raw, list):
        reader.fail("faults must be an array of tables ([[faults]])")
    out = []
    for i, f in enumerate(raw):
        where = f"faults[{i}]"
        if not isinstance(f, dict):
            reader.fail(f"{where} must be a table")
        if "target" not in f:
            reader.fail(f"missing {where}.target (a message, \"MESSAGE.Signal\", a sensor or a node)")
        names, text, cls = _target(reader, where, f["target"])
        kind = reader.string(f, "kind", where, required=True)
        if kind not in KINDS:
            reader.fail(f"{where}.kind = {kind!r}: expected one of {', '.join(KINDS)}")
        if cls not in KINDS[kind]:
            fits = [k for k, v in KINDS.items() if cls in v]
            reader.fail(f"{where}.kind = {kind!r} does not apply to a {cls} target ({text}); a {cls} takes: {', '.join(fits)}")
        spec = KINDS[kind][cls]
        reader.no_unknown(f, where, COMMON + tuple(spec))
        t0 = reader.number(f, "t_start", where, 0.0, duration_s, "s")
        reader.on_grid(t0, f"{where}.t_start")
        t1 = reader.number(f, "t_end", where, 0.0, duration_s, "s", required=False)
        if t1 is not None:
            reader.on_grid(t1, f"{where}.t_end")
            if t1 <= t0:
                reader.fail(f"{where}.t_end = {t1:g} s must be after t_start = {t0:g} s")
        if kind == "pause" and t1 is None:
            reader.fail(f"missing {where}.t_end (a pause ends; for a node that never comes back use kind = \"kill\")")
        if kind in _NO_DRAWS:
            for key in ("probability", "count"):
                if key in f:
                    reader.fail(f"{where}.{key}: a {kind} fault acts on every frame or tick of its window (remove {key})")
        p = reader.number(f, "probability", where, 0.0, 1.0, "", required=False)
        seed = _int(reader, f, "seed", where, 0, SEED_MAX, 0)
        count = _int(reader, f, "count", where, 1, 10**9, None)
        params = {}
        for key, (typ, lo, hi, default, meaning) in spec.items():
            params[key] = _param(reader, f, key, where, typ, lo, hi, default, meaning)
        if kind == "masquerade":
            other = params["as_message"]
            if other not in INTERFACE or other == names[0] or other in names:
                reader.fail(f"{where}.as_message = {other!r}: another message's name (allowed: "
                            f"{', '.join(m for m in INTERFACE if m not in names)})")
        if kind == "dlc":
            pass  # the DBC's length is checked against it when the nodes are built
        out.append(Fault(index=i, target=names, target_text=text, target_class=cls, kind=kind, t_start_s=t0,
                         t_end_s=t1, probability=p, seed=seed, count=count, params=params))
    return tuple(out)


def _int(reader, d, key, where, lo, hi, default):
    if key not in d:
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int):
        reader.fail(f"{where}.{key} must be an integer, got {v!r}")
    if not lo <= v <= hi:
        reader.fail(f"{where}.{key} = {v} is out of range [{lo}, {hi}]")
    return v


def _param(reader, d, key, where, typ, lo, hi, default, meaning):
    if key not in d:
        if default is REQUIRED:
            rng = f", {lo:g}..{hi:g}" if lo is not None else ""
            reader.fail(f"missing {where}.{key} ({typ}{rng}: {meaning})")
        return default
    if typ == _I:
        return _int(reader, d, key, where, lo, hi, None)
    if typ == _F:
        return reader.number(d, key, where, lo, hi, "")
    v = d[key]
    if typ == _B:
        if not isinstance(v, bool):
            reader.fail(f"{where}.{key} must be true or false, got {v!r}")
        return v
    return reader.string(d, key, where, required=True)


def window_ticks(fault: Fault, n_ticks: int, tick_s: float) -> tuple[int, int]:
    """[first, end) tick indices of a fault's window in a run of `n_ticks`."""
    a = round(fault.t_start_s / tick_s)
    b = n_ticks if fault.t_end_s is None else min(n_ticks, round(fault.t_end_s / tick_s))
    return a, b
