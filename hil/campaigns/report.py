"""What a sweep reports from its rows: summary.json and its table, the worst cases, the plots.

Statistics per shift type ("upshift 2->3", "launch 0->1", ...; `runs` for variants without a
shift): the count of rows, the pass rate (`pass`: every bound that applies holds), and per
metric p50, p95 and the worst value, where p95 and worst look in the metric's bad direction:
the 95th percentile of a metric where larger is worse (duration, energy, jerk), the 5th of one
where smaller is worse (the engine's lowest speed), of |x| for the slip acceleration at
lock-up (whose sign says upshift or downshift); `worst` keeps its sign. NaN (undefined: a shift
that did not complete has no duration) are left out of the statistics and counted.

Worst cases: for each shift type and metric the row with the worst value; its variant is
written as a resolved scenario and run in-process (`amt-hil sim`), into
`worst/<type>/<metric>/` (type as a folder name: `upshift-2-3`, `launch-0-1`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from controller.variants import DEFAULT_VARIANT
from hil.campaigns.spec import SHIFT_METRICS
from hil.runs.outputs import staged_folder, write_json_whole

UNITS = {
    "duration_s": "s",
    "energy_J": "J",
    "energy_ratio": "1",
    "slip_accel_lockup_rad_s2": "rad/s^2",
    "jerk_peak_m_s3": "m/s^3",
    "w_e_min_rad_s": "rad/s",
    "floor_ratio": "1",
}


def _col(table, name) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def shift_types(table) -> np.ndarray:
    kind = np.asarray(table.column("kind").to_pylist(), dtype=object)
    f, t = _col(table, "from_gear"), _col(table, "to_gear")
    out = np.empty(len(kind), dtype=object)
    for i, k in enumerate(kind):
        out[i] = "runs without a shift" if k is None else f"{k} {int(f[i])}->{int(t[i])}"
    return out


def _stats(x: np.ndarray, direction: str) -> dict:
    x = x.astype(np.float64)
    ok = ~np.isnan(x)
    v = x[ok]
    if v.size == 0:
        return {"n": 0, "undefined": int((~ok).sum()), "p50": None, "p95": None, "worst": None}
    if direction == "max":
        p95, worst = np.percentile(v, 95), v.max()
    elif direction == "min":
        p95, worst = np.percentile(v, 5), v.min()
    else:
        p95, worst = np.percentile(np.abs(v), 95), v[np.argmax(np.abs(v))]
    return {
        "n": int(v.size),
        "undefined": int((~ok).sum()),
        "p50": float(np.percentile(v, 50)),
        "p95": float(p95),
        "worst": float(worst),
    }


def summary(campaign, table, tcu_variant: str = DEFAULT_VARIANT, round_params: str | None = None) -> dict:
    types = shift_types(table)
    passed = _col(table, "pass").astype(bool)
    variant = _col(table, "variant")
    per_type = {}
    for ty in dict.fromkeys(types):  # first-seen order
        sel = types == ty
        per_type[ty] = {
            "count": int(sel.sum()),
            "pass_rate": float(passed[sel].mean()),
            "completed_rate": float(_col(table, "completed")[sel].astype(bool).mean()),
            "metrics": {m: _stats(_col(table, m)[sel], d) for m, d in SHIFT_METRICS.items()},
            "duration_floor_s": _stats(_col(table, "duration_floor_s")[sel], "max"),
            "floor_hopeless": int(_col(table, "floor_hopeless")[sel].astype(bool).sum()),
        }
    bounds = {}
    for bd in campaign.bounds:
        v = table.column(f"pass.{bd.name}").to_pylist()
        applied = [x for x in v if x is not None]
        bounds[bd.name] = {"rows": len(applied), "pass_rate": (sum(applied) / len(applied)) if applied else None}
    # a variant passes when all its rows (every base, every shift) pass
    var_ok: dict[int, bool] = {}
    for v, p in zip(variant.tolist(), passed.tolist()):
        var_ok[v] = var_ok.get(v, True) and p
    return {
        "campaign": campaign.name,
        "seed": campaign.seed,
        "method": campaign.method,
        "variants": campaign.variants,
        "bases": [b.name for b in campaign.bases],
        "rows": int(table.num_rows),
        "tcu_variant": tcu_variant,
        "param_rounding": round_params,
        "tcu_overflows": overflows_of(table),
        "variant_pass_rate": float(np.mean(list(var_ok.values()))) if var_ok else None,
        "types": per_type,
        "bounds": bounds,
    }


def tcu_label(tcu_variant: str, round_params: str | None) -> str:
    """The TCU a sweep ran, for a person: `fixed`, or `float64 (parameters rounded to float32)`."""
    return tcu_variant if round_params is None else f"{tcu_variant} (parameters rounded to {round_params})"


def overflows_of(table) -> dict | None:
    """The fixed-point TCU's saturating stores over the runs (a run per variant and base):
    {"runs": runs with any, "total": stores}; None for a float TCU (the column is null)."""
    col = table.column("run.tcu_overflows")
    if col.null_count == len(col):
        return None
    runs = {}
    for v, b, n in zip(table.column("variant").to_pylist(), table.column("base").to_pylist(), col.to_pylist()):
        runs[(v, b)] = n
    return {"runs": sum(1 for n in runs.values() if n), "total": int(sum(runs.values()))}


def format_summary(s: dict) -> str:
    """The summary as the terminal table."""
    metrics = list(SHIFT_METRICS)
    head = ["type", "count", "pass"] + [f"{m} [{UNITS[m]}] p50/p95/worst" for m in metrics]
    rows = []
    for ty, d in s["types"].items():
        cells = [ty, str(d["count"]), f"{100 * d['pass_rate']:.1f}%"]
        for m in metrics:
            st = d["metrics"][m]
            cells.append("-" if st["p50"] is None else f"{st['p50']:.3g}/{st['p95']:.3g}/{st['worst']:.3g}")
        rows.append(cells)
    widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in [head] + rows]
    vp = s["variant_pass_rate"]
    lines.append(
        f"{s['campaign']}: {s['variants']} variants x {len(s['bases'])} base(s), {s['rows']} rows, "
        f"TCU {tcu_label(s.get('tcu_variant', DEFAULT_VARIANT), s.get('param_rounding'))}; variants passing every bound: {'-' if vp is None else f'{100 * vp:.1f}%'}"
    )
    over = s.get("tcu_overflows")
    if over is not None:
        lines.append(f"  fixed-point TCU: {over['total']} saturating stores in {over['runs']} runs")
    for name, b in s["bounds"].items():
        if b["pass_rate"] is not None and b["pass_rate"] < 1.0:
            lines.append(f"  bound {name}: {100 * b['pass_rate']:.1f}% of {b['rows']} rows pass")
    return "\n".join(lines)


def worst_rows(table, sel: np.ndarray) -> dict:
    """{metric: (row index, value)} of the worst row per metric among rows `sel` (NaN left out)."""
    out = {}
    for m, d in SHIFT_METRICS.items():
        x = _col(table, m).astype(np.float64)
        ok = np.flatnonzero(sel & ~np.isnan(x))
        if ok.size == 0:
            continue
        v = x[ok]
        j = {"max": np.argmax(v), "min": np.argmin(v), "abs": np.argmax(np.abs(v))}[d]
        out[m] = (int(ok[j]), float(v[j]))
    return out


def type_folder(shift_type: str) -> str:
    """`upshift 2->3` -> `upshift-2-3`."""
    return shift_type.replace("->", "-").replace(" ", "-")


def worst_cases(table) -> list[tuple]:
    """[(shift type, metric, value, row as {column: value})]: the worst row of each shift type
    and metric, types in first-seen order."""
    types = shift_types(table)
    return [(ty, metric, value, {c: table.column(c)[row].as_py() for c in table.column_names})
            for ty in dict.fromkeys(types) for metric, (row, value) in worst_rows(table, types == ty).items()]


def write_worst_case(campaign, out: Path, case: tuple, tcu_variant: str = DEFAULT_VARIANT,
                     round_params: str | None = None) -> dict:
    """One worst case (`worst_cases`) rerun as an `amt-hil sim` run folder,
    worst/<type>/<metric>/; returns its entry of summary.json's `worst`."""
    from hil.campaigns.variants import variant_scenario
    from hil.runs.outputs import RunFolder
    from hil.runs.provenance import run_record
    from hil.sim.cosim import run_rig
    from hil.sim.rig import build_rig

    ty, metric, value, r = case
    base_index = {b.name: i for i, b in enumerate(campaign.bases)}
    values = {f.key: r[f.key] for f in campaign.factors}
    scenario = variant_scenario(campaign, base_index[r["base"]], values, r["noise_seed"], r["variant"])
    rig = build_rig(scenario, tcu_variant=tcu_variant, round_params=round_params)
    record, toml = run_record(scenario, rig.plant, rig.tcu, command="sim")
    record["campaign"] = {"name": campaign.name, "variant": r["variant"], "base": r["base"], "shift": r["shift"],
                          "type": ty, "worst": metric, "value": value}
    result = run_rig(rig)
    overflows = rig.tcu.overflows()
    if overflows is not None:
        record["tcu_overflows"] = overflows
    rel = _worst_folder(case)
    with RunFolder(out / rel, force=True) as folder:
        folder.commit(scenario, result.signals, result.sim_wall_s, record, toml, mf4=campaign.worst_mf4)
    return _worst_entry(case)


