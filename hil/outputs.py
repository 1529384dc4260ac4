"""A run's output folder, written all at once, and its metrics table for the terminal.

`write_run` writes `signals.csv`, `metrics.json` and `plot.png` (plus whatever `extra_files`
adds, e.g. a HIL run's CAN trace) into a temporary folder beside the target, then renames it
into place: an error or Ctrl-C part-way leaves no half-written folder. An existing target is
refused unless `force`; with `force` it is replaced, but only if it is empty or holds a previous
run (a `metrics.json`), so a mistyped `--out ~` cannot delete a home folder.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from hil.metrics import compute_metrics
from hil.signals import write_csv

RUN_FILES = ("signals.csv", "metrics.json", "plot.png")


class OutputError(ValueError):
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
        if not (out / "metrics.json").is_file():
            raise OutputError(f"{out}: folder exists and does not hold a previous run (no metrics.json); not replacing it")
    parent = out.resolve().parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"{parent}: not a folder")
    return out


def write_run(
    out_dir: str | Path,
    scenario,
    signals: np.ndarray,
    sim_wall_s: float | None,
    force: bool = False,
    extra_metrics: dict | None = None,
    extra_files: Callable[[Path], None] | None = None,
    dt_s: float = 0.001,
) -> dict:
    """Write the run's files into `out_dir` atomically; returns the metrics written.

    `sim_wall_s` is the wall time of the stepping loop alone (s); `extra_metrics` are merged
    into metrics.json at the top level; `extra_files(folder)` may write more files into the
    temporary folder before it is renamed into place."""
    from hil.plot import plot_run  # matplotlib: only when a run is written, not for every command

    out = check_out_dir(out_dir, force)
    metrics = {"scenario": scenario.name, "source": scenario.source, **compute_metrics(signals, dt_s)}
    metrics["timing"] = {"sim_wall_s": sim_wall_s, "realtime_factor": realtime_factor(metrics["duration_s"], sim_wall_s)}
    if extra_metrics:
        metrics.update(extra_metrics)

    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=parent))
    except OSError as e:
        raise OutputError(f"{out}: cannot create ({e.strerror})") from None
    try:
        _apply_umask(tmp)
        write_csv(tmp / "signals.csv", signals)
        with open(tmp / "metrics.json", "w") as f:
            json.dump(metrics, f, indent=2, allow_nan=False)
            f.write("\n")
        plot_run(signals, tmp / "plot.png", f"{scenario.name}: {scenario.description}" if scenario.description else scenario.name)
        if extra_files is not None:
            extra_files(tmp)
        _move_into_place(tmp, out, force)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{out}: cannot write the run's files ({e.strerror or e})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return metrics


def realtime_factor(duration_s: float, sim_wall_s: float | None) -> float | None:
    """Simulated seconds per wall-clock second (None if the wall time is unknown)."""
    if sim_wall_s is None or not math.isfinite(sim_wall_s) or sim_wall_s <= 0:
        return None
    return float(duration_s / sim_wall_s)


def _apply_umask(folder: Path) -> None:
    # mkdtemp makes the folder private (0700); the run's folder should look like one mkdir made
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(folder, 0o777 & ~mask)


def _move_into_place(tmp: Path, out: Path, force: bool) -> None:
    try:
        os.rename(tmp, out)  # atomic; also replaces an empty folder
        return
    except OSError:
        if not out.is_dir():
            raise
    check_out_dir(out, force)  # the folder may have filled up while the run was going
    old = tmp.with_suffix(".old")
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def format_table(metrics: dict) -> str:
    """The metrics as text: one row per shift, then the run's summary line."""
    cols = [
        ("shift", "", lambda s: f"{s['from_gear']}->{s['to_gear']}"),
        ("t_request", "s", lambda s: _num(s["t_request"], 3)),
        ("t_lockup", "s", lambda s: _num(s["t_lockup"], 3)),
        ("duration", "s", lambda s: _num(s["duration_s"], 3)),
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
