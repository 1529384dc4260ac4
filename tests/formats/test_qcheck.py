"""The Q formats' ranges hold the TCU's states through whole closed-loop runs: with every float
state stored in its format after every step (hil.formats.qcheck), no store saturates, in every
built-in scenario and the envelope sample the formats were measured on, and the runs take the
same phase sequence as float64."""
from hil.formats.backtoback import compare
from hil.formats.qcheck import quantize_words, run_quantized
from hil.formats.ranges import sample_scenarios
from hil.sim.cosim import run_rig
from hil.sim.rig import build_rig

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: the fixed-point TCU stepped through every scenario


def test_states_stored_in_their_q_formats_never_overflow():
    for name, sc in sample_scenarios().items():
        sig, overflows = run_quantized(sc)
        assert sum(overflows.values()) == 0, (name, {k: v for k, v in overflows.items() if v})
        assert compare(run_rig(build_rig(sc)).signals, sig)["phase_sequence_equal"], name


def test_quantize_words_rounds_to_the_grid_and_counts_clamps():
    w = np.array([0.3, -0.3, 0.25, -0.25, 100.0, -100.0, 7.0])
    idx = np.arange(7)
    scale = np.full(7, 4.0)                    # 2 fraction bits
    qmin, qmax = np.full(7, -128.0), np.full(7, 127.0)  # LSB: +-32
    sig = np.array([0, 0, 0, 0, 1, 1, 2])
    ov = np.zeros(3, np.int64)
    quantize_words(w, idx, scale, qmin, qmax, sig, ov)
    assert w.tolist() == [0.25, -0.25, 0.25, -0.25, 31.75, -32.0, 7.0]
    assert ov.tolist() == [0, 2, 0]