def _worst_folder(case: tuple) -> str:
    ty, metric, _, _ = case
    return f"worst/{type_folder(ty)}/{metric}"


def _worst_entry(case: tuple) -> dict:
    _, _, value, r = case
    return {"variant": r["variant"], "base": r["base"], "shift": r["shift"], "value": value,
            "scenario": f"{_worst_folder(case)}/scenario.toml"}


def write_worst_cases(campaign, out: Path, cases: list, tcu_variant: str = DEFAULT_VARIANT,
                      round_params: str | None = None) -> list[dict]:
    """Worst cases of one run (a variant of a base: its worst in several metrics) rerun once:
    the first case's folder is written by `write_worst_case`, each other one holds the same
    files (hard links where the file system has them) and its own metrics.json's `campaign`.
    Returns their entries of summary.json's `worst`. Picklable arguments: `write_reports` runs
    it in worker processes."""
    entries = [write_worst_case(campaign, out, cases[0], tcu_variant, round_params)]
    src = out / _worst_folder(cases[0])
    for case in cases[1:]:
        ty, metric, value, r = case
        with staged_folder(out / _worst_folder(case), "a worst case's run folder") as stage:
            for f in src.iterdir():
                if f.name == "metrics.json":
                    doc = json.loads(f.read_text())
                    doc["campaign"].update(shift=r["shift"], type=ty, worst=metric, value=value)
                    write_json_whole(stage / f.name, doc)
                    continue
                try:
                    os.link(f, stage / f.name)
                except OSError:
                    shutil.copy2(f, stage / f.name)
        entries.append(_worst_entry(case))
    return entries


