"""`amt-hil run`: a HIL run of a scenario, the PLANT node and the TCU node on a bus.

- `virtual`: both nodes in this process, stepped in lock-step order in one thread (the
  embedded default where no vcan exists); same frames, same trace.
- `socketcan:<channel>`, `udp_multicast:<group>`: each node its own process (spawned), sharing
  nothing but the bus; this process supervises them and records the trace. It stops both on
  exit, on Ctrl-C and as soon as either dies (checked every 20 ms), and reports which one.

Modes: `lockstep` (the plant waits for the TCU's reply to tick k before integrating tick k;
deterministic) and `realtime` (1 kHz against absolute deadlines, hil.nodes.clock.Pacer; a late reply
means the last command is held and the tick is counted late).

The result merges the plant node's signals (truth and the commands it received) with the TCU
node's log (references, estimates, status) by the TCU step each command came from (known from
the alive counter), and adds a `hil` section of timing and bus statistics to the metrics.
"""
from __future__ import annotations

import gc
import json
import multiprocessing as mp
import os
import signal
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blocks.codes import TICK_S
from blocks.errors import RunError
from hil.can.bus import BusSpec, enlarge_receive_buffer, open_bus
from hil.can.busload import matrix_load
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.can.recorder import Recorder
from hil.nodes import spawned
from hil.nodes.clock import Pacer
from hil.nodes.realtime import apply_rt, check_rt, release_rt
from hil.sim.faults import window_ticks
from hil.sim.signals import LOOP_COLUMNS

MODES = ("lockstep", "realtime")
LOCKSTEP_REPLY_TIMEOUT_S = 1.0  # a lost reply costs this much; the VM runs ~20x slower; a dead TCU is caught by the supervisor
START_TIMEOUT_S = 600.0  # node start-up incl. numba import and cache load: minutes inside the emulated VM
SUPERVISE_PERIOD_S = 0.02
# the TCU stops once the bus is quiet for its idle time: this is slack for the emulated VM
# (STOP_TIMEOUT_ENV overrides it, in seconds)
TCU_STOP_TIMEOUT_S = 30.0
STOP_TIMEOUT_ENV = "AMT_HIL_TCU_STOP_TIMEOUT_S"
# Fault injection for the supervision tests: the TCU node process exits abruptly (status 3)
# once it has made this many steps. Not an option of the command line on purpose.
DIE_AT_ENV = "AMT_HIL_TCU_DIE_AT_STEP"
# Fault injection for the supervision tests: the TCU node ignores the supervisor's stop and
# keeps serving the bus (a hung node)
IGNORE_STOP_ENV = "AMT_HIL_TCU_IGNORE_STOP"


class HilError(RunError):
    """A HIL run failed (a node died, did not start, or the run was interrupted)."""


@dataclass
class HilResult:
    scenario: object
    signals: np.ndarray
    sim_wall_s: float
    hil: dict
    trace: Path | None
    injected: list | None = None  # per [[faults]] entry: what the nodes did (hil.nodes.inject), in file order
    # a fixed-point TCU's saturating stores (controller.fixedrecords.overflow_counts); None for a float one
    tcu_overflows: dict | None = None

    @property
    def realtime_factor(self) -> float:
        return len(self.signals) * TICK_S / self.sim_wall_s if self.sim_wall_s > 0 else float("inf")


# -- the nodes' loops (shared by the one-process and the two-process paths) -------------------

def _percentiles_ms(x, qs=(50, 99)):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {f"p{q}": None for q in qs} | {"max": None}
    out = {f"p{q}": float(np.percentile(x, q) * 1e3) for q in qs}
    out["max"] = float(x.max() * 1e3)
    return out


class _Timing:
    def __init__(self, n):
        self.t_pub = np.full(n, np.nan)
        self.lateness = np.full(n, np.nan)
        self.overruns = 0
        self.pacer = None

    def summary(self):
        period = np.diff(self.t_pub)
        return {
            "period_ms": _percentiles_ms(period),
            "lateness_ms": _percentiles_ms(self.lateness),
            "overruns": int(self.overruns),
            "pacer": self.pacer,
        }


