"""The run plot (hil.runs.plot): a figure redrawn with another run's data is the picture a new
figure draws of it, pixel for pixel, and bad signals are refused."""
from __future__ import annotations

import io

import numpy as np
import pytest

from hil.runs import plot
from hil.sim.cosim import simulate
from hil.sim.scenario import load_scenario


def _pixels(png: bytes) -> np.ndarray:
    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(png), format="png")


def _draw(signals, title) -> bytes:
    buf = io.BytesIO()
    plot.plot_run(signals, buf, title)
    return buf.getvalue()


def test_a_redrawn_figure_is_the_picture_of_a_new_one(monkeypatch):
    # a launch (other phases, another time span, other ranges) drawn before an upshift
    up = simulate(load_scenario("upshift-2-3")).signals
    launch = simulate(load_scenario("launch")).signals
    monkeypatch.setattr(plot, "_figure", None)
    fresh = _pixels(_draw(up, "upshift-2-3"))
    monkeypatch.setattr(plot, "_figure", None)
    first = _pixels(_draw(launch, "launch"))
    again = _pixels(_draw(up, "upshift-2-3"))
    assert plot._figure is not None  # the one figure was redrawn
    assert fresh.shape == again.shape
    assert not np.array_equal(first, again)
    np.testing.assert_array_equal(fresh, again)


def test_bad_signals_are_refused():
    with pytest.raises(ValueError, match="SIGNALS_DTYPE"):
        plot.plot_run(np.zeros(3), io.BytesIO(), "x")
    from hil.sim.signals import SIGNALS_DTYPE

    with pytest.raises(ValueError, match="empty"):
        plot.plot_run(np.zeros(0, SIGNALS_DTYPE), io.BytesIO(), "x")
