"""`amt-hil node tcu --bus BUS [--scenario SCENARIO] [--dbc FILE] [--max-steps N] [--idle-exit S] [--log FILE]
[--tcu float64|float32|fixed]`.

A TCU node alone on a bus: the controller behind its CAN ports (hil.nodes.tcu_node.TcuNode),
stepping lock-step on each tick the frames mark (PLANT_Actuation, or the next PLANT_Speeds
when a trigger was lost) exactly as in a HIL run, until SIGINT or SIGTERM, after N steps
(`--max-steps`; frames of later ticks are left unread), or after S seconds without any frame
(`--idle-exit`). Whatever plays PLANT frames onto the bus drives it: a PLANT node, another
team's plant, or a recorded trace (can-utils' `canplayer -I plant.log`).

Its parameters and initial state: `--scenario` (built-in name or .toml, e.g. a run folder's
resolved scenario.toml); without it the TCU's defaults, started in the gear the first
PLANT_Actuation frame reports (GearEngaged), as `amt-hil replay` does for a bare trace.

Once it listens it prints one line `amt-hil node tcu: ready on BUS ...` (a test or a script
waits for it before playing frames); on exit one summary line (steps, frames per message, E2E
errors) and, with `--log`, the same counts as JSON. A requested stop (signal, step limit, idle)
is a normal end: exit status 0.
"""
from __future__ import annotations

import argparse

from hil.cli.parser import UsageError, add_rt_arg, add_tcu_arg

POLL_S = 0.05  # longest wait in one poll: bounds how late a signal or the idle limit is seen
RCVBUF_BYTES = 8 << 20  # frames arrive while a step runs; the kernel's default holds a few hundred (capped at rmem_max)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed 1 or more steps)") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: allowed 1 or more steps")
    return n


def _positive_seconds(text: str) -> float:
    try:
        s = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds (allowed > 0)") from None
    if not s > 0 or s == float("inf"):
        raise argparse.ArgumentTypeError(f"{text}: allowed a finite number of seconds > 0")
    return s


def add_node(sub) -> None:
    p = sub.add_parser(
        "node",
        help="a TCU node alone on a bus, until stopped",
        description="Run the TCU node alone on BUS: it steps on each tick of PLANT frames it receives (lock-step, "
        "as in a HIL run) and replies with TCU_Command and TCU_Status, until SIGINT/SIGTERM, --max-steps or "
        "--idle-exit. Prints a ready line once it listens and a summary line on exit.",
    )
    p.add_argument("node", choices=("tcu",), metavar="NODE", help="tcu (the node that runs alone)")
    p.add_argument("--bus", required=True, metavar="BUS",
                   help="socketcan:vcan0 | virtual[:CHANNEL] (in-process only) | udp_multicast:239.74.163.2 "
                        "(only inside a private network namespace)")
    p.add_argument("--scenario", metavar="SCENARIO",
                   help="TCU parameters and initial state: built-in name or .toml; default the TCU's defaults with "
                        "the initial gear of the first PLANT_Actuation frame")
    p.add_argument("--dbc", metavar="FILE", help="CAN matrix (default: the packaged hil/amt.dbc)")
    p.add_argument("--max-steps", type=_positive_int, metavar="N", help="stop after N controller steps")
    p.add_argument("--idle-exit", type=_positive_seconds, metavar="S", help="stop after S seconds without any frame")
    p.add_argument("--log", metavar="FILE", help="write the node's counts as JSON to FILE on exit")
    add_rt_arg(p, "off")
    add_tcu_arg(p)
    p.set_defaults(func=cmd_node)


def _check_log(path):
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise UsageError(f"--log {p}: is a folder")
    if not p.resolve().parent.is_dir():
        raise UsageError(f"--log {p}: folder {p.resolve().parent} does not exist")
    return p


class _Watch:
    """The node's bus as the node sees it: counts the frames and notes when the last came, lets
    no frame through once `node` has made `limit` steps, and hands the first PLANT_Actuation
    frame to `on_first` before the node handles it (until `on_first` returns True)."""

    def __init__(self, bus, actuation_id: int, limit: int | None, on_first=None):
        import time

        self._clock = time.monotonic
        self.bus = bus
        self.actuation_id = actuation_id
        self.limit = limit
        self.on_first = on_first
        self.node = None
        self.n_frames = 0
        self.last_rx = self._clock()

    def recv(self, timeout=None):
        if self.limit is not None and self.node is not None and self.node.j >= self.limit:
            return None
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        self.n_frames += 1
        self.last_rx = self._clock()
        if (self.on_first is not None and msg.arbitration_id == self.actuation_id and not msg.is_extended_id
                and self.on_first(msg)):
            self.on_first = None
        return msg

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)