def _plant_tick(plant, k, mode, timing, pacer, reply_timeout_s, between=None):
    plant.publish(k)
    timing.t_pub[k] = time.perf_counter()
    if between is not None:
        between()
    if mode == "lockstep":
        got = plant.await_command(k, reply_timeout_s)
    else:
        got = plant.await_command(k, max(0.0, pacer.period_s * 0.9 - (time.perf_counter() - timing.t_pub[k])))
    plant.apply_and_step(k, got)
    if pacer is not None:
        late, missed = pacer.wait()
        timing.lateness[k] = late
        timing.overruns += missed


class _FrozenHeap:
    """While a node's loop runs, the objects that exist at its start (numba's type registries
    and compiled code, numpy, the records: hundreds of thousands) are frozen out of the cyclic
    garbage collector (gc.freeze), which otherwise walks them all at every full collection,
    tens of ms each, triggered every few thousand frames by the loop's own short-lived
    objects: up to ~70 us a tick measured over udp_multicast, and lateness in real time. What
    the loop allocates is still collected; the heap is unfrozen after."""

    def __enter__(self):
        gc.collect()
        gc.freeze()
        return self

    def __exit__(self, *exc):
        gc.unfreeze()
        return False


def _plant_loop(plant, n, mode, timing, reply_timeout_s, between=None, gone=None) -> float:
    """Run the plant's `n` ticks; returns their wall time, s. The heap freeze (a full
    collection first: ~50 ms with numba loaded) is start-up: it comes before the clock and
    the real-time pacer start, so it neither counts in the per-tick cost nor makes the first
    deadlines late. `gone` (an Event, only where a fault kills the TCU): once set, a lock-step
    plant stops waiting for replies that cannot come (the supervisor killed the TCU)."""
    pacer = None
    try:
        with _FrozenHeap():
            pacer = Pacer(TICK_S) if mode == "realtime" else None
            timing.pacer = pacer.kind if pacer else None
            t0 = time.perf_counter()
            for k in range(n):
                if gone is not None and gone.is_set():
                    reply_timeout_s = 0.0
                    gone = None
                _plant_tick(plant, k, mode, timing, pacer, reply_timeout_s, between)
            return time.perf_counter() - t0
    finally:
        if pacer is not None:
            pacer.close()


def _merge(plant, tcu_log):
    sig = plant.sig
    idx = plant.cmd_step
    ok = (idx >= 0) & (idx < len(tcu_log))
    for name in ("target_gear", "tcu_status"):
        sig[name][ok] = tcu_log[name][idx[ok]]
        sig[name][~ok] = -1
    for src, dst in (("w_e_ref", "w_e_ref"), ("w_c_ref", "w_c_ref"), ("T_c_hat", "T_c_hat"), ("x_kiss_est", "x_kiss_est")):
        sig[dst][ok] = tcu_log[src][idx[ok]]
        sig[dst][~ok] = np.nan
    li = tcu_log["loop_info"]
    for name, r, c in LOOP_COLUMNS:
        sig[name][ok] = li[idx[ok], r, c]
        sig[name][~ok] = 0
    # by TCU step, not by command: a step whose command was lost still shows what it detected
    m = min(len(sig), len(tcu_log))
    sig["detectors_tcu"][:m] = tcu_log["detectors"][:m]
    sig["detectors_tcu"][m:] = 0
    return sig


@dataclass(frozen=True)
class _Tally:
    """What the two nodes counted over a run, as metrics.json's `hil` section reports it."""

    plant_counts: dict  # per message the PLANT node sent or received: its counts
    tcu_counts: dict
    plant: dict  # the plant node's n_late, n_safe_ticks and rtt_s (round trips, s)
    timing: dict  # the plant's tick timing summary (_Timing.summary)
    tcu_invalid: int  # TCU steps with invalid inputs
    withheld: int = 0  # frames the senders counted that faults kept off the bus, minus those they added


