"""The trace recorder: a passive listener on the bus that writes every frame, both directions,
through python-can's writers (the format from the file name: .blf, .asc, .log as candump
writes it, .trc, .mf4).

It runs in the supervising process (the runner), not in a node, so that the death of either
node cannot leave a half-written trace: the runner closes it on exit, on Ctrl-C and when a node
dies. The SQLite writer (.db) is refused (DESIGN.md section 2: it dropped frames in bursts).

A .mf4 trace (ASAM MDF4 bus logging, python-can's MF4Writer) is not written directly: that
writer writes its file only when it stops, so a run killed on the way would leave nothing. The
frames go to a candump log beside it (`FILE.mf4.log`, flushed after every drain: a killed run
leaves every frame drained so far in it), which `close` converts with python-can's own
converter (`python -m can.logconvert FILE.mf4.log FILE.mf4`) and then deletes. A log left
behind by a killed run is read by `amt-hil replay` as it is, or converted by the same command.

Time stamps: in lock-step the wall clock says nothing about simulated time, so each frame is
stamped with the simulated time of its tick (a tick starts with PLANT_Speeds, or, when a fault
kept that off the bus, with the next of the plant's other per-tick frames that follows one of
them without a PLANT_Speeds between: PLANT_Actuation) plus its real offset within the tick
(capped below 1 ms), so the trace shows the 1 ms schedule an ECU team expects. In real time the stamps are the bus's own, relative to the start of the run.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can

from blocks.codes import TICK_S
from blocks.errors import InputError

TRACE_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".mf4")


class TraceError(InputError):
    """The trace file cannot be written (one-line reason)."""


def require_asammdf(what: str) -> None:
    """TraceError naming the optional extra to install if asammdf is missing (`what`: the
    option asking). MDF4 files, bus logs (python-can's MF4Writer) and signals.mf4
    (hil.runs.mdf) alike are written with asammdf."""
    try:
        import asammdf  # noqa: F401
    except ImportError:
        raise TraceError(f"{what}: MDF4 needs the asammdf package, the optional extra 'mdf' "
                         "(pip install 'amt-hil[mdf]')") from None


def check_trace_path(path: str | Path, must_exist_folder: bool = True) -> Path:
    """`path` if a trace can be written there (format from its suffix); TraceError otherwise.
    `must_exist_folder=False` for a trace inside a run folder that is made with the run."""
    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise TraceError(f"--trace {p}: unknown trace format '{p.suffix}' (use one of {', '.join(TRACE_SUFFIXES)})")
    if p.is_dir():
        raise TraceError(f"--trace {p}: is a folder")
    if p.suffix.lower() == ".mf4":
        require_asammdf(f"--trace {p}")
    if must_exist_folder and not p.resolve().parent.is_dir():
        raise TraceError(f"--trace {p}: folder {p.resolve().parent} does not exist")
    return p


def mf4_stage(path: str | Path) -> Path:
    """The candump log a .mf4 trace is recorded into before its conversion."""
    p = Path(path)
    return p.with_name(p.name + ".log")


def convert_log(src: Path, dest: Path) -> None:
    """`src` converted into `dest` by python-can's can.logconvert (format from the suffixes)."""
    try:
        done = subprocess.run([sys.executable, "-m", "can.logconvert", str(src), str(dest)],
                              capture_output=True, text=True, timeout=3600)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise TraceError(f"--trace {dest}: can.logconvert did not run ({e}); the frames are in {src}") from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise TraceError(f"--trace {dest}: can.logconvert failed ({last}); the frames are in {src}")


class Recorder:
    def __init__(self, bus, path: str | Path | None, tick_frame_id: int, lockstep: bool, also_tick_ids=()):
        """`tick_frame_id`: the plant's first frame of a tick; `also_tick_ids`: its other
        once-per-tick frames, which start a tick when the first is missing."""
        self.bus = bus
        self.also_tick_ids = tuple(also_tick_ids)
        self._last_tick_id = None
        self.path = Path(path) if path else None
        self.mf4 = self.path is not None and self.path.suffix.lower() == ".mf4"
        self.writer = can.Logger(str(mf4_stage(self.path) if self.mf4 else self.path)) if self.path else None
        self.tick_frame_id = tick_frame_id
        self.lockstep = lockstep
        self.n_frames = 0
        self.by_id: dict[int, int] = {}
        self._k = -1
        self._t_tick = 0.0
        self._t0 = None

    def _stamp(self, msg: can.Message) -> None:
        if self._t0 is None:
            self._t0 = msg.timestamp
        if self.lockstep:
            i = msg.arbitration_id
            if i == self.tick_frame_id or (i in self.also_tick_ids and self._last_tick_id == i):
                self._k += 1
                self._t_tick = msg.timestamp
            if i == self.tick_frame_id or i in self.also_tick_ids:
                self._last_tick_id = i
            offset = min(max(msg.timestamp - self._t_tick, 0.0), 0.9 * TICK_S)
            msg.timestamp = max(self._k, 0) * TICK_S + offset
        else:
            msg.timestamp -= self._t0

    def take(self, msg: can.Message) -> None:
        self._stamp(msg)
        msg.channel = None  # the writers' own channel numbering (the virtual bus names it by string)
        self.n_frames += 1
        self.by_id[msg.arbitration_id] = self.by_id.get(msg.arbitration_id, 0) + 1
        if self.writer is not None:
            self.writer.on_message_received(msg)

    def drain(self, timeout_s: float = 0.0) -> int:
        """Write every frame waiting (the first wait up to `timeout_s`). Returns the count."""
        n = 0
        msg = self.bus.recv(timeout=timeout_s)
        while msg is not None:
            self.take(msg)
            n += 1
            msg = self.bus.recv(timeout=0.0)
        if n and self.mf4:
            self.writer.file.flush()
        return n

    def close(self) -> None:
        if self.writer is not None:
            self.writer.stop()
            self.writer = None
            if self.mf4:
                stage = mf4_stage(self.path)
                convert_log(stage, self.path)
                stage.unlink()