def summary(node, stopped_by: str, wall_s: float, unknown: int) -> dict:
    """What the node did, for the summary line and --log."""
    counts = node.counts()
    rx = [c for c in counts.values() if "received" in c]
    e2e = {k: sum(c[k] for c in rx) for k in ("crc_errors", "repeated", "wrong_sequence", "bad_length", "lost", "timeouts")}
    return {
        "node": "tcu", "stopped_by": stopped_by, "steps": node.j, "wall_s": round(wall_s, 3),
        "steps_with_invalid_inputs": node.n_invalid_steps, "unknown_frames": unknown,
        "e2e_errors": e2e["crc_errors"] + e2e["repeated"] + e2e["wrong_sequence"] + e2e["bad_length"],
        **{f"total_{k}": v for k, v in e2e.items()}, "frames": counts,
    }


def summary_line(s: dict) -> str:
    f = s["frames"]
    rx = ", ".join(f"{n} {c['received']}" for n, c in f.items() if "received" in c)
    tx = ", ".join(f"{n} {c['sent']}" for n, c in f.items() if "sent" in c)
    return (f"amt-hil node tcu: {s['steps']} steps ({s['stopped_by']}) in {s['wall_s']:.1f} s; received {rx}, "
            f"unknown {s['unknown_frames']}; sent {tx}; E2E errors {s['e2e_errors']} (CRC {s['total_crc_errors']}, "
            f"counter {s['total_repeated'] + s['total_wrong_sequence']}, length {s['total_bad_length']}), "
            f"lost {s['total_lost']}, timeouts {s['total_timeouts']}; steps with invalid inputs {s['steps_with_invalid_inputs']}")


def cmd_node(args) -> int:
    import json
    import os
    import signal
    import threading
    import time

    from hil.can.bus import enlarge_receive_buffer, open_bus, parse_bus
    from hil.can.dbc import DEFAULT_DBC, load_dbc
    from hil.sim.scenario import load_scenario

    from controller.variants import check_variant

    check_variant(args.tcu, "--tcu: ")
    from hil.nodes.realtime import apply_rt, check_rt

    check_rt(args.rt)
    spec = parse_bus(args.bus)
    matrix = load_dbc(args.dbc or DEFAULT_DBC)
    scenario = load_scenario(args.scenario) if args.scenario else None
    log = _check_log(args.log) if args.log else None

    from controller.tcu import tcu_reset
    from hil.nodes.tcu_node import TcuNode
    from hil.runs.replay import default_scenario, initial_gear_of
    from hil.sim.rig import build_tcu_side

    side = build_tcu_side(scenario if scenario is not None else default_scenario(0, "defaults"), variant=args.tcu)
    info = {"used": "--scenario", "name": scenario.name, "file": scenario.source} if scenario is not None else \
        {"used": "defaults", "name": "defaults", "file": None, "initial_gear": None}

    def first_gear(msg) -> bool:
        # before the node's first step only: later the TCU's own state is what it is
        if node.j > 0:
            return True
        gear = initial_gear_of(matrix, msg)
        if gear is None:
            return False
        tcu_reset(side.tcu_p, side.tcu_dw, side.tcu_y, gear)
        info["initial_gear"] = gear
        return True

    stop = threading.Event()
    stopped = {}

    def on_signal(signum, frame):
        stopped.setdefault("by", signal.Signals(signum).name)
        stop.set()

    bus = open_bus(spec)
    handlers = {}
    try:
        enlarge_receive_buffer(bus, RCVBUF_BYTES)
        act_id = matrix.messages["PLANT_Actuation"].frame_id
        watch = _Watch(bus, act_id, args.max_steps, None if scenario is not None else first_gear)
        node = TcuNode(matrix, watch, side, 0)  # loads the compiled step before it listens
        watch.node = node
        rt_got = apply_rt("tcu", args.rt, pin=False)  # a node alone: not pinned
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, on_signal)
        limits = [f"{args.max_steps} steps" if args.max_steps else None,
                  f"{args.idle_exit:g} s idle" if args.idle_exit else None]
        until = ", ".join(x for x in limits if x)
        print(f"amt-hil node tcu: ready on {spec} (pid {os.getpid()}, scenario {info['name']}); "
              f"stops on SIGINT/SIGTERM{', ' + until if until else ''}", flush=True)
        t0 = time.monotonic()
        watch.last_rx = t0
        wait = min(POLL_S, args.idle_exit) if args.idle_exit else POLL_S
        while True:
            if stop.is_set():
                reason = f"stopped by {stopped.get('by', 'a signal')}"
                break
            node.poll(wait)
            if args.max_steps and node.j >= args.max_steps:
                reason = "max steps reached"
                break
            if args.idle_exit and time.monotonic() - watch.last_rx >= args.idle_exit:
                reason = f"no frame for {args.idle_exit:g} s"
                break
        wall = time.monotonic() - t0
    finally:
        for sig, old in handlers.items():
            signal.signal(sig, old)
        bus.shutdown()
    s = summary(node, reason, wall, node.n_unknown)
    s.update({"bus": str(spec), "scenario": info, "frames_seen": watch.n_frames, "tcu_variant": side.variant,
              "rt": rt_got})
    overflows = node.overflows()
    if overflows is not None:
        s["tcu_overflows"] = overflows
    print(summary_line(s), flush=True)
    if log is not None:
        from hil.runs.outputs import write_whole

        write_whole(log, lambda tmp: tmp.write_text(json.dumps(s, indent=2) + "\n"))
    return 0