def _hil_section(spec, mode, matrix, n, recorder, tally: _Tally):
    """metrics.json's `hil` section of a run of `n` ticks on `spec` in `mode`."""
    plant, timing, withheld = tally.plant, tally.timing, tally.withheld
    counts = {}  # per message: the sender's count and the receiver's checks side by side
    for side in (tally.plant_counts, tally.tcu_counts):
        for name, c in side.items():
            counts.setdefault(name, {}).update(c)
    rx = [v for v in counts.values() if "received" in v]
    load = matrix_load(matrix)
    return {
        "bus": str(spec), "mode": mode, "processes": 2 if spec.cross_process else 1,
        "ticks": int(n), "late_replies": int(plant["n_late"]), "safe_ticks_plant": int(plant["n_safe_ticks"]),
        "tcu_steps_with_invalid_inputs": int(tally.tcu_invalid),
        **timing,
        "round_trip_ms": _percentiles_ms(plant["rtt_s"]),
        "frames": counts,
        "counter_errors": int(sum(v["repeated"] + v["wrong_sequence"] for v in rx)),
        "lost_frames": int(sum(v["lost"] for v in rx)),
        "crc_errors": int(sum(v["crc_errors"] for v in rx)),
        "timeouts": int(sum(v["timeouts"] for v in rx)),
        "trace_frames": recorder.n_frames,
        # frames the senders counted that the recorder's socket never got (it lost them while
        # not scheduled): a trace that is not the whole bus must say so
        "trace_frames_missing": max(0, int(sum(v.get("sent", 0) for v in counts.values())) - withheld - recorder.n_frames),
        "bus_load_worst_case_pct": round(100.0 * load.load, 2),
        "bus_bitrate_bit_s": matrix.bitrate_bit_s,
    }


# -- one process: the virtual bus ------------------------------------------------------------

class _NodeGate:
    """Pause and kill of the TCU node in one process: it is not polled while paused (its
    frames wait on its bus, as a stopped process's do) and never again once killed."""

    def __init__(self, scenario, n):
        from hil.nodes.inject import FaultSetupError, node_faults

        for f in node_faults(scenario.faults, "plant"):
            raise FaultSetupError(f"{scenario.source}: faults[{f.index}]: {f.kind} of the plant node needs a bus "
                                  "between two processes (socketcan, udp_multicast); on the virtual bus the plant "
                                  "is the loop itself")
        self.items = []
        for f in node_faults(scenario.faults, "tcu"):
            a, b = window_ticks(f, n, TICK_S)
            self.items.append((f, a, b if f.kind == "pause" else n, {"index": f.index, "seen": 0, "affected": 0,
                                                                      "first_tick": -1, "last_tick": -1}))

    def runs(self, k) -> bool:
        ok = True
        for f, a, b, r in self.items:
            if a <= k < b:
                ok = False
                r["seen"] += 1
                r["affected"] += 1
                r["first_tick"] = a if r["first_tick"] < 0 else r["first_tick"]
                r["last_tick"] = k
        return ok

    def results(self):
        return [r for *_, r in self.items]


def _combine(n_faults, *parts) -> list[dict]:
    """One dict per [[faults]] entry: the sums of what each node (or the supervisor) did."""
    out = [{"seen": 0, "affected": 0, "first_tick": -1, "last_tick": -1} for _ in range(n_faults)]
    for part in parts:
        for r in part:
            o = out[r["index"]]
            o["seen"] += r["seen"]
            o["affected"] += r["affected"]
            for key, pick in (("first_tick", min), ("last_tick", max)):
                if r[key] >= 0:
                    o[key] = r[key] if o[key] < 0 else pick(o[key], r[key])
            for key in r:
                if key not in o and key != "index":
                    o[key] = r[key]
    return out


