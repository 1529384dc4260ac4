"""A run's output folder, written all at once, and its metrics table for the terminal.

`RunFolder(out_dir, force)` stages the folder beside its target (`.NAME.XXXX.partial`) from
the start of the run, so that a HIL run's trace can be written into it while the run goes
(`trace.blf` by default). `commit(...)` writes `signals.csv`, `metrics.json`, `plot.png` and
`scenario.toml` (the resolved scenario, every parameter explicit: `amt-hil sim` and `run`
rerun it to the same metrics), and `signals.mf4` when asked (hil.runs.mdf), into the stage and renames it into place: an error or Ctrl-C
part-way never leaves a half-written file under the target's name.

A run that fails or is interrupted after it started recording keeps what is complete: the
stage, holding the closed trace and `incomplete.json` (why and how far the run got), is moved
into place without signals, metrics or plot. A run with nothing complete leaves no folder.

An existing target is refused unless `force`; with `force` it is replaced, but only if it is
empty or holds a previous run (`metrics.json` or `incomplete.json`), so that a mistyped
`--out ~` cannot delete a home folder.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from blocks.errors import InputError
from hil.sim.signals import write_csv

RUN_FILES = ("signals.csv", "metrics.json", "plot.png", "scenario.toml")
MF4 = "signals.mf4"  # the signals in MDF4, with --mf4 (hil.runs.mdf)
INCOMPLETE = "incomplete.json"
_RUN_MARKERS = ("metrics.json", INCOMPLETE)


class OutputError(InputError):
    """The output folder cannot be used; the message is one line naming it."""


def check_out_dir(out_dir: str | Path, force: bool) -> Path:
    """Fail early (before a long run) if `out_dir` could not receive the run's files."""
    out = Path(out_dir)
    if not str(out_dir):
        raise OutputError("--out: empty folder name")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(f"{out}: folder exists and is not empty (use --force to replace it)")
        if not any((out / m).is_file() for m in _RUN_MARKERS):
            raise OutputError(f"{out}: folder exists and does not hold a previous run (no metrics.json); not replacing it")
    parent = out.resolve().parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"{parent}: not a folder")
    return out