def plot_jobs(campaign, table) -> list[tuple]:
    """plots/histograms.png and plots/<metric>-vs-factors.png as jobs (function, path relative
    to the sweep's folder, arguments): plain arrays and strings, drawn in whichever process
    takes them (`write_reports` spreads them over its pool with the worst cases)."""
    types = shift_types(table)
    kinds = list(dict.fromkeys(types))
    metrics = list(SHIFT_METRICS)
    values = {m: _col(table, m).astype(np.float64) for m in metrics}
    hist = {m: [(k, x[(types == k) & ~np.isnan(x)]) for k in kinds] for m, x in values.items()}
    jobs = [(draw_histograms, "plots/histograms.png",
             (f"{campaign.name}: {campaign.variants} variants", [(m, UNITS[m], hist[m]) for m in metrics]))]
    if campaign.factors:
        passed = _col(table, "pass").astype(bool)
        axes = []
        for f in campaign.factors:
            raw = table.column(f.key).to_pylist()
            if f.categorical:
                levels = list(f.levels)
                rng = np.random.default_rng(0)
                xv = np.array([levels.index(v) for v in raw], float) + rng.uniform(-0.2, 0.2, len(raw))
                axes.append((f.key, xv, [str(v) for v in levels]))
            else:
                axes.append((f.key, np.asarray(raw, float), None))
        for m in metrics:
            jobs.append((draw_vs_factors, f"plots/{m}-vs-factors.png", (f"{m} [{UNITS[m]}]", values[m], passed, axes)))
    return jobs