def _run_in_process(scenario, spec, mode, matrix, trace, tcu_variant, rt="off"):
    from hil.nodes.plant_node import PlantNode
    from hil.nodes.tcu_node import TcuNode
    from hil.sim.rig import build_plant_side, build_tcu_side

    n = scenario.n_ticks
    channel = f"{spec.channel}-{os.getpid()}-{time.monotonic_ns()}"  # private to this run
    vspec = BusSpec("virtual", channel)
    buses = [open_bus(vspec) for _ in range(3)]
    recorder = Recorder(buses[2], trace, matrix.messages["PLANT_Speeds"].frame_id, mode == "lockstep",
                        (matrix.messages["PLANT_Actuation"].frame_id,))
    rt_got = None
    try:
        plant = PlantNode(matrix, buses[0], build_plant_side(scenario), n)
        if mode == "lockstep":
            plant.lock_step()
        tcu = TcuNode(matrix, buses[1], build_tcu_side(scenario, variant=tcu_variant), n)
        plant.install_faults(scenario.faults, matrix)
        tcu.install_faults(scenario.faults, matrix, n)
        timing = _Timing(n)
        # the TCU's own clock: one own tick per plant tick (a step if no frame came)
        if scenario.faults:
            gate = _NodeGate(scenario, n)
            between = lambda: (gate.runs(plant.k) and (tcu.poll(0.0), tcu.own_tick()), recorder.drain())
        else:
            gate, between = None, lambda: (tcu.poll(0.0), tcu.own_tick(), recorder.drain())
        rt_got = apply_rt("plant", rt, pin=False)  # one process: both nodes and the recorder, not pinned
        wall = _plant_loop(plant, n, mode, timing, 0.0, between=between)
        recorder.drain()
        plant_state = {"n_late": plant.n_late, "n_safe_ticks": plant.n_safe_ticks, "rtt_s": plant.rtt_s}
        sig = _merge(plant, tcu.log[: tcu.j])
        hil = _hil_section(spec, mode, matrix, n, recorder, _Tally(plant.counts(), tcu.counts(), plant_state, timing.summary(),
                                                                   tcu.n_invalid_steps, plant.withheld() + tcu.withheld()))
        hil["tcu_own_clock_steps"] = tcu.n_own_steps
        hil["rt"] = {"mode": rt, "process": rt_got}
        injected = _combine(len(scenario.faults), plant.fault_results(), tcu.fault_results(),
                            gate.results() if gate else [])
        return sig, wall, hil, injected, tcu.overflows()
    finally:
        if rt_got is not None and rt != "off":
            release_rt()
        recorder.close()
        for b in buses:
            b.shutdown()


# -- two processes: socketcan, udp_multicast -------------------------------------------------

def _child_setup():
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor decides when a node stops


def _mapped(path, like):
    """A plain array over a file mapped in memory (shared pages: the file holds what was
    written even if the process is killed), initialised to `like`."""
    mm = np.lib.format.open_memmap(path, "w+", like.dtype, like.shape)
    mm[...] = like
    return mm.view(np.ndarray)


def _tcu_main(scenario, spec, dbc_path, n, workdir, ready, stop, mode, tcu_variant, rt="off"):
    _child_setup()
    from hil.nodes.inject import fault_table
    from hil.nodes.tcu_node import TcuNode
    from hil.sim.rig import build_tcu_side

    matrix = load_dbc(dbc_path)
    bus = open_bus(spec)
    try:
        tcu = TcuNode(matrix, bus, build_tcu_side(scenario, variant=tcu_variant), n + 16)
        tcu.step_warm = None
        # the log and the fault table are files mapped in memory: what a killed node did is kept
        tcu.install_faults(scenario.faults, matrix, n, _mapped(Path(workdir) / "tcu_faults.npy", fault_table(len(scenario.faults))),
                           own_process=True)
        tcu.log = _mapped(Path(workdir) / "tcu_log.npy", tcu.log)
        die_at = int(os.environ.get(DIE_AT_ENV, "-1"))  # fault injection: see DIE_AT_ENV
        rt_got = apply_rt("tcu", rt)
        with _FrozenHeap():  # before `ready`: its collection is start-up, not the plant's first tick
            ready.set()
            own = TICK_S if mode == "realtime" else 0.0  # lock-step: the plant's frames are the clock
            stopped = (lambda: False) if os.environ.get(IGNORE_STOP_ENV) else stop.is_set
            served = tcu.serve(stopped, 0.01, die_at, own) if not 0 <= die_at <= tcu.j else "step"
        if served == "step":
            os._exit(3)
        tcu.poll(0.0)
        (Path(workdir) / "tcu_counts.json").write_text(json.dumps({
            "counts": tcu.counts(), "invalid": tcu.n_invalid_steps, "steps": tcu.j, "own_steps": tcu.n_own_steps,
            "overflows": tcu.overflows(), "rt": rt_got}))
    finally:
        bus.shutdown()


