"""The run's plot, laid out like the paper's Fig. 10: (a) speeds, (b) bearing position,
(c) torques, on a shared time axis with the TCU's phases shaded.

`plot_run` draws on a matplotlib `Figure` with the Agg canvas (no pyplot) and a fixed layout
(margins for the legends outside the axes), which costs a fraction of constrained layout; the
figure is made once per process and redrawn with each run's data (a campaign's worst cases
cost half as much that way, the same pixels). matplotlib's import and first draw (fonts, mathtext) take about half a
second, as long as the rest of `amt-hil sim`: `PlotAhead` forks a child at the start of a
command that imports matplotlib and warms it up while the parent simulates, then draws the
run's plot when the signals arrive (the parent writes its other files meanwhile). Any failure
there and the parent draws the plot itself, as without it.
"""
from __future__ import annotations

import io
import os
import pickle
import select
import signal
import time
from pathlib import Path

import numpy as np

from blocks.codes import PHASE_NAMES, TICK_S
from hil.sim.signals import SIGNALS_DTYPE

WAIT_S = 60.0  # the longest a run waits for its plot from the child before drawing it itself

# ENGAGED is left white so that the shifts stand out.
PHASE_COLORS = {
    1: "#fdd9a0",  # slipping-opening
    2: "#c6dbef",  # synchronization
    3: "#d9f0c0",  # go-to-slipping
    4: "#f7c6c6",  # slipping-closing
    5: "#e0e0e0",  # neutral
    6: "#e7d4f0",  # safe
}


def figure_tools():
    """(Figure, FigureCanvasAgg, Patch) of matplotlib on its Agg backend: no pyplot, no global state."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on the rig or in CI
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    return Figure, FigureCanvasAgg, Patch


def plot_run(signals: np.ndarray, path, title: str) -> None:
    """Write a PNG of `signals` (a SIGNALS_DTYPE array) to `path` (a file name or a binary file)."""
    if signals.dtype != SIGNALS_DTYPE:
        raise ValueError(f"signals must have SIGNALS_DTYPE, got {signals.dtype}")
    if len(signals) == 0:
        raise ValueError("signals is empty: nothing to plot")
    global _figure
    if _figure is None:
        _figure = _RunFigure()
    _figure.draw(signals, path, title)


# the figure of this process, built on its first plot and redrawn with each run's data: a
# campaign's worst cases draw dozens, at half the cost of a new figure each (the axes, legends
# and mathtext are laid out once); the picture is the same (tests/runs/test_plot.py)
_figure = None

# (axes, signal, style, line width, label) of the three panels
_LINES = (
    (0, "w_e", "C0-", 1.4, r"$\omega_e$ engine"),
    (0, "w_c", "C1--", 1.4, r"$\omega_c$ clutch"),
    (0, "w_e_ref", "C0-.", 0.9, r"$\omega_e^{ref}$"),
    (0, "w_c_ref", "C1:", 1.1, r"$\omega_c^{ref}$"),
    (1, "x_c", "C2-", 1.4, r"$x_c$"),
    (1, "x_c_ref", "C2--", 0.9, r"$x_c^{ref}$"),
    (1, "x_kiss_est", "k:", 1.0, "kiss point estimate"),
    (2, "T_e", "C3-", 1.4, r"$T_e$ engine"),
    (2, "T_e_ref", "C3--", 0.9, r"$T_e^{ref}$"),
    (2, "T_c", "C4-", 1.1, r"$T_c$ clutch (true)"),
    (2, "T_c_hat", "C4:", 1.1, r"$\hat T_c$ TCU estimate"),
)


class _RunFigure:
    """The run plot's figure: its axes, lines and legends made once, redrawn per run."""

    def __init__(self):
        Figure, FigureCanvasAgg, self._patch = figure_tools()
        fig = self.fig = Figure(figsize=(10, 8.5))
        FigureCanvasAgg(fig)
        # fixed margins: the legends sit right of the axes, the phase legend below them
        fig.subplots_adjust(left=0.075, right=0.80, top=0.93, bottom=0.085, hspace=0.22)
        self.axes = fig.subplots(3, 1, sharex=True)
        empty = np.zeros(1)
        self.lines = [(self.axes[a].plot(empty, empty, style, lw=lw, label=label)[0], name)
                      for a, name, style, lw, label in _LINES]
        for ax, ylabel, panel in zip(self.axes, ("speed [rad/s]", "bearing position [mm]", "torque [N m]"),
                                     ("(a) engine and clutch speeds", "(b) throwout bearing position",
                                      "(c) engine and clutch torques")):
            ax.set_ylabel(ylabel)
            ax.set_title(panel, loc="left", fontsize=10)
            ax.grid(True, lw=0.3, alpha=0.6)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
        self.axes[2].set_xlabel("time [s]")
        self.spans = []
        self.phase_legend = None

    def draw(self, s: np.ndarray, path, title: str) -> None:
        t = s["t"]
        for line, name in self.lines:
            line.set_data(t, s[name])
        for span in self.spans:
            span.remove()
        self.spans, present = _shade_phases(s["phase"], t, self.axes)
        for ax in self.axes:
            ax.relim()
            ax.autoscale_view()
        self.axes[2].set_xlim(t[0], t[-1])
        if self.phase_legend is not None:
            self.phase_legend.remove()
            self.phase_legend = None
        if present:
            handles = [self._patch(facecolor=PHASE_COLORS[p], label=PHASE_NAMES[p].lower().replace("_", "-"))
                       for p in present]
            self.phase_legend = self.fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
                                                frameon=False)
        self.fig.suptitle(title)
        self.fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})  # fast zlib: ~20 ms less, a larger file


