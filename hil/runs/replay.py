"""Trace replay: the TCU driven open loop by the PLANT frames of a recorded trace, and its
frames compared with the TCU frames of the same trace (`amt-hil replay`, docs/hil.md
"Trace replay and back-to-back tests").

The TCU is a real `hil.nodes.tcu_node.TcuNode`: the same ports, E2E checks and step triggering
as in a HIL run. Its bus is a `FrameFeed` that hands it the trace's PLANT frames one at a time,
in time-stamp order, and collects what it sends; so the node steps exactly where it stepped in
the run (on each PLANT_Actuation, or on the next PLANT_Speeds when a trigger was lost), and its
own clock (its step count, 1 ms per step) runs in lock-step with the trace's ticks whatever the
wall clock does. Frames of ids the DBC does not define are counted, never fed; the trace's own
TCU frames are only the expected side of the comparison.

Comparison: the replay's k-th frame of a TCU message is paired with the trace's k-th frame of
that message after the start (the first PLANT frame; TCU frames before it are counted and
left out). Both are decoded with the DBC codec and every data signal is compared; the E2E
fields (Crc, AliveCounter) are not, as they say nothing about what the TCU computed.

Tolerance, per signal, from its DBC resolution:
- a scaled physical signal (torque, position, ...): one LSB (its `scale`). The TCU's outputs
  are floats rounded to the signal's grid; two builds that compute the same value up to the
  last bits of a float (another CPU, compiler, libm or summation order) can round to the two
  neighbours of a grid half-point, so one LSB is the smallest difference a frame can show and
  cannot be told from rounding; two LSB and more is a different value.
- an unscaled integer signal (scale 1, offset 0: gear and phase codes, flag bits, counters):
  exact. One step there is another gear, phase or flag, a decision and not a rounding.

A missing frame on either side counts as one mismatch of its message, so `mismatches == 0`
exactly when nothing diverged.
"""
from __future__ import annotations

import collections
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import can

from blocks.codes import N_GEARS
from blocks.errors import InputError
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.nodes.ports import TCU_TX
from hil.runs.outputs import OutputError, check_out_dir, staged_folder
from hil.sim.scenario import Scenario, load_scenario

REPORT = "replay.json"
TRACE_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".mf4")  # what can.LogReader reads (.mf4: with asammdf)
SCENARIO_BESIDE = "scenario.toml"  # what `amt-hil run` writes next to DIR/trace.blf
GEAR_SOURCE = ("PLANT_Actuation", "GearEngaged")


class TraceReadError(InputError):
    """A trace cannot be used for a replay (one line naming the file and the problem)."""


# -- reading and sorting a trace --------------------------------------------------------------

def read_trace(path: str | Path) -> list[can.Message]:
    """Every frame of the trace at `path` (.blf, .asc, .log in candump -L format, .trc, .mf4
    in the ASAM bus-logging layout), in time-stamp order (equal stamps keep the file's order); TraceReadError if it cannot be read
    or holds no frame."""
    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise TraceReadError(f"{p}: unknown trace format '{p.suffix}' (use one of {', '.join(TRACE_SUFFIXES)})")
    if not p.exists():
        raise TraceReadError(f"{p}: no such file")
    if not p.is_file():
        raise TraceReadError(f"{p}: not a file")
    if p.suffix.lower() == ".mf4":
        from hil.can.recorder import require_asammdf

        require_asammdf(str(p))
    try:
        with can.LogReader(p) as reader:
            frames = list(reader)
    except OSError as e:
        raise TraceReadError(f"{p}: cannot read ({e.strerror or e})") from None
    except Exception as e:  # noqa: BLE001  python-can's readers raise many types on a malformed file
        reason = " ".join(str(e).split()) or type(e).__name__
        raise TraceReadError(f"{p}: not a readable {p.suffix.lower()} trace ({reason})") from None
    if not frames:
        raise TraceReadError(f"{p}: empty trace (no CAN frames)")
    frames.sort(key=lambda m: m.timestamp)
    return frames


@dataclass
class TraceFrames:
    """A trace split by sender (per the DBC)."""

    plant: list  # frames sent by PLANT: what the TCU is fed, in order
    tcu: dict  # message name -> the trace's frames of that TCU message after the start
    n_frames: int
    unknown: collections.Counter = field(default_factory=collections.Counter)  # frame id -> count
    ignored: int = 0  # error and remote frames
    tcu_before_start: int = 0