def _row_of_panels(n: int, panel_w_in: float, h_in: float):
    """A figure of n panels in a row with fixed margins (constrained layout cost 1 s a figure)."""
    from hil.runs.plot import figure_tools

    Figure, FigureCanvasAgg, _ = figure_tools()
    w_in = panel_w_in * n
    fig = Figure(figsize=(w_in, h_in))
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.75 / w_in, right=1 - 0.15 / w_in, bottom=0.6 / h_in, top=1 - 0.45 / h_in,
                        wspace=0.75 / (panel_w_in - 0.75))
    return fig, np.atleast_1d(fig.subplots(1, n, squeeze=False)[0])


def draw_histograms(path, title: str, panels: list) -> None:
    """One histogram panel per (metric, unit, [(shift type, values)]), a step outline per type."""
    fig, axes = _row_of_panels(len(panels), 4.0, 3.4)
    for ax, (m, unit, series) in zip(axes, panels):
        for k, v in series:
            if v.size:
                counts, edges = np.histogram(v, bins=40)
                ax.stairs(counts, edges, fill=True, alpha=0.6, label=k)
        ax.set_xlabel(f"{m} [{unit}]")
        ax.grid(True, lw=0.3)
    axes[0].set_ylabel("rows")
    axes[-1].legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=90, pil_kwargs={"compress_level": 1})


def draw_vs_factors(path, ylabel: str, y: np.ndarray, passed: np.ndarray, factors: list) -> None:
    """One panel per factor (key, x values, category labels or None): y against x, pass and fail."""
    fig, axes = _row_of_panels(len(factors), 3.6, 3.2)
    for ax, (key, xv, levels) in zip(axes, factors):
        ax.plot(xv[passed], y[passed], ".", ms=2.5, c="C0", label="pass")
        ax.plot(xv[~passed], y[~passed], ".", ms=2.5, c="C3", label="fail")
        if levels is not None:
            ax.set_xticks(range(len(levels)), levels)
        ax.set_xlabel(key)
        ax.grid(True, lw=0.3)
    axes[0].set_ylabel(ylabel)
    axes[-1].legend(fontsize=7)
    fig.savefig(path, dpi=80, pil_kwargs={"compress_level": 1})


def _draw(out: Path, job: tuple) -> str:
    fn, rel, args = job
    fn(out / rel, *args)
    return rel


def write_reports(campaign, out: Path, table, outcome, tcu_variant: str = DEFAULT_VARIANT,
                  round_params: str | None = None, jobs: int = 1, pool=None) -> dict:
    """summary.json, worst/ and plots/. With `jobs` > 1 the worst cases (a run, its CSV and
    plot each) and the plots run on that many spawned processes, those of `pool` if given (a
    ProcessPoolExecutor: the sweep's own workers); the folders are the same either way
    (tested)."""
    s = summary(campaign, table, tcu_variant, round_params)
    cases = worst_cases(table)
    (out / "plots").mkdir(exist_ok=True)
    drawings = plot_jobs(campaign, table)
    runs: dict[tuple, list] = {}  # the cases of each row that is a worst case: one rerun each
    for c in cases:
        runs.setdefault((c[3]["variant"], c[3]["base"]), []).append(c)
    groups = list(runs.values())
    if jobs > 1 and len(groups) > 1:
        from contextlib import nullcontext

        from hil.campaigns.engines import run_pool

        with run_pool(min(jobs, len(groups))) if pool is None else nullcontext(pool) as workers:
            futures = [workers.submit(write_worst_cases, campaign, out, g, tcu_variant, round_params) for g in groups]
            drawn = [workers.submit(_draw, out, d) for d in drawings]
            done = [f.result() for f in futures]
            plots = [f.result() for f in drawn]
    else:
        done = [write_worst_cases(campaign, out, g, tcu_variant, round_params) for g in groups]
        plots = [_draw(out, d) for d in drawings]
    by_case = {id(c): e for g, es in zip(groups, done) for c, e in zip(g, es)}
    entries = [by_case[id(c)] for c in cases]
    s["worst"] = {}
    for (ty, metric, _, _), e in zip(cases, entries):
        s["worst"].setdefault(ty, {})[metric] = e
    s["plots"] = plots
    s["timing"] = {"wall_s": outcome.wall_s, "variants_per_s": outcome.variants_per_s}
    write_json_whole(out / "summary.json", s)
    return s
