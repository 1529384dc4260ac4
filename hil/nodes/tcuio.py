"""The TCU node's signals in the number format of its TCU variant (controller.variants).

One node source serves every variant; typing picks per call what a signal crosses as:

- a float TCU (float64, float32): the decoded physical values (`rx["values"]`, `tx["values"]`),
  converted as a store converts, as before;
- the fixed-point TCU: the DBC's raw integers (`rx["raws"]`, `tx["raws"]`, the sender in raw
  mode), scaled to and from each field's Q format in integers (hil.can.qscale): the frames
  reach the integer step without a float between them, as issue 9 asks of an ECU that has no
  FPU;
- an integer field (gears, phase, flags): its raw, which is its value.

`received(like, rx, sc, i)`: receive port state `rx`'s signal i in the type of `like` (the
field it is stored into); `send(tx, sc, i, x)`: x as sender state `tx`'s signal i. `sc` is the
port's scaling record (hil.can.qscale.QSCALE; unused for a float TCU).
"""
from __future__ import annotations

from numba import types
from numba.extending import overload

from controller.precision import loaded_qtype
from hil.can.qscale import q_from_raw, raw_from_q


def received(like, rx, sc, i):
    """Signal i of receive state `rx` as a number of `like`'s type (jitted code only)."""
    raise TypeError("received: jitted code only")


def send(tx, sc, i, x):
    """`x` as signal i of sender state `tx` (jitted code only)."""
    raise TypeError("send: jitted code only")


@overload(received, inline="always")
def _received_typed(like, rx, sc, i):
    q = loaded_qtype()  # a float TCU's node never loads the fixed-point machinery
    if q is not None and isinstance(like, q.QType):
        q_of_raw = q.q_of_raw
        return lambda like, rx, sc, i: q_of_raw(like, q_from_raw(sc, i, rx["raws"][i]))
    if isinstance(like, types.Integer):
        return lambda like, rx, sc, i: rx["raws"][i]
    return lambda like, rx, sc, i: rx["values"][i]


@overload(send, inline="always")
def _send_typed(tx, sc, i, x):
    q = loaded_qtype()
    if q is not None and isinstance(x, q.QType):
        q_raw = q.q_raw

        def impl(tx, sc, i, x):
            tx["raws"][i] = raw_from_q(sc, i, q_raw(x))
        return impl
    if isinstance(x, types.Integer):
        def impl(tx, sc, i, x):
            tx["values"][i] = x
            tx["raws"][i] = x
        return impl

    def impl(tx, sc, i, x):
        tx["values"][i] = x
    return impl