def split_trace(matrix, frames, where: str = "trace") -> TraceFrames:
    """Split `frames` into the PLANT frames to feed and the TCU frames to expect; TraceReadError
    if there is no PLANT frame at all."""
    by_id = matrix.by_frame_id()
    out = TraceFrames(plant=[], tcu={n: [] for n in TCU_TX}, n_frames=len(frames))
    for msg in frames:
        if msg.is_error_frame or msg.is_remote_frame:
            out.ignored += 1
            continue
        spec = None if msg.is_extended_id else by_id.get(msg.arbitration_id)
        if spec is None:
            out.unknown[(msg.arbitration_id, msg.is_extended_id)] += 1
        elif spec.sender == "PLANT":
            out.plant.append(msg)
        elif not out.plant:
            out.tcu_before_start += 1
        else:
            out.tcu.setdefault(spec.name, []).append(msg)
    if not out.plant:
        names = ", ".join(f"{m.name} {m.frame_id:#05x}" for m in matrix.sent_by("PLANT"))
        raise TraceReadError(f"{where}: no PLANT frames ({names}) among its {len(frames)} frames: nothing to drive the TCU with")
    return out


def _id_text(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


# -- the scenario: TCU parameters and initial state ---------------------------------------------

def initial_gear_of(matrix, msg) -> int | None:
    """GearEngaged of a PLANT_Actuation frame as the TCU's initial gear (0..5; a value outside,
    such as the sensor-fault code 7, means neutral, as controller.tcu.tcu_reset has it); None if
    the frame has the wrong length."""
    codec = matrix.codec(GEAR_SOURCE[0])
    if len(msg.data) != codec.length:
        return None
    gear = int(codec.decode_dict(bytes(msg.data))[GEAR_SOURCE[1]])
    return gear if 0 <= gear <= N_GEARS else 0


def default_scenario(initial_gear: int, source: str) -> Scenario:
    """The TCU's default parameters, started engaged in `initial_gear` (0: neutral). Only what
    the TCU side uses matters here; the plant's fields are placeholders."""
    return Scenario(name="defaults", source=source, description="TCU defaults, initial gear from the trace",
                    duration_s=1.0, initial_gear=int(initial_gear), initial_w_e_rad_s=0.0, wear="b",
                    kiss_point_estimate_mm=None, grade_pct=0.0, events=())


def resolve_scenario(trace: Path, split: TraceFrames, matrix, scenario: str | Path | None = None):
    """(Scenario, description for replay.json): `scenario` if given, else scenario.toml beside
    the trace, else the defaults with the initial gear of the first PLANT_Actuation frame."""
    act_id = matrix.messages[GEAR_SOURCE[0]].frame_id
    first = next((m for m in split.plant if m.arbitration_id == act_id and initial_gear_of(matrix, m) is not None), None)
    trace_gear = initial_gear_of(matrix, first) if first is not None else None
    beside = trace.parent / SCENARIO_BESIDE
    if scenario is not None:
        s = load_scenario(scenario)
        info = {"used": "--scenario", "name": s.name, "file": s.source}
    elif beside.is_file():
        s = load_scenario(beside)
        info = {"used": f"{SCENARIO_BESIDE} beside the trace", "name": s.name, "file": s.source}
    else:
        if first is None:
            raise TraceReadError(f"{trace}: no PLANT_Actuation frame of the DBC's length to take the TCU's initial gear "
                                 f"from, and no {SCENARIO_BESIDE} beside it: give --scenario")
        s = default_scenario(trace_gear, str(trace))
        info = {"used": "defaults", "name": s.name, "file": None,
                "initial_gear_from": f"GearEngaged of the first PLANT_Actuation frame (t = {first.timestamp:.6f} s)"}
    info["initial_gear"] = s.initial_gear
    info["trace_initial_gear"] = trace_gear
    info["warnings"] = [] if trace_gear in (None, s.initial_gear) else [
        f"the scenario starts the TCU in gear {s.initial_gear}, the trace's first PLANT_Actuation reports gear {trace_gear}"]
    return s, info


# -- the replay -----------------------------------------------------------------------------------

class FrameFeed:
    """The TCU node's bus in a replay (python-can's recv/send): frames put into `queue` are
    received in order, copies of the frames sent are kept in `sent`, stamped with the trace
    time `now` of the frame being handled."""

    def __init__(self):
        self.queue: collections.deque = collections.deque()
        self.sent: list[can.Message] = []
        self.now = 0.0

    def recv(self, timeout: float | None = None):
        return self.queue.popleft() if self.queue else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # a copy, as a real bus sends the bytes: the node reuses its message objects
        self.sent.append(can.Message(timestamp=self.now, arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                     is_extended_id=msg.is_extended_id, dlc=msg.dlc))


def drive_tcu(matrix, side, plant_frames):
    """Feed `plant_frames` one at a time to a TcuNode on `side`'s records; returns the node and
    the frames it sent, by message name (each stamped with the trace time of its trigger)."""
    from hil.nodes.tcu_node import TcuNode

    feed = FrameFeed()
    node = TcuNode(matrix, feed, side, 0)  # no per-step log: the frames are the result
    for msg in plant_frames:
        feed.now = msg.timestamp
        feed.queue.append(msg)
        node.poll(0.0)
    names = {m.frame_id: m.name for m in matrix.messages.values()}
    got = {n: [] for n in TCU_TX}
    for msg in feed.sent:
        got.setdefault(names[msg.arbitration_id], []).append(msg)
    return node, got


# -- the comparison -------------------------------------------------------------------------------

def _digits(scale) -> int:
    return 0 if scale >= 1 else math.ceil(-math.log10(scale) - 1e-9)


def _value(layout, v):
    return int(v) if layout.identity else round(float(v), _digits(layout.scale))


def _raw(layout, v) -> int:
    return round((v - layout.offset) / layout.scale)


def tolerance_lsb(layout) -> int:
    """Allowed difference in raw units: one LSB for a scaled signal, none for a code (see the
    module docstring)."""
    return 0 if layout.identity else 1


def compare_frames(matrix, expected: dict, got: dict, names=TCU_TX) -> dict:
    """Compare the frames `got` with the frames `expected` (message name -> list of can.Message,
    each with its time stamp in s), k-th with k-th per message. Returns the comparison part of
    replay.json: `frames`, `tolerances`, `mismatches`, `mismatches_per_signal`,
    `first_divergence` and `first_divergence_per_signal`."""
    frames, tolerances, per_signal, first_per_signal = {}, {}, {}, {}
    first = None
    order = {n: i for i, n in enumerate(names)}

    def diverged(t, name, signal, exp, got_, kind, k):
        nonlocal first
        d = {"t_s": round(float(t), 6), "message": name, "signal": signal, "expected": exp, "got": got_,
             "kind": kind, "frame": k}
        if first is None or (d["t_s"], order[name]) < (first["t_s"], order[first["message"]]):
            first = d
        return d

    total = 0
    for name in names:
        codec = matrix.codec(name)
        layouts = codec.layouts
        tolerances[name] = {s.name: (0 if s.identity else s.scale) for s in layouts}
        counts = {s.name: 0 for s in layouts}
        firsts = {}
        exp_list, got_list = expected.get(name, []), got.get(name, [])
        n = min(len(exp_list), len(got_list))
        bad_frames = identical = 0
        for k in range(n):
            e, g = exp_list[k], got_list[k]
            identical += bytes(e.data) == bytes(g.data)
            if len(e.data) != codec.length or len(g.data) != codec.length:
                counts.setdefault("DLC", 0)
                counts["DLC"] += 1
                bad_frames += 1
                d = diverged(e.timestamp, name, "DLC", len(e.data), len(g.data), "length", k)
                firsts.setdefault("DLC", d)
                continue
            ev, gv = codec.decode(bytes(e.data)), codec.decode(bytes(g.data))
            frame_bad = False
            for s, a, b in zip(layouts, ev, gv):
                if abs(_raw(s, a) - _raw(s, b)) > tolerance_lsb(s):
                    counts[s.name] += 1
                    frame_bad = True
                    if s.name not in firsts:
                        firsts[s.name] = diverged(e.timestamp, name, s.name, _value(s, a), _value(s, b), "value", k)
            bad_frames += frame_bad
        missing_replay = len(exp_list) - n
        missing_trace = len(got_list) - n
        if missing_replay:
            diverged(exp_list[n].timestamp, name, None, "frame", None, "missing_in_replay", n)
        if missing_trace:
            diverged(got_list[n].timestamp, name, None, None, "frame", "missing_in_trace", n)
        frames[name] = {"in_trace": len(exp_list), "in_replay": len(got_list), "compared": n,
                        "mismatched_frames": bad_frames, "identical_bytes": identical, "missing_in_replay": missing_replay,
                        "missing_in_trace": missing_trace}
        per_signal[name] = counts
        first_per_signal[name] = firsts
        total += sum(counts.values()) + missing_replay + missing_trace
    return {"frames": frames, "tolerances": tolerances, "mismatches": total, "mismatches_per_signal": per_signal,
            "first_divergence": first, "first_divergence_per_signal": first_per_signal}


# -- the whole replay and its report ------------------------------------------------------------

@dataclass
class ReplayResult:
    report: dict
    sent: dict  # message name -> the replay's frames
    expected: dict  # message name -> the trace's frames of the TCU messages
    fed: list  # the trace's PLANT frames fed to the TCU

    @property
    def diverged(self) -> bool:
        return self.report["mismatches"] > 0


def replay_trace(trace: str | Path, dbc: str | Path | None = None, scenario: str | Path | None = None) -> ReplayResult:
    """Replay `trace` into a TCU built from the resolved scenario (see `resolve_scenario`) and
    compare; every bad input raises an InputError (one line naming the file)."""
    from hil.sim.rig import build_tcu_side  # numba: only once the inputs are known good

    trace = Path(trace)
    matrix = load_dbc(dbc if dbc is not None else DEFAULT_DBC)
    frames = read_trace(trace)
    split = split_trace(matrix, frames, str(trace))
    scen, scen_info = resolve_scenario(trace, split, matrix, scenario)
    side = build_tcu_side(scen)
    node, got = drive_tcu(matrix, side, split.plant)
    cmp = compare_frames(matrix, split.tcu, got)
    fed = collections.Counter(m.arbitration_id for m in split.plant)
    report = {
        "trace": str(trace),
        "dbc": str(matrix.path),
        "dbc_sha256": matrix.sha256,
        "scenario": scen_info,
        "frames_in_trace": split.n_frames,
        "fed_to_tcu": {m.name: fed.get(m.frame_id, 0) for m in matrix.sent_by("PLANT")},
        "unknown_frames": {"count": sum(split.unknown.values()),
                           "ids": {_id_text(i, x): c for (i, x), c in sorted(split.unknown.items())}},
        "ignored_frames": split.ignored,
        "tcu_frames_before_start": split.tcu_before_start,
        "t_start_s": round(split.plant[0].timestamp, 6),
        "t_end_s": round(split.plant[-1].timestamp, 6),
        "tcu_steps": node.j,
        "tcu_steps_with_invalid_inputs": node.n_invalid_steps,
        "tcu_node": node.counts(),
        "mismatches": cmp["mismatches"],
        "first_divergence": cmp["first_divergence"],
        "compared": cmp["frames"],
        "mismatches_per_signal": cmp["mismatches_per_signal"],
        "first_divergence_per_signal": cmp["first_divergence_per_signal"],
        "tolerances": cmp["tolerances"],
    }
    return ReplayResult(report, got, split.tcu, split.plant)


def summary_line(report: dict) -> str:
    """One line for the terminal."""
    c = report["compared"]
    frames = ", ".join(f"{n} {v['compared']} compared" for n, v in c.items())
    line = f"replay: {report['tcu_steps']} TCU steps on {sum(report['fed_to_tcu'].values())} PLANT frames; {frames}; "
    f = report["first_divergence"]
    if f is None:
        return line + "0 mismatches"
    where = f"{f['message']}.{f['signal']} expected {f['expected']}, got {f['got']}" if f["signal"] else \
        f"{f['message']} frame {f['frame']} {f['kind'].replace('_', ' ')}"
    return line + f"{report['mismatches']} mismatches; first at t = {f['t_s']:.6f} s: {where}"


def check_report_dir(out_dir: str | Path, force: bool = False) -> Path:
    """`out_dir` if replay.json can go there (missing or empty folder; with `force`, a folder
    holding a previous replay); OutputError otherwise. Checked before the replay starts."""
    out = Path(out_dir)
    if force and out.is_dir() and any(out.iterdir()):
        if not (out / REPORT).is_file():
            raise OutputError(f"{out}: folder exists and does not hold a previous replay (no {REPORT}); not replacing it")
        return out
    return check_out_dir(out, False)


def write_report(out_dir: str | Path, report: dict, force: bool = False, also=None) -> Path:
    """Write `DIR/replay.json` atomically: into a folder staged beside DIR, then renamed.
    `also(stage)`, if given, writes the report's other files into the staged folder."""
    out = check_report_dir(out_dir, force)
    with staged_folder(out, REPORT) as stage:
        with open(stage / REPORT, "w") as f:
            json.dump(report, f, indent=2, allow_nan=False)
            f.write("\n")
        if also is not None:
            also(stage)
    return out / REPORT


def write_replay_mf4(folder: Path, result: ReplayResult, dbc=None) -> None:
    """`folder`/signals.mf4: the trace's TCU and PLANT frames and the replay's TCU frames,
    decoded with the DBC, one channel group per message and side (`trace.`, `replay.`), to lay
    the expected and the replayed side by side in a measurement tool (hil.runs.mdf)."""
    from hil.runs.mdf import write_frames_mf4
    from hil.runs.outputs import MF4

    matrix = load_dbc(dbc if dbc is not None else DEFAULT_DBC)
    names = {m.frame_id: m.name for m in matrix.messages.values()}
    plant = {}
    for msg in result.fed:
        plant.setdefault(names[msg.arbitration_id], []).append(msg)
    groups = ([("trace", n, f) for n, f in plant.items()] + [("trace", n, f) for n, f in result.expected.items()]
              + [("replay", n, f) for n, f in result.sent.items()])
    write_frames_mf4(folder / MF4, matrix, groups, f"amt-hil replay of {result.report['trace']}")