def _warm_up() -> None:
    """Import matplotlib and draw a little mathtext (fonts, the parser, Agg) into memory."""
    Figure, FigureCanvasAgg, _ = figure_tools()
    fig = Figure(figsize=(1, 1))
    FigureCanvasAgg(fig)
    fig.text(0.1, 0.5, r"$\omega_e^{ref}\ \hat T_c$ [N m]")
    fig.savefig(io.BytesIO(), dpi=20)


class PlotAhead:
    """`plot_run` in a child forked now, warmed up while the parent works (module docstring).

    `submit(signals, path, title)` hands it the run's signals; `wait()` is True once the child
    wrote the plot, False if it failed or could not start (then the caller draws it);
    `cancel()` ends a child that is still there. The child never prints."""

    def __init__(self):
        self.pid = None
        self._w = None
        if not hasattr(os, "fork"):
            return
        try:
            r, w = os.pipe()
            pid = os.fork()
        except OSError:
            return
        if pid == 0:  # the child: it only ever leaves through os._exit
            code = 1
            try:
                os.close(w)
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, 1)
                os.dup2(null, 2)
                _warm_up()
                with os.fdopen(r, "rb") as f:
                    job = pickle.load(f)
                plot_run(*job)
                code = 0
            except BaseException:  # noqa: BLE001  any failure: the parent draws the plot itself
                code = 1
            finally:
                os._exit(code)
        os.close(r)
        self.pid, self._w = pid, w

    def submit(self, signals: np.ndarray, path: str | Path, title: str) -> None:
        if self._w is None:
            return
        try:
            with os.fdopen(self._w, "wb") as f:
                pickle.dump((np.ascontiguousarray(signals), str(path), title), f, protocol=pickle.HIGHEST_PROTOCOL)
        except OSError:  # the child is gone (BrokenPipeError): wait() says so
            pass
        self._w = None

    def wait(self, timeout_s: float = WAIT_S) -> bool:
        if self.pid is None:
            return False
        if self._w is not None:
            os.close(self._w)  # nothing submitted: the child fails on the empty pipe
            self._w = None
        pid, self.pid = self.pid, None
        try:
            done, status = _waitpid(pid, timeout_s)
            if not done:  # stuck (a lock held by another thread at the fork): give up on it
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return False
        except (ChildProcessError, ProcessLookupError):
            return False
        return os.waitstatus_to_exitcode(status) == 0

    def cancel(self) -> None:
        if self.pid is None:
            return
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.wait()


def _waitpid(pid: int, timeout_s: float) -> tuple[bool, int]:
    """(True, wait status) once child `pid` has exited, (False, 0) after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    try:
        while True:
            got, status = os.waitpid(pid, os.WNOHANG)
            if got:
                return True, status
            left = deadline - time.monotonic()
            if left <= 0:
                return False, 0
            if fd is not None:
                select.select([fd], [], [], left)
            else:
                time.sleep(min(left, 0.002))
    finally:
        if fd is not None:
            os.close(fd)


def _shade_phases(phase: np.ndarray, t: np.ndarray, axes) -> tuple[list, list[int]]:
    """Shade each stretch of a non-ENGAGED phase; returns the patches and the phase codes
    shown, in order."""
    edges = np.flatnonzero(np.diff(phase)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(phase)]])
    dt = TICK_S
    patches = []
    present: list[int] = []
    for a, b in zip(starts, ends):
        code = int(phase[a])
        color = PHASE_COLORS.get(code)
        if color is None:
            continue
        for ax in axes:
            patches.append(ax.axvspan(t[a], t[b - 1] + dt, color=color, lw=0, zorder=0))
        if code not in present:
            present.append(code)
    return patches, sorted(present)