def _plant_main(scenario, spec, dbc_path, n, workdir, ready, tcu_ready, mode, tcu_gone=None, rt="off"):
    _child_setup()
    from hil.nodes.inject import fault_table
    from hil.nodes.plant_node import PlantNode
    from hil.sim.rig import build_plant_side

    matrix = load_dbc(dbc_path)
    bus = open_bus(spec)
    try:
        plant = PlantNode(matrix, bus, build_plant_side(scenario), n)
        if mode == "lockstep":
            plant.lock_step()
        w = Path(workdir)
        # signals, command steps and the fault table in files mapped in memory: what a killed node made is kept
        plant.install_faults(scenario.faults, matrix, _mapped(w / "plant_faults.npy", fault_table(len(scenario.faults))),
                             own_process=True)
        plant.sig = _mapped(w / "plant_sig.npy", plant.sig)
        plant.cmd_step = _mapped(w / "plant_cmd_step.npy", plant.cmd_step)
        rt_got = apply_rt("plant", rt)
        ready.set()
        if not tcu_ready.wait(START_TIMEOUT_S):
            raise HilError("TCU node did not start")
        timing = _Timing(n)
        wall = _plant_loop(plant, n, mode, timing, LOCKSTEP_REPLY_TIMEOUT_S, gone=tcu_gone)
        np.save(w / "plant_rtt.npy", plant.rtt_s)
        (w / "plant_state.json").write_text(json.dumps({
            "wall": wall, "n_late": plant.n_late, "n_safe_ticks": plant.n_safe_ticks,
            "counts": plant.counts(), "timing": timing.summary(), "rt": rt_got}))
    finally:
        bus.shutdown()


def _stop(proc, grace_s=3.0):
    if proc.is_alive():
        proc.terminate()
        proc.join(grace_s)
    if proc.is_alive():
        proc.kill()
        proc.join(1.0)


class _Supervised:
    """The supervisor's part of pause and kill in two processes: a node stops (SIGSTOP) or
    kills (SIGKILL) itself at the fault's first tick (hil.nodes.inject: exact, whatever the
    supervisor's view of the time); the supervisor sees it stopped and sends SIGCONT after the
    window's length in wall time, and takes the death of a node with a kill fault as planned."""

    def __init__(self, scenario, n, procs, tcu_gone=None):
        from hil.nodes.inject import node_faults

        self.tcu_gone = tcu_gone
        self.items = []
        for node, proc in procs.items():
            for f in node_faults(scenario.faults, node):
                a, b = window_ticks(f, n, TICK_S)
                self.items.append({"f": f, "proc": proc, "a": a, "b": b, "t_stop": None, "done": False,
                                   "r": {"index": f.index, "seen": 0, "affected": 0, "first_tick": -1, "last_tick": -1}})
        self.killed = set()

    @property
    def pending(self) -> bool:
        return any(not it["done"] for it in self.items)

    def act_on_death(self, k: int) -> set:
        """The names of the nodes killed as planned, after one more look (a node found dead)."""
        if self.pending:
            self.act(k)
        return self.killed

    def act(self, k: int) -> None:
        now = time.monotonic()
        for it in self.items:
            proc = it["proc"]
            if it["done"] or proc.pid is None:
                continue
            if it["f"].kind == "kill":
                if not proc.is_alive() and proc.exitcode == -signal.SIGKILL:
                    self.killed.add(proc.name)
                    it["done"] = True
                    if it["f"].target[0] == "tcu" and self.tcu_gone is not None:
                        self.tcu_gone.set()
            elif it["t_stop"] is None:
                if _stopped(proc.pid):
                    it["t_stop"], it["k_stop"] = now, k
            elif now - it["t_stop"] >= (it["b"] - it["a"]) * TICK_S:
                self.resume(it, k)

    def resume(self, it, k) -> None:
        os.kill(it["proc"].pid, signal.SIGCONT)
        it["done"] = True
        # the ticks the trace advanced while the node was stopped (a lock-step plant waits)
        it["r"]["seen"] = it["r"]["affected"] = max(0, k - it["k_stop"])
        it["r"]["last_tick"] = it["a"] + max(0, k - it["k_stop"]) - 1
        it["r"]["wall_s"] = round(time.monotonic() - it["t_stop"], 6)

    def release(self, k) -> None:
        """SIGCONT to every node still paused (before it is stopped for good)."""
        for it in self.items:
            if not it["done"] and it["t_stop"] is not None and it["proc"].is_alive():
                self.resume(it, k)

    def results(self):
        return [it["r"] for it in self.items]


