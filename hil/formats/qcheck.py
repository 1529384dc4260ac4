"""The Q formats of controller.qformats put to the closed loop: the float64 TCU with every
float state word (DW: integrators, observer and filter states, references, loop telemetry, the
bias fit's means, the kiss buffer) stored in its Q format after every step, round to nearest on
the format's grid and saturated into its integer range, each clamp counted per signal.

This is a storage check of the formats, not the fixed-point TCU: the arithmetic between two
stores is float64 and the inputs and parameters are not quantised (docs/controller.md 10.3).
It answers whether the formats' resolution and range hold the controller's states through
whole runs: `run_quantized(scenario)` returns the signals and the overflow count per signal.
"""
from __future__ import annotations

import math

import numpy as np

from blocks.jit import njit
from controller.qformats import FORMATS
from controller.tcu import TCU_DW
from hil.formats.ranges import BIAS_SUMS, LOOP_COLS, LOOP_ROWS


def _word_formats():
    """(word index, scale 2^frac, qmin, qmax, signal id) per float word of TCU_DW, and the names."""
    rows, names = [], []
    for f in TCU_DW.names:
        sub, off = TCU_DW.fields[f][:2]
        base, shape = sub.subdtype if sub.subdtype else (sub, ())
        if base != np.float64:
            continue
        n = int(np.prod(shape)) if shape else 1
        for j in range(n):
            if shape == (3, 4):
                name = f"dw.{f}.{LOOP_ROWS[j // 4]}.{LOOP_COLS[j % 4]}"
            elif f == "bias_acc":
                name = f"dw.{f}.{BIAS_SUMS[j]}"
            else:
                name = f"dw.{f}"
            _, _, storage, frac, _ = FORMATS[name]
            if storage == "int":
                continue  # a 0/1 flag held in a float (loop_info's limit): exact in any format
            bits = 31 if storage == "int32" else 63
            if name not in names:
                names.append(name)
            rows.append((off // 8 + j, 2.0 ** frac, -(2.0 ** bits), 2.0 ** bits - 1, names.index(name)))
    assert TCU_DW.itemsize % 8 == 0 and all(TCU_DW.fields[f][0].base.itemsize == 8 for f in TCU_DW.names)
    idx = np.array([r[0] for r in rows], np.int64)
    scale = np.array([r[1] for r in rows])
    qmin = np.array([r[2] for r in rows])
    qmax = np.array([r[3] for r in rows])
    sig = np.array([r[4] for r in rows], np.int64)
    return (idx, scale, qmin, qmax, sig), names


@njit
def quantize_words(w, idx, scale, qmin, qmax, sig, overflows):
    """Store each word w[idx[j]] on the grid 1/scale[j], rounded to nearest (ties up), clamped
    to [qmin, qmax] LSB with overflows[sig[j]] counting each clamp. NaN stays NaN (the TCU's
    own checks handle it)."""
    for j in range(idx.shape[0]):
        v = w[idx[j]] * scale[j]
        q = math.floor(v + 0.5)
        if q > qmax[j]:
            q = qmax[j]
            overflows[sig[j]] += 1
        elif q < qmin[j]:
            q = qmin[j]
            overflows[sig[j]] += 1
        w[idx[j]] = q / scale[j]


def run_quantized(scenario):
    """(signals, {signal: overflows}) of `scenario`'s closed loop with the TCU's states stored in
    their Q formats after every step."""
    from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_ticks
    from hil.sim.rig import build_rig

    tabs, names = _word_formats()
    rig = build_rig(scenario)
    ts = rig.tcu
    base = ts.tcu_dw.base
    assert base is not None and base.dtype == TCU_DW and base.shape == (1,)
    words = base.view(np.float64)
    overflows = np.zeros(len(names), np.int64)
    args = loop_args(rig)
    sig = args[-1]
    quantize_words(words, *tabs, overflows)
    for k in range(rig.n_ticks):
        run_ticks(*args, k, 1, DRIVER_PERIOD_TICKS)
        quantize_words(words, *tabs, overflows)
    return sig, dict(zip(names, overflows.tolist()))
