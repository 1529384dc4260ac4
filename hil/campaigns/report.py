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

from pathlib import Path

import numpy as np

from controller.variants import DEFAULT_VARIANT
from hil.campaigns.spec import SHIFT_METRICS
from hil.runs.outputs import write_json_whole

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
    worst/<type>/<metric>/; returns its entry of summary.json's `worst`. Picklable arguments:
    `write_reports` runs it in worker processes."""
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
    rel = f"worst/{type_folder(ty)}/{metric}"
    with RunFolder(out / rel, force=True) as folder:
        folder.commit(scenario, result.signals, result.sim_wall_s, record, toml, mf4=campaign.worst_mf4)
    return {"variant": r["variant"], "base": r["base"], "shift": r["shift"], "value": value,
            "scenario": f"{rel}/scenario.toml"}


def write_plots(campaign, out: Path, table) -> list[str]:
    """plots/histograms.png and plots/<metric>-vs-factors.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = out / "plots"
    folder.mkdir(exist_ok=True)
    types = shift_types(table)
    kinds = list(dict.fromkeys(types))
    passed = _col(table, "pass").astype(bool)
    written = []
    metrics = list(SHIFT_METRICS)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.4), constrained_layout=True)
    for ax, m in zip(np.atleast_1d(axes), metrics):
        x = _col(table, m).astype(np.float64)
        for k in kinds:
            v = x[(types == k) & ~np.isnan(x)]
            if v.size:
                ax.hist(v, bins=40, alpha=0.6, label=k)
        ax.set_xlabel(f"{m} [{UNITS[m]}]")
        ax.grid(True, lw=0.3)
    np.atleast_1d(axes)[0].set_ylabel("rows")
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.suptitle(f"{campaign.name}: {campaign.variants} variants")
    fig.savefig(folder / "histograms.png", dpi=90)
    plt.close(fig)
    written.append("plots/histograms.png")

    factors = campaign.factors
    if factors:
        for m in metrics:
            y = _col(table, m).astype(np.float64)
            fig, axes = plt.subplots(1, len(factors), figsize=(3.6 * len(factors), 3.2), squeeze=False, constrained_layout=True)
            for ax, f in zip(axes[0], factors):
                raw = table.column(f.key).to_pylist()
                if f.categorical:
                    levels = list(f.levels)
                    rng = np.random.default_rng(0)
                    xv = np.array([levels.index(v) for v in raw], float) + rng.uniform(-0.2, 0.2, len(raw))
                    ax.set_xticks(range(len(levels)), levels)
                else:
                    xv = np.asarray(raw, float)
                ax.scatter(xv[passed], y[passed], s=4, c="C0", label="pass")
                ax.scatter(xv[~passed], y[~passed], s=4, c="C3", label="fail")
                ax.set_xlabel(f.key)
                ax.grid(True, lw=0.3)
            axes[0][0].set_ylabel(f"{m} [{UNITS[m]}]")
            axes[0][-1].legend(fontsize=7)
            fig.savefig(folder / f"{m}-vs-factors.png", dpi=80)
            plt.close(fig)
            written.append(f"plots/{m}-vs-factors.png")
    return written


def write_reports(campaign, out: Path, table, outcome, tcu_variant: str = DEFAULT_VARIANT,
                  round_params: str | None = None, jobs: int = 1) -> dict:
    """summary.json, worst/ and plots/. With `jobs` > 1 the worst cases (about one second of
    run, CSV and plot each) run on that many spawned processes while this one draws plots/;
    the folders are the same either way (tested)."""
    s = summary(campaign, table, tcu_variant, round_params)
    cases = worst_cases(table)
    if jobs > 1 and len(cases) > 1:
        from hil.campaigns.engines import run_pool

        with run_pool(min(jobs, len(cases))) as pool:
            futures = [pool.submit(write_worst_case, campaign, out, c, tcu_variant, round_params) for c in cases]
            plots = write_plots(campaign, out, table)
            entries = [f.result() for f in futures]
    else:
        entries = [write_worst_case(campaign, out, c, tcu_variant, round_params) for c in cases]
        plots = write_plots(campaign, out, table)
    s["worst"] = {}
    for (ty, metric, _, _), e in zip(cases, entries):
        s["worst"].setdefault(ty, {})[metric] = e
    s["plots"] = plots
    s["timing"] = {"wall_s": outcome.wall_s, "variants_per_s": outcome.variants_per_s}
    write_json_whole(out / "summary.json", s)
    return s