def _stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP): state T in /proc/PID/stat."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except OSError:
        return False


def _stop_timeout_s() -> float:
    """TCU_STOP_TIMEOUT_S, or STOP_TIMEOUT_ENV's seconds (read before a run: a bad value fails first)."""
    raw = os.environ.get(STOP_TIMEOUT_ENV)
    if raw is None:
        return TCU_STOP_TIMEOUT_S
    try:
        s = float(raw)
    except ValueError:
        s = -1.0
    if not s > 0.0:
        raise HilError(f"{STOP_TIMEOUT_ENV}={raw!r}: a number of seconds above 0")
    return s


def _run_two_processes(scenario, spec, mode, matrix, trace, tcu_variant, rt="off"):
    import blocks.jit  # noqa: F401  settles the stale-cache check once, before two nodes race on it

    n = scenario.n_ticks
    stop_s = _stop_timeout_s()
    ctx = mp.get_context("spawn")
    rec_bus = open_bus(spec)
    # the recorder shares the cores with both nodes: its socket must hold what arrives while
    # it is not scheduled, or the trace misses frames the nodes did send
    enlarge_receive_buffer(rec_bus)
    recorder = Recorder(rec_bus, trace, matrix.messages["PLANT_Speeds"].frame_id, mode == "lockstep",
                        (matrix.messages["PLANT_Actuation"].frame_id,))
    workdir = tempfile.mkdtemp(prefix="amt-hil-")
    tcu_ready, plant_ready, stop = ctx.Event(), ctx.Event(), ctx.Event()
    kills_tcu = any(f.kind == "kill" and f.target == ("tcu",) for f in scenario.faults)
    tcu_gone = ctx.Event() if kills_tcu and mode == "lockstep" else None
    tcu = ctx.Process(target=spawned.run, name="tcu-node",
                      args=(_tcu_main, scenario, spec, matrix.path, n, workdir, tcu_ready, stop, mode, tcu_variant, rt))
    plant = ctx.Process(target=spawned.run, name="plant-node",
                        args=(_plant_main, scenario, spec, matrix.path, n, workdir, plant_ready, tcu_ready, mode, tcu_gone, rt))
    sup = _Supervised(scenario, n, {"tcu": tcu, "plant": plant}, tcu_gone)
    ticks = lambda: recorder.by_id.get(recorder.tick_frame_id, 0)
    try:
        tcu.start()
        plant.start()
        t_start = time.monotonic()
        while True:
            started = tcu_ready.is_set() and plant_ready.is_set()
            recorder.drain(0.001 if sup.pending and started else SUPERVISE_PERIOD_S)
            if sup.pending and started:
                sup.act(ticks())
            # a node that is gone may have died of its planned kill since the supervisor last
            # looked (it kills itself on its fault's tick): the supervisor looks once more first
            if not tcu.is_alive() and tcu.name not in sup.act_on_death(ticks()):
                raise HilError(f"TCU node died (exit code {tcu.exitcode}) after {ticks()} ticks")
            if not plant.is_alive():
                if plant.exitcode != 0 and plant.name not in sup.act_on_death(ticks()):
                    raise HilError(f"PLANT node died (exit code {plant.exitcode}) after {ticks()} ticks")
                break
            if not started and time.monotonic() - t_start > START_TIMEOUT_S:
                raise HilError(f"nodes did not start within {START_TIMEOUT_S:.0f} s")
        sup.release(ticks())
        stop.set()
        tcu.join(stop_s)
        recorder.drain(0.05)
        if tcu.is_alive():
            raise HilError(f"TCU node did not stop within {stop_s:g} s of the plant's end "
                           f"(still serving the bus after {ticks()} ticks)")
        if tcu.exitcode != 0 and tcu.name not in sup.killed:
            raise HilError(f"TCU node failed at exit (exit code {tcu.exitcode}) after {ticks()} ticks")
        w = Path(workdir)
        for label, proc, f in (("PLANT", plant, "plant_state.json"), ("TCU", tcu, "tcu_counts.json")):
            if proc.name not in sup.killed and not (w / f).exists():
                raise HilError(f"{label} node left no results ({f}) after {ticks()} ticks")
        if plant.name in sup.killed:  # what the plant made before it was killed
            sig_all = np.load(w / "plant_sig.npy")
            done = int(np.count_nonzero(np.abs(sig_all["t"] - np.arange(n) * TICK_S) < 1e-12 * (1 + np.arange(n))))
            done = max(1, done)
            state = {"n_late": 0, "n_safe_ticks": 0, "counts": {}, "wall": time.monotonic() - t_start,
                     "timing": _Timing(1).summary()}
            psig, pcmd, prtt = sig_all[:done].copy(), np.load(w / "plant_cmd_step.npy")[:done], np.full(done, np.nan)
        else:
            state = json.loads((w / "plant_state.json").read_text())
            psig, pcmd, prtt = np.load(w / "plant_sig.npy"), np.load(w / "plant_cmd_step.npy"), np.load(w / "plant_rtt.npy")
        log_all = np.load(w / "tcu_log.npy")
        if tcu.name in sup.killed:  # the steps a killed TCU made: those the plant heard of
            tcu_state = {"counts": {}, "invalid": 0, "overflows": None}
            tcu_log = log_all[: int(pcmd.max()) + 1 if len(pcmd) and pcmd.max() >= 0 else 0]
        else:
            tcu_state = json.loads((w / "tcu_counts.json").read_text())
            tcu_log = log_all[: tcu_state["steps"]]

        class _P:  # what _merge needs of the plant node
            sig = psig
            cmd_step = pcmd
        sig = _merge(_P, tcu_log)
        plant_state = {"n_late": state["n_late"], "n_safe_ticks": state["n_safe_ticks"], "rtt_s": prtt}
        from hil.nodes.inject import table_results, withheld

        ptab, ttab = np.load(w / "plant_faults.npy"), np.load(w / "tcu_faults.npy")
        hil = _hil_section(spec, mode, matrix, len(sig), recorder, _Tally(state["counts"], tcu_state["counts"], plant_state,
                                                                          state["timing"], tcu_state["invalid"],
                                                                          withheld(ptab) + withheld(ttab)))
        hil["tcu_own_clock_steps"] = int(tcu_state.get("own_steps", 0))
        hil["rt"] = {"mode": rt, "plant": state.get("rt"), "tcu": tcu_state.get("rt")}
        injected = _combine(len(scenario.faults), table_results(ptab), table_results(ttab), sup.results())
        return sig, state["wall"], hil, injected, tcu_state["overflows"]
    finally:
        stop.set()
        for it in sup.items:  # a stopped process cannot be terminated
            if it["proc"].pid is not None and it["proc"].is_alive():
                try:
                    os.kill(it["proc"].pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
        for p in (plant, tcu):
            _stop(p)
        recorder.close()
        rec_bus.shutdown()
        for f in Path(workdir).glob("*"):
            f.unlink()
        os.rmdir(workdir)


def run_hil(scenario, spec: BusSpec, mode: str, trace=None, dbc_path=DEFAULT_DBC,
            tcu_variant: str = "float64", rt: str = "auto") -> HilResult:
    """Run `scenario` over `spec` in `mode`, with its [[faults]] injected and the TCU in the
    number format `tcu_variant` (controller.variants) and the real-time measures `rt`
    (hil.nodes.realtime: real-time runs only); the trace (if a path) is written whatever
    happens."""
    if mode not in MODES:
        raise ValueError(f"--mode {mode!r}: use {' or '.join(MODES)}")
    rt = rt if mode == "realtime" else "off"  # lock-step: the plant's frames are the clock
    check_rt(rt)
    matrix = load_dbc(dbc_path)
    run = _run_two_processes if spec.cross_process else _run_in_process
    sig, wall, hil, injected, overflows = run(scenario, spec, mode, matrix, trace, tcu_variant, rt)
    return HilResult(scenario, sig, wall, hil, Path(trace) if trace else None, injected, overflows)
