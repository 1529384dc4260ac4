"""Fault campaigns (`amt-hil sweep` on a file with `[[groups]]` of faults, docs/campaigns.md):
kinds x targets x seeds on base scenarios, each variant one HIL run on the virtual bus in lock
step with one [[faults]] entry, and a coverage matrix kind x detector with the time to detect.

A variant is a base scenario plus one fault: `kind` on `target` in the campaign's window, with
the group's parameters (those the kind takes), and a seed where the fault draws random numbers
(a probability, noise, bit flips, a random counter, jitter; a deterministic fault runs once).
Pairs a kind does not apply to (a sensor kind on a message) are left out. The runs go to
`--jobs` worker processes (spawn; each loads the compiled nodes from numba's cache, warmed here
first); a variant's row depends only on its base, its fault and its seed.

Writes into DIR: `results.parquet` (one row per variant: base, kind, target, seed, injected,
seen, detected, t_detect_s, bound_s, outcome, the detectors that fired with their times, the
hazards, t_safe_s, t_recover_s, false_alarms, shifts completed) and `summary.json`
(`coverage`: per kind and detector the runs where it fired and its time after the first
injection, min / p50 / p95 / max; per kind: runs, detected, outcomes, time to detect).
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blocks.codes import PHASE_NAMES, TICK_S
from blocks.errors import InputError
from controller.variants import DEFAULT_VARIANT, check_variant
from hil.sim.faults import KINDS, NODES, SENSORS
from hil.sim.scenario import ScenarioError, load_scenario, with_faults

RANDOM_KINDS = ("noise", "bitflip", "counter_random")
TOP = ("name", "description", "base", "seeds", "window", "groups")
GROUP = ("kinds", "targets", "probability", "params", "windows")


class FaultCampaignError(InputError):
    """A fault campaign file is bad: one line naming file and key."""


@dataclass(frozen=True)
class FaultCampaign:
    name: str
    description: str
    source: str
    bases: tuple  # Scenario
    variants: tuple  # (base index, fault table dict), in run order


def is_fault_campaign(path: Path) -> bool:
    """True for a campaign file with `[[groups]]` of faults (not a design of factors)."""
    try:
        return "groups" in tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def load_fault_campaign(path: Path, label: str) -> FaultCampaign:
    def fail(msg):
        raise FaultCampaignError(f"{label}: {msg}")

    doc = tomllib.loads(Path(path).read_text())
    for k in doc:
        if k not in TOP:
            fail(f"unknown key '{k}' (allowed: {', '.join(TOP)})")
    name = doc.get("name")
    if not isinstance(name, str) or not 1 <= len(name.strip()) <= 64:
        fail(f"name must be a string of 1..64 characters, got {name!r}")
    base = doc.get("base")
    base = [base] if isinstance(base, str) else base
    if not isinstance(base, list) or not base or not all(isinstance(b, str) for b in base):
        fail(f"base must be a scenario name or path, or an array of them, got {base!r}")
    bases = []
    for i, b in enumerate(base):
        target = str(Path(path).resolve().parent / b) if ("/" in b or b.endswith(".toml")) and not Path(b).is_absolute() else b
        try:
            bases.append(load_scenario(target))
        except ScenarioError as e:
            fail(f"base[{i}]: {e}")
    seeds = doc.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in seeds):
        fail(f"seeds must be an array of integers 0..4294967295, got {seeds!r}")
    window = doc.get("window")
    if not isinstance(window, dict) or "t_start" not in window or set(window) - {"t_start", "t_end"}:
        fail("window must be a table with t_start (s) and optionally t_end (s)")
    groups = doc.get("groups")
    if not isinstance(groups, list) or not groups:
        fail("groups must be an array of tables ([[groups]]) with kinds and targets")
    variants = []
    for gi, g in enumerate(groups):
        where = f"groups[{gi}]"
        if not isinstance(g, dict):
            fail(f"{where} must be a table")
        for k in g:
            if k not in GROUP:
                fail(f"unknown key '{where}.{k}' (allowed: {', '.join(GROUP)})")
        kinds, targets = g.get("kinds"), g.get("targets")
        for key, v in (("kinds", kinds), ("targets", targets)):
            if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
                fail(f"{where}.{key} must be a non-empty array of strings")
        for k in kinds:
            if k not in KINDS:
                fail(f"{where}.kinds: {k!r} is not a fault kind (allowed: {', '.join(KINDS)})")
        params = g.get("params", {})
        if not isinstance(params, dict):
            fail(f"{where}.params must be a table of fault parameters")
        # a group's own windows (the fault in each phase of a shift) instead of the campaign's
        windows = g.get("windows", [window])
        if (not isinstance(windows, list) or not windows
                or not all(isinstance(w, dict) and "t_start" in w and not set(w) - {"t_start", "t_end"} for w in windows)):
            fail(f"{where}.windows must be an array of tables with t_start (s) and optionally t_end (s)")
        for bi, b in enumerate(bases):
            for kind, target, win in ((k, t, w) for k in kinds for t in targets for w in windows):
                cls = "sensor" if target in SENSORS else "node" if target in NODES else "signal" if "." in target else "frame"
                if cls not in KINDS[kind]:
                    continue
                f = {"target": target, "kind": kind, **win}
                if "probability" in g:
                    f["probability"] = g["probability"]
                f.update({k: v for k, v in params.items() if k in KINDS[kind][cls]})
                if kind == "pause" and "t_end" not in f:
                    continue
                random = kind in RANDOM_KINDS or "probability" in f or f.get("jitter_ticks")
                for seed in (seeds if random else seeds[:1]):
                    entry = {**f, "seed": seed}
                    try:
                        with_faults(b, [entry], f"{label}: {where} ({kind} on {target})")
                    except ScenarioError as e:
                        fail(str(e)[len(label) + 2:])
                    variants.append((bi, entry))
    if not variants:
        fail("no kind of any group applies to any of its targets")
    return FaultCampaign(name.strip(), str(doc.get("description", "")).strip(), str(Path(path).resolve()),
                         tuple(bases), tuple(variants))


def _run_one(args):
    """One variant: (row dict) of the base with the fault, run on the virtual bus."""
    base, entry, i, tcu_variant = args
    from hil.can.bus import BusSpec
    from hil.can.dbc import load_dbc
    from hil.nodes.runner import run_hil
    from hil.runs.faultreport import fault_report
    from hil.runs.metrics import compute_metrics
    from hil.sim.rig import build_tcu_side

    sc = with_faults(base, [entry], base.source)
    r = run_hil(sc, BusSpec("virtual", f"fc-{os.getpid()}"), "lockstep", tcu_variant=tcu_variant)
    rep = fault_report(sc, r.signals, r.injected, load_dbc(), build_tcu_side(sc).tcu_p)
    e = rep["faults"][0]
    m = compute_metrics(r.signals)
    k0 = int(round(entry["t_start"] / TICK_S))
    phase = PHASE_NAMES[int(r.signals["phase"][min(k0, len(r.signals) - 1)])].lower()
    return {
        "variant": i, "base": base.name, "kind": entry["kind"], "target": entry["target"], "seed": entry["seed"],
        "t_start_s": float(entry["t_start"]), "phase": phase,
        "injected": e["injected"], "seen": e["seen"], "detected": e["detected"], "t_detect_s": e["t_detect_s"],
        "bound_s": e["bound_s"], "outcome": e["outcome"],
        "detectors": json.dumps([[d["name"], d["after_s"]] for d in e["detectors"]]),
        "first_detector": e["detectors"][0]["name"] if e["detectors"] else None,
        "hazards": ";".join(h["kind"] for h in e["hazards"]),
        "t_safe_s": e["t_safe_s"], "t_recover_s": e["t_recover_s"], "false_alarms": rep["false_alarms"]["count"],
        "all_shifts_completed": bool(m["all_shifts_completed"]), "tcu_overflows": None if r.tcu_overflows is None else r.tcu_overflows["total"],
    }


def _stats(x) -> dict:
    x = np.asarray([v for v in x if v is not None], float)
    if x.size == 0:
        return {"n": 0, "min": None, "p50": None, "p95": None, "max": None}
    return {"n": int(x.size), "min": round(float(x.min()), 6), "p50": round(float(np.percentile(x, 50)), 6),
            "p95": round(float(np.percentile(x, 95)), 6), "max": round(float(x.max()), 6)}


def coverage(rows) -> dict:
    """Per kind: runs, detected, outcomes, time to detect; per kind and detector: the runs in
    which it fired and its time after the first injection (s); per kind and the TCU's phase at
    the fault's start: runs, detected and the time to detect (s)."""
    kinds: dict = {}
    matrix: dict = {}
    phases: dict = {}
    for r in rows:
        ph = phases.setdefault(r["kind"], {}).setdefault(r["phase"], {"runs": 0, "detected": 0, "_t": []})
        ph["runs"] += 1
        ph["detected"] += bool(r["detected"])
        ph["_t"].append(r["t_detect_s"])
        k = kinds.setdefault(r["kind"], {"runs": 0, "injected": 0, "detected": 0, "outcomes": {}, "_t": []})
        k["runs"] += 1
        k["injected"] += r["injected"] > 0
        k["detected"] += bool(r["detected"])
        k["outcomes"][r["outcome"]] = k["outcomes"].get(r["outcome"], 0) + 1
        k["_t"].append(r["t_detect_s"])
        for name, after in json.loads(r["detectors"]):
            matrix.setdefault(r["kind"], {}).setdefault(name, []).append(after)
    for k in kinds.values():
        k["t_detect_s"] = _stats(k.pop("_t"))
    for d in phases.values():
        for ph in d.values():
            ph["t_detect_s"] = _stats(ph.pop("_t"))
    return {"kinds": kinds,
            "matrix": {kind: {det: _stats(ts) for det, ts in sorted(d.items())} for kind, d in sorted(matrix.items())},
            "by_phase": {kind: dict(sorted(d.items())) for kind, d in sorted(phases.items())}}


