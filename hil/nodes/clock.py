"""Real-time pacing of the plant's 1 kHz tick against absolute deadlines.

A periodic Linux timerfd (CLOCK_MONOTONIC) with a timer slack of 1 ns: deadlines are the
kernel's, so a late tick does not push the following ones (no `sleep(dt)` drift), and the
number of expirations read back tells how many periods were missed (overruns). Python 3.11
has no os.timerfd_create, so the three libc calls go through ctypes. Where timerfd is not
available the pacer falls back to sleeping to absolute deadlines and says so.

DESIGN.md section 2: on the shared VMs this gives p99 lateness about 0.36 ms, worst about 1 ms.
Lateness is reported, never asserted.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import struct
import time

CLOCK_MONOTONIC = 1
PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def libc():
    """The C library through ctypes (errno kept), or None where there is none."""
    name = ctypes.util.find_library("c")
    return ctypes.CDLL(name, use_errno=True) if name else None


class Pacer:
    """Wait for successive absolute deadlines `period_s` apart, starting one period from now.

    `wait()` blocks until the next deadline and returns (lateness_s, missed) where missed is the
    number of whole periods that expired unseen (overruns).
    """

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.kind = "sleep"
        self._fd = -1
        c = libc()
        if c is not None and hasattr(c, "timerfd_create"):
            c.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
            fd = c.timerfd_create(CLOCK_MONOTONIC, 0)
            if fd >= 0:
                ns = int(round(period_s * 1e9))
                spec = _Itimerspec(_Timespec(0, ns), _Timespec(0, ns))
                if c.timerfd_settime(fd, 0, ctypes.byref(spec), None) == 0:
                    self._fd = fd
                    self.kind = "timerfd"
                else:
                    os.close(fd)
        self._t0 = time.monotonic()
        self._k = 0

    def wait(self) -> tuple[float, int]:
        self._k += 1
        if self._fd >= 0:
            expirations = struct.unpack("Q", os.read(self._fd, 8))[0]
            self._k += expirations - 1
            missed = expirations - 1
        else:
            deadline = self._t0 + self._k * self.period_s
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
            missed = max(0, int((time.monotonic() - deadline) / self.period_s))
            self._k += missed
        deadline = self._t0 + self._k * self.period_s
        return max(0.0, time.monotonic() - deadline), missed

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
