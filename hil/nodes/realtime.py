"""What a Linux HIL rig does for its real-time nodes (`amt-hil run --rt`, docs/hil.md "Real
time"): SCHED_FIFO priorities, one core per node, memory locked, the garbage collector frozen.

`--rt auto` (the default of a real-time run) applies each measure the machine allows and
reports which it got; `on` makes any refused measure an error before the run; `off` applies
none. Lock-step runs apply none whatever `--rt` says: their timing is the plant's frames, not a
clock. metrics.json's `hil.rt` says what each node got, either way.

- Scheduling: `os.sched_setscheduler(0, SCHED_FIFO, priority)`, the plant at PRIORITY["plant"]
  and the TCU one below (a node preempted by the other waits for what it needs anyway), the
  supervisor and its trace recorder left at SCHED_OTHER: they run when both nodes wait.
  FIFO at these priorities is safe while both nodes keep their deadlines: they block between
  ticks (the plant on its timerfd, the TCU on its socket). A node that is always late never
  blocks and keeps its core (docs/hil.md: use `--rt off` on a machine that cannot keep 1 kHz).
- Cores: with two or more CPUs, the plant on the first allowed one and the TCU on the second
  (`os.sched_setaffinity`): neither node's tick waits for the other to be descheduled. One
  process (the virtual bus) is not pinned.
- Memory: `mlockall(MCL_CURRENT | MCL_FUTURE)` through ctypes, so no page of a node is paged
  out or faulted in lazily mid-run.
- The garbage collector: hil.nodes.runner freezes the heap for every run (`_FrozenHeap`).

cyclictest at the same priority and period is this machine's floor (bench/rt_floor.py).
"""
from __future__ import annotations

import ctypes
import os

from blocks.errors import RunError
from hil.nodes.clock import libc

RT_MODES = ("auto", "on", "off")
PRIORITY = {"plant": 80, "tcu": 79}  # SCHED_FIFO, 1..99; cyclictest's comparison runs at the plant's
MCL_CURRENT, MCL_FUTURE = 1, 2


class RtError(RunError):
    """`--rt on` and a measure the machine refuses (one line naming it)."""


def _cpu_for(role: str, pin: bool):
    if not pin:
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    return cpus[0] if role == "plant" else cpus[1]


def apply_rt(role: str, mode: str, pin: bool = True) -> dict:
    """Apply the real-time measures to this process as node `role` ("plant" or "tcu") under
    `mode` (RT_MODES); returns what it got ({"sched", "priority", "cpu", "mlockall",
    "refused"}); RtError in mode "on" if a measure is refused. `pin`: one core per node."""
    got = {"mode": mode, "sched": "SCHED_OTHER", "priority": 0, "cpu": None, "mlockall": False, "refused": []}
    if mode == "off":
        return got
    cpu = _cpu_for(role, pin)
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            got["cpu"] = cpu
        except OSError as e:
            got["refused"].append(f"sched_setaffinity cpu {cpu}: {e.strerror}")
    c = libc()
    if c is None or c.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno() if c is not None else 0
        got["refused"].append(f"mlockall: {os.strerror(err) if err else 'no libc'}")
    else:
        got["mlockall"] = True
    prio = PRIORITY[role]
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        got["sched"], got["priority"] = "SCHED_FIFO", prio
    except OSError as e:
        got["refused"].append(f"SCHED_FIFO priority {prio}: {e.strerror}")
    if mode == "on" and got["refused"]:
        raise RtError(f"--rt on: {role} node: refused {'; '.join(got['refused'])} (use --rt auto to run without it)")
    return got


def release_rt() -> None:
    """Back to SCHED_OTHER and unlocked memory (a process that goes on after its run: the
    supervisor of an in-process run)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    c = libc()
    if c is not None:
        c.munlockall()


def check_rt(mode: str) -> None:
    """Before a run with `--rt on`: RtError if this machine refuses SCHED_FIFO or mlockall to
    this user (probed on this process and undone), so the run fails before it starts."""
    if mode not in RT_MODES:
        raise RtError(f"--rt {mode!r}: use one of {', '.join(RT_MODES)}")
    if mode != "on":
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError as e:
        raise RtError(f"--rt on: SCHED_FIFO refused ({e.strerror}); run as root or with CAP_SYS_NICE, "
                      "or use --rt auto") from None
    finally:
        os.sched_setscheduler(0, before[0], before[1])
    c = libc()
    if c is None or c.mlockall(MCL_CURRENT) != 0:
        raise RtError("--rt on: mlockall refused (RLIMIT_MEMLOCK or no CAP_IPC_LOCK), or use --rt auto")
    c.munlockall()