class RunFolder:
    """The output folder of one run, staged until `commit` (see the module docstring)."""

    def __init__(self, out_dir: str | Path, force: bool = False):
        self.out = check_out_dir(out_dir, force)
        self.force = force
        self.stage = stage_beside(self.out)
        self.done = False

    def staged(self, path: str | Path) -> Path | None:
        """Where `path` (as the user named it) is written while the run goes, if it lies inside
        the run folder; None if it lies elsewhere."""
        p = Path(path)
        try:
            rel = p.resolve().relative_to(self.out.resolve())
        except ValueError:
            return None
        if rel == Path("."):
            raise OutputError(f"{p}: is the run folder itself, not a file in it")
        if rel.parts[0] in RUN_FILES + (MF4, INCOMPLETE):
            raise OutputError(f"{p}: {rel.parts[0]} is one of the run's own files")
        dest = self.stage / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        return dest

    def commit(self, scenario, signals: np.ndarray, sim_wall_s: float | None, extra_metrics: dict | None = None,
               scenario_toml: str | None = None, plotter=None, mf4: bool = False) -> dict:
        """Write the run's files into the stage and move it into place; returns the metrics.

        `sim_wall_s` is the wall time of the stepping loop alone (s); `extra_metrics` are merged
        into metrics.json at the top level; `scenario_toml` is the resolved scenario; `plotter`
        a `hil.runs.plot.PlotAhead` started earlier, which draws plot.png while the other files
        are written (if it fails, the plot is drawn here); `mf4` also writes signals.mf4
        (hil.runs.mdf: check `require_asammdf` before the run)."""
        # numba (the metrics kernel) and matplotlib: only when a run is written, not for every command
        from hil.runs import plot
        from hil.runs.metrics import scenario_metrics

        title = f"{scenario.name}: {scenario.description}" if scenario.description else scenario.name
        if plotter is not None:
            plotter.submit(signals, self.stage / "plot.png", title)
        metrics = {"scenario": scenario.name, "source": scenario.source, **scenario_metrics(scenario, signals)}
        metrics["timing"] = {"sim_wall_s": sim_wall_s, "realtime_factor": realtime_factor(metrics["duration_s"], sim_wall_s)}
        if extra_metrics:
            metrics.update(extra_metrics)
        try:
            write_csv(self.stage / "signals.csv", signals)
            if mf4:
                from hil.runs.mdf import write_signals_mf4

                write_signals_mf4(self.stage / MF4, signals, metrics, scenario_toml)
            _write_json(self.stage / "metrics.json", metrics)
            if scenario_toml is not None:
                (self.stage / "scenario.toml").write_text(scenario_toml)
            if plotter is None or not plotter.wait():
                plot.plot_run(signals, self.stage / "plot.png", title)
            move_into_place(self.stage, self.out, lambda: check_out_dir(self.out, self.force))
        except OSError as e:
            self.discard()
            raise OutputError(f"{self.out}: cannot write the run's files ({e.strerror or e})") from None
        except BaseException:
            self.discard()
            raise
        self.done = True
        return metrics

    def abandon(self, reason: str, details: dict | None = None) -> Path | None:
        """The run failed or was interrupted: keep what is complete (a closed trace) in the
        folder with `incomplete.json`, or leave no folder. Returns the folder kept, if any."""
        if self.done:
            return None
        self.done = True
        if not any(self.stage.rglob("*")):
            shutil.rmtree(self.stage, ignore_errors=True)
            return None
        try:
            _write_json(self.stage / INCOMPLETE, {"reason": reason, **(details or {})})
            move_into_place(self.stage, self.out, lambda: check_out_dir(self.out, self.force))
        except (OSError, OutputError):
            shutil.rmtree(self.stage, ignore_errors=True)
            return None
        return self.out

    def discard(self) -> None:
        """Remove the stage and everything in it."""
        self.done = True
        shutil.rmtree(self.stage, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if not self.done:
            if exc_type is None:
                self.discard()
            else:
                reason = "interrupted (Ctrl-C)" if exc_type is KeyboardInterrupt else " ".join(str(exc).split()) or exc_type.__name__
                self.abandon(reason)
        return False


def write_run(out_dir: str | Path, scenario, signals: np.ndarray, sim_wall_s: float | None, force: bool = False,
              extra_metrics: dict | None = None, scenario_toml: str | None = None) -> dict:
    """Write a finished run's files into `out_dir` atomically; returns the metrics written."""
    with RunFolder(out_dir, force) as folder:
        return folder.commit(scenario, signals, sim_wall_s, extra_metrics, scenario_toml)


def _write_json(path: Path, doc: dict) -> None:
    with open(path, "w") as f:
        json.dump(doc, f, indent=2, allow_nan=False)
        f.write("\n")


def realtime_factor(duration_s: float, sim_wall_s: float | None) -> float | None:
    """Simulated seconds per wall-clock second (None if the wall time is unknown)."""
    if sim_wall_s is None or not math.isfinite(sim_wall_s) or sim_wall_s <= 0:
        return None
    return float(duration_s / sim_wall_s)


# -- whole files and staged folders: every command that writes one ---------------------------

def write_whole(path: Path, write) -> None:
    """`write(tmp)` writes the file into a temporary beside `path` (`.NAME.XXXX.partial`), which
    is then renamed onto it: a reader (or a process that dies part-way) sees the old file or the
    new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_whole(path: Path, doc: dict) -> None:
    """`doc` as indented JSON (no NaN: a strict reader must load it), whole (`write_whole`)."""
    write_whole(path, lambda tmp: tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n"))



def stage_beside(out: Path) -> Path:
    """A new empty folder beside `out` (`.NAME.XXXX.partial`), with the mode mkdir would give
    it (mkdtemp's is 0700), where a folder's files are written before it is moved into place."""
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=parent))
    except OSError as e:
        raise OutputError(f"{out}: cannot create ({e.strerror})") from None
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(stage, 0o777 & ~mask)
    return stage


def move_into_place(stage: Path, out: Path, recheck=None) -> None:
    """Rename `stage` to `out`; a folder already at `out` is replaced only after `recheck()`
    (the caller's check that it may be: it may have filled up since the command started) and
    only once the rename is sure: it is moved aside first and back if the rename fails."""
    try:
        os.rename(stage, out)  # atomic; also replaces an empty folder
        return
    except OSError:
        if not out.is_dir():
            raise
    if recheck is not None:
        recheck()
    old = stage.with_suffix(".old")
    os.rename(out, old)
    try:
        os.rename(stage, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_folder(out: Path, what: str, recheck=None):
    """`with staged_folder(out, "replay.json") as stage:` write the folder's files into `stage`;
    at the block's end it is moved into place whole (`move_into_place`); on any error or Ctrl-C
    it is removed, and `out` is as it was. An OSError becomes an OutputError naming `out` and
    `what` was being written."""
    stage = stage_beside(out)
    try:
        yield stage
        move_into_place(stage, out, recheck)
    except OSError as e:
        raise OutputError(f"{out}: cannot write {what} ({e.strerror or e})") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def format_table(metrics: dict) -> str:
    """The metrics as text: one row per shift, then the run's summary line."""
    cols = [
        ("shift", "", lambda s: f"{s['from_gear']}->{s['to_gear']}"),
        ("t_request", "s", lambda s: _num(s["t_request"], 3)),
        ("t_lockup", "s", lambda s: _num(s["t_lockup"], 3)),
        ("duration", "s", lambda s: _num(s["duration_s"], 3)),
        ("floor", "s", lambda s: "hopeless" if s.get("floor_hopeless") else _num(s.get("duration_floor_s"), 3)),
        ("/floor", "", lambda s: _num(s.get("floor_ratio"), 2)),
        ("energy", "J", lambda s: _num(s["energy_J"], 1)),
        ("slip_acc", "rad/s^2", lambda s: _num(s["slip_accel_lockup_rad_s2"], 1)),
        ("jerk_peak", "m/s^3", lambda s: _num(s["jerk_peak_m_s3"], 2)),
        ("w_e_min", "rad/s", lambda s: _num(s["w_e_min_rad_s"], 1)),
        ("outcome", "", lambda s: s["outcome"]),
    ]
    header = [name for name, _, _ in cols]
    units = [f"[{u}]" if u else "" for _, u, _ in cols]
    rows = [[fmt(s) for _, _, fmt in cols] for s in metrics["shifts"]]
    widths = [max(len(r[i]) for r in [header, units, *rows]) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [header, units, *rows]]
    if not rows:
        lines.append("(no shifts)")
    timing = metrics.get("timing", {})
    wall, rtf = timing.get("sim_wall_s"), timing.get("realtime_factor")
    speed = f"; stepping {wall:.3f} s wall, {rtf:.1f}x real time" if wall is not None and rtf is not None else ""
    done = "yes" if metrics["all_shifts_completed"] else "NO"
    reqs = metrics.get("driver_requests", [])
    served = sum(r["served"] for r in reqs)
    lines.append(
        f"{metrics.get('scenario', 'run')}: {metrics['n_shifts']} shift(s), all completed: {done}; "
        f"driver requests served: {served}/{len(reqs)}; "
        f"w_e min {_num(metrics['w_e_min_rad_s'], 1)} rad/s over {metrics['duration_s']:g} s{speed}"
    )
    return "\n".join(lines)


def _num(x, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"