def run_fault_campaign(fc: FaultCampaign, out, jobs: int | None = None, force: bool = False,
                       tcu_variant: str = DEFAULT_VARIANT) -> dict:
    """Run every variant into `out`, the TCU in the number format `tcu_variant`; returns the
    summary (also in out/summary.json)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hil.sim.rig import build_tcu_side

    check_variant(tcu_variant, "--tcu: ")
    for base in fc.bases:  # a calibration the fixed-point formats cannot hold: refused before anything runs
        build_tcu_side(base, variant=tcu_variant)
    out = Path(out)
    if out.exists():
        if not force:
            raise FaultCampaignError(f"{out}: exists (use --force to replace it)")
        shutil.rmtree(out)
    jobs = jobs or (os.cpu_count() or 1)
    tasks = [(fc.bases[bi], entry, i, tcu_variant) for i, (bi, entry) in enumerate(fc.variants)]
    t0 = time.perf_counter()
    rows = [_run_one(tasks[0])]  # compiles (or loads the cache) here before any worker does
    if len(tasks) > 1:
        if jobs > 1:
            with mp.get_context("spawn").Pool(min(jobs, len(tasks) - 1)) as pool:
                rows += pool.map(_run_one, tasks[1:], chunksize=1)
        else:
            rows += [_run_one(t) for t in tasks[1:]]
    wall = time.perf_counter() - t0
    stage = out.with_name(f".{out.name}.partial")
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    table = pa.table(cols).set_column(list(cols).index("tcu_overflows"), "tcu_overflows",
                                      pa.array(cols["tcu_overflows"], pa.int64()))  # null for a float TCU
    pq.write_table(table, stage / "results.parquet")
    summary = {"campaign": fc.name, "description": fc.description, "source": fc.source, "variants": len(rows),
               "wall_s": round(wall, 3), "tcu_variant": tcu_variant, **coverage(rows),
               "hazard_runs": sum(r["outcome"] == "undetected_hazard" for r in rows),
               "false_alarm_runs": sum(r["false_alarms"] > 0 for r in rows)}
    (stage / "summary.json").write_text(json.dumps(summary, indent=2))
    stage.rename(out)
    return summary


def format_coverage(summary: dict) -> str:
    """The summary as `amt-hil sweep` prints it: per kind, then the kind x detector matrix."""
    lines = [f"{'kind':<15} {'runs':>4} {'detected':>8}  t_detect ms min/p50/p95/max   outcomes"]
    for kind, k in summary["kinds"].items():
        t = k["t_detect_s"]
        ts = "-" if not t["n"] else "/".join(f"{t[q] * 1e3:.0f}" for q in ("min", "p50", "p95", "max"))
        oc = ", ".join(f"{n} {o}" for o, n in sorted(k["outcomes"].items()))
        lines.append(f"{kind:<15} {k['runs']:>4} {k['detected']:>8}  {ts:<28} {oc}")
    lines.append("")
    lines.append(f"{'kind':<15} {'detector':<26} {'runs':>4}  after ms min/p50/p95/max")
    for kind, d in summary["matrix"].items():
        for det, t in d.items():
            lines.append(f"{kind:<15} {det:<26} {t['n']:>4}  " + "/".join(f"{t[q] * 1e3:.0f}" for q in ("min", "p50", "p95", "max")))
    lines.append("")
    lines.append(f"{'kind':<15} {'phase at the start':<26} {'runs':>4} {'detected':>8}  t_detect ms min/p50/p95/max")
    for kind, d in summary["by_phase"].items():
        for phase, ph in d.items():
            t = ph["t_detect_s"]
            ts = "-" if not t["n"] else "/".join(f"{t[q] * 1e3:.0f}" for q in ("min", "p50", "p95", "max"))
            lines.append(f"{kind:<15} {phase:<26} {ph['runs']:>4} {ph['detected']:>8}  {ts}")
    lines.append(f"runs with an undetected hazard: {summary['hazard_runs']}; with a false alarm: {summary['false_alarm_runs']}")
    return "\n".join(lines)
