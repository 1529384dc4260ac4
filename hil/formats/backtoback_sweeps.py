"""`amt-hil backtoback REF VAR --out DIR`: a campaign swept with a TCU variant (float32, fixed
point) against the same campaign swept with the float64 reference, row by row on issue 9's
bounds and as populations (docs/campaigns.md, "Back to back").

REF and VAR are two finished `amt-hil sweep` folders of the same campaign: the same file,
seed, variants, bases and code (their manifests say so; the chunking may differ, the rows do
not depend on it). Rows are joined on (variant, base, shift).

Row by row, each shift against the reference's, with the bounds of a single run's comparison
(hil.formats.backtoback.compare): the same kind, gears and outcome (else nothing more is
compared); each of the shift's phase boundaries within PHASE_TICKS ticks, from the rows' phase
times (a results table holds no ticks: the request, then the end of each of the four phases;
`compare` takes every phase change of the run), and the first boundary beyond it named (the
decision where the runs part); duration and energy within REL_TOL, the slip
acceleration at lock-up within SLIP_ACC_TOL, the jerk peak within JERK_REL_TOL. A shift on one
side only is beyond every bound. A run (variant and base) is equivalent when it has the same
shifts and every one is within every bound.

As populations, per shift type and metric, over the completed shifts of runs with the same
shifts: the paired differences (relative for duration, energy and jerk, absolute for the slip
acceleration) with their mean, standard deviation, 90 % and 95 % confidence intervals of the
mean (Student t) and the two one-sided tests of equivalence (TOST) with the bound as the margin
(p < 0.05, the same as the 90 % interval within +-bound: the mean difference is within the
bound); and both samples' 5/50/95 % quantiles with the two-sample Kolmogorov-Smirnov test
(scipy.stats; the samples are paired, so it compares the distributions' shapes only). Why
both: some closed loops are ill-conditioned for any arithmetic (a noise-driven threshold decision at lock-up moves by
whole ticks when the float64 TCU's parameters move by 6e-8; docs/controller.md 10.2). There the
run cannot be kept, the population can.

DIR/backtoback.json is the report, DIR/rows.parquet the differences per row; both are written
into a stage beside DIR and renamed into place.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from blocks.codes import TICK_S
from blocks.errors import InputError
from hil.formats.backtoback import JERK_REL_TOL, PHASE_TICKS, REL_TOL, SLIP_ACC_TOL
from hil.campaigns.sweep import MANIFEST, RESULTS
from hil.runs.metrics import PHASE_FIELDS

REPORT, ROWS = "backtoback.json", "rows.parquet"
# what two sweeps must share to be compared row by row
SAME = ("campaign", "campaign_sha256", "method", "seed", "variants", "bases", "factors", "sources_sha256")
# metric: (results column, relative?, bound)
METRICS = {
    "duration_rel": ("duration_s", True, REL_TOL),
    "energy_rel": ("energy_J", True, REL_TOL),
    "slip_accel_abs_rad_s2": ("slip_accel_lockup_rad_s2", False, SLIP_ACC_TOL),
    "jerk_rel": ("jerk_peak_m_s3", True, JERK_REL_TOL),
}
SAME_COLUMNS = ("kind", "from_gear", "to_gear", "outcome")
ALPHA = 0.05
BOUNDS = {"transition_ticks": PHASE_TICKS, **{m: b for m, (_, _, b) in METRICS.items()}}


class BackToBackError(InputError):
    """The two folders cannot be compared, or DIR cannot take the report (one line)."""


# column: what it must hold (pyarrow type test, its name in a message)
_KINDS = {"variant": "integer", "shift": "integer", "from_gear": "integer", "to_gear": "integer",
          "base": "string", "kind": "string", "outcome": "string",
          **{c: "number" for c in ("t_request", *PHASE_FIELDS, *(c for c, _, _ in METRICS.values()))}}


def _is(kind, t) -> bool:
    import pyarrow as pa

    return pa.types.is_null(t) or {"integer": pa.types.is_integer, "string": pa.types.is_string,
                                   "number": lambda x: pa.types.is_integer(x) or pa.types.is_floating(x)}[kind](t)


def load_sweep(folder: str | Path) -> tuple[dict, object]:
    """(manifest, results table) of a finished sweep folder, checked."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(folder)
    man = d / MANIFEST
    if not man.is_file():
        raise BackToBackError(f"{d}: no {MANIFEST}: not an `amt-hil sweep` folder")
    try:
        manifest = json.loads(man.read_text())
    except (OSError, ValueError) as e:
        raise BackToBackError(f"{man}: not readable JSON ({e})") from None
    if not isinstance(manifest, dict):
        raise BackToBackError(f"{man}: not a JSON object: not an `amt-hil sweep` manifest")
    if manifest.get("complete") is not True:
        raise BackToBackError(f"{man}: complete is not true: the sweep did not finish (`amt-hil sweep --resume` completes it)")
    missing = [k for k in SAME if k not in manifest]
    if missing:
        raise BackToBackError(f"{man}: no {missing[0]!r}: not an `amt-hil sweep` manifest (or one of an older version)")
    try:
        table = pq.read_table(d / RESULTS)
    except (OSError, ValueError, pa.ArrowException) as e:
        raise BackToBackError(f"{d / RESULTS}: not readable ({e})") from None
    for c, kind in _KINDS.items():
        if c not in table.column_names:
            raise BackToBackError(f"{d / RESULTS}: no column {c!r}: not a campaign's results table")
        if not _is(kind, table.schema.field(c).type):
            raise BackToBackError(f"{d / RESULTS}: column {c!r} is {table.schema.field(c).type}, not {kind}: not a campaign's results table")
    shift = table.column("shift").to_numpy(zero_copy_only=False)
    for c in ("variant", "base", "shift", "kind", "from_gear", "to_gear", "outcome"):
        nulls = np.asarray(table.column(c).is_null().to_numpy(zero_copy_only=False), bool)
        if c in ("kind", "from_gear", "to_gear"):
            nulls &= shift >= 0  # a run without a shift has no kind and gears
        if nulls.any():
            raise BackToBackError(f"{d / RESULTS}: column {c!r} is null in row {int(np.argmax(nulls))}: not a campaign's results table")
    return manifest, table


def check_comparable(ref_dir, ref_manifest: dict, var_dir, var_manifest: dict) -> None:
    for k in SAME:
        if ref_manifest[k] != var_manifest[k]:
            why = "the code changed between the two sweeps: run both with one checkout" if k == "sources_sha256" else \
                "not the same campaign design"
            raise BackToBackError(f"{Path(var_dir) / MANIFEST}: {k} is {var_manifest[k]!r}, "
                                  f"{Path(ref_dir) / MANIFEST} has {ref_manifest[k]!r}: {why}")


def _rows(table) -> dict:
    """{(variant, base, shift): {column: value}} of a results table's shifts (shift >= 0: a run
    without any shift has one row with shift -1, and no shift)."""
    cols = {c: table.column(c).to_pylist() for c in ("variant", "base", "shift", *SAME_COLUMNS, "t_request",
                                                     *PHASE_FIELDS, *(c for c, _, _ in METRICS.values()))}
    keys = zip(cols["variant"], cols["base"], cols["shift"])
    return {k: {c: v[i] for c, v in cols.items()} for i, k in enumerate(keys) if k[2] >= 0}


def _num(x) -> float:
    return math.nan if x is None else float(x)


def _boundaries(r: dict) -> np.ndarray:
    """The shift's phase boundaries (s): its request, then the end of each phase in turn."""
    t = [_num(r["t_request"])]
    for f in PHASE_FIELDS:
        t.append(t[-1] + (0.0 if r[f] is None else float(r[f])))
    return np.asarray(t)


NO_DIFFS = {"transition_ticks": math.inf, **dict.fromkeys(METRICS, math.inf)}
# a shift's phase boundaries, named by what ends there: the request, then each phase (the end of
# slipping_closing is the lock-up)
BOUNDARIES = ("request", *(f.removeprefix("t_") for f in PHASE_FIELDS))


def _row_diffs(a: dict, b: dict) -> tuple[dict, list[str], str]:
    """The differences of shift b from reference shift a, the bounds it breaks, and the first of
    its phase boundaries more than PHASE_TICKS ticks apart ("" if none): the boundaries are
    cumulative, so the later ones move with it, and this is where the two runs' decisions part.
    As in hil.formats.backtoback.compare: a shift of another kind, gears or outcome is that and
    nothing more (inf differences), and a metric the reference does not have (NaN: a shift to
    neutral has no lock-up) is no difference."""
    broken = [f"{c} {b[c]!r}, reference {a[c]!r}" for c in SAME_COLUMNS if a[c] != b[c]]
    if broken:
        return dict(NO_DIFFS), broken, ""
    gap = np.abs(_boundaries(a) - _boundaries(b))
    d = {"transition_ticks": round(float(np.nanmax(gap)) / TICK_S) if np.any(~np.isnan(gap)) else math.nan}
    beyond = np.flatnonzero(np.round(gap / TICK_S) > PHASE_TICKS)  # NaN (no request time) is never beyond
    first = BOUNDARIES[int(beyond[0])] if beyond.size else ""
    if d["transition_ticks"] > BOUNDS["transition_ticks"]:
        broken.append(f"a phase boundary {d['transition_ticks']} ticks from the reference's (bound {PHASE_TICKS})")
    for key, (col, rel, bound) in METRICS.items():
        x, y = _num(a[col]), _num(b[col])
        if math.isnan(x):
            d[key] = math.nan
        elif math.isnan(y):
            d[key] = math.inf
        else:
            d[key] = abs(y - x) / abs(x) if rel and x != 0 else abs(y - x)
        if d[key] > bound:
            broken.append(f"{key} {d[key]:.4g} > {bound:g}")
    return d, broken, first


def _paired(x: np.ndarray, y: np.ndarray, rel: bool, bound: float) -> dict:
    """Paired differences y - x (relative to |x| if `rel`) as a population against `bound`."""
    from scipy import stats

    d = (y - x) / np.abs(x) if rel else y - x
    n = int(d.size)
    out = {"n": n, "mean": float(d.mean()), "std": float(d.std(ddof=1)) if n > 1 else None,
           "ci90": None, "ci95": None, "tost_p": None, "equivalent": None,
           "ref_q05_q50_q95": [float(v) for v in np.quantile(x, [0.05, 0.5, 0.95])],
           "var_q05_q50_q95": [float(v) for v in np.quantile(y, [0.05, 0.5, 0.95])],
           "ks_statistic": None, "ks_p": None, "ks_method": None}
    if n < 2:
        return out
    if np.all(d == d[0]):  # no spread: the mean is exact (t is undefined)
        out.update(ci90=[float(d[0])] * 2, ci95=[float(d[0])] * 2, tost_p=0.0 if abs(d[0]) < bound else 1.0)
    else:
        se = stats.sem(d)
        for key, level in (("ci90", 0.95), ("ci95", 0.975)):
            half = float(stats.t.ppf(level, n - 1) * se)
            out[key] = [out["mean"] - half, out["mean"] + half]
        # TOST at ALPHA: equivalent exactly when the 90 % interval lies within +-bound
        lo = stats.ttest_1samp(d, -bound, alternative="greater").pvalue
        hi = stats.ttest_1samp(d, bound, alternative="less").pvalue
        out["tost_p"] = float(max(lo, hi))
    out["equivalent"] = out["tost_p"] < ALPHA
    out.update(_ks(x, y))
    return out


def _ks(x: np.ndarray, y: np.ndarray) -> dict:
    """The two-sample Kolmogorov-Smirnov test: exact for small samples where scipy can compute it
    (it says so with a warning where it cannot), else asymptotic. The samples are paired, not
    independent: a large p says the distributions' shapes agree, it is no test of the pairs."""
    import warnings

    from scipy import stats

    if x.size <= 100:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            try:
                ks = stats.ks_2samp(x, y, method="exact")
                return {"ks_statistic": float(ks.statistic), "ks_p": float(ks.pvalue), "ks_method": "exact"}
            except RuntimeWarning:
                pass
    ks = stats.ks_2samp(x, y, method="asymp")
    return {"ks_statistic": float(ks.statistic), "ks_p": float(ks.pvalue), "ks_method": "asymp"}


def _runs_of(table) -> set:
    return set(zip(table.column("variant").to_pylist(), table.column("base").to_pylist()))


def compare_sweeps(ref_dir, var_dir, floor_dir=None) -> tuple[dict, dict]:
    """(report, rows as columns) of sweep `var_dir` against the reference sweep `ref_dir`; with
    `floor_dir` (the float64 TCU's sweep with its parameters rounded) also the reference's own
    conditioning beside it (`_floor`)."""
    from collections import Counter

    from hil.campaigns.report import overflows_of

    ref_m, ref_t = load_sweep(ref_dir)
    var_m, var_t = load_sweep(var_dir)
    check_comparable(ref_dir, ref_m, var_dir, var_m)
    runs = _runs_of(ref_t)
    if runs != _runs_of(var_t):
        raise BackToBackError(f"{Path(var_dir) / RESULTS}: not the runs of {Path(ref_dir) / RESULTS} (the tables differ in variants)")
    floor = None if floor_dir is None else _load_floor(ref_dir, ref_m, runs, floor_dir)
    a_rows, b_rows = _rows(ref_t), _rows(var_t)
    n_a, n_b = Counter(k[:2] for k in a_rows), Counter(k[:2] for k in b_rows)
    differs = {r for r in runs if n_a[r] != n_b[r]}
    cols: dict[str, list] = {k: [] for k in ("variant", "base", "shift", "type", *(f"d.{m}" for m in BOUNDS),
                                             "first_boundary_beyond", "within", "broken")}
    run_ok = {r: r not in differs for r in runs}
    broken_by = dict.fromkeys(("transition_ticks", "same_kind_gears_outcome", "missing", *METRICS), 0)
    first_beyond = dict.fromkeys(BOUNDARIES, 0)
    pairs: dict[str, dict[str, list]] = {}
    order = {b: i for i, b in enumerate(ref_m["bases"])}
    for key in sorted(a_rows.keys() | b_rows.keys(), key=lambda k: (k[0], order.get(k[1], len(order)), k[2])):
        a, b = a_rows.get(key), b_rows.get(key)
        first = ""
        if a is None or b is None:
            d, broken = dict(NO_DIFFS), [f"shift {key[2]} only in the {'variant' if a is None else 'reference'}"]
            broken_by["missing"] += 1
        else:
            d, broken, first = _row_diffs(a, b)
            if any(a[c] != b[c] for c in SAME_COLUMNS):
                broken_by["same_kind_gears_outcome"] += 1
            else:
                for m, bound in BOUNDS.items():
                    broken_by[m] += d[m] > bound
                if first:
                    first_beyond[first] += 1
        if key[:2] in differs:
            broken.append(f"{n_b[key[:2]]} shifts in this run, {n_a[key[:2]]} in the reference")
        run_ok[key[:2]] &= not broken
        r = a if a is not None else b
        for c, v in zip(("variant", "base", "shift", "type"), (*key, f"{r['kind']} {r['from_gear']}->{r['to_gear']}")):
            cols[c].append(v)
        for m, v in d.items():
            cols[f"d.{m}"].append(v)
        cols["first_boundary_beyond"].append(first)
        cols["within"].append(not broken)
        cols["broken"].append("; ".join(broken))
        # the populations: shifts that are the same shift on both sides, completed, in runs
        # with the same shifts
        if a is not None and b is not None and key[:2] not in differs and a["outcome"] == "completed" \
                and all(a[c] == b[c] for c in SAME_COLUMNS):
            p = pairs.setdefault(cols["type"][-1], {m: [] for m in METRICS})
            for m, (col, rel, _) in METRICS.items():
                x, y = _num(a[col]), _num(b[col])
                if not (math.isnan(x) or math.isnan(y)) and not (rel and x == 0):
                    p[m].append((x, y))
    populations = {t: {m: _paired(*np.asarray(v, float).T, METRICS[m][1], METRICS[m][2]) for m, v in ps.items() if v}
                   for t, ps in sorted(pairs.items())}
    within = np.asarray(cols["within"], bool)
    worst = {}
    for m in BOUNDS:
        v = np.asarray(cols[f"d.{m}"], float)
        if v.size and np.any(~np.isnan(v)):
            i = int(np.nanargmax(v))
            worst[m] = {"variant": cols["variant"][i], "base": cols["base"][i], "shift": cols["shift"][i], "value": float(v[i])}
    report = {
        "reference": {"folder": str(ref_dir), "tcu_variant": ref_m.get("tcu_variant"),
                      "param_rounding": ref_m.get("param_rounding")},
        "variant": {"folder": str(var_dir), "tcu_variant": var_m.get("tcu_variant"),
                    "param_rounding": var_m.get("param_rounding"), "tcu_overflows": overflows_of(var_t)},
        "campaign": ref_m["campaign"], "seed": ref_m["seed"], "variants": ref_m["variants"], "bases": ref_m["bases"],
        "bounds": dict(BOUNDS),
        "runs": {"total": len(runs), "equivalent": sum(run_ok.values()), "shift_count_differs": len(differs)},
        "shifts": {"total": int(within.size), "within": int(within.sum()), "broken_by": broken_by,
                   "transition_first_beyond": first_beyond},
        "worst": worst,
        "populations": populations,
    }
    if floor is not None:
        report["floor"] = _floor(floor, a_rows, cols)
    return report, cols


def _load_floor(ref_dir, ref_m: dict, runs: set, floor_dir) -> tuple:
    """(folder, manifest, table) of a floor sweep, checked against the reference's."""
    from controller.variants import DEFAULT_VARIANT, ROUNDINGS

    m, t = load_sweep(floor_dir)
    check_comparable(ref_dir, ref_m, floor_dir, m)
    man = Path(floor_dir) / MANIFEST
    if m.get("tcu_variant") != DEFAULT_VARIANT or m.get("param_rounding") not in ROUNDINGS:
        raise BackToBackError(f"{man}: tcu_variant {m.get('tcu_variant')!r}, param_rounding {m.get('param_rounding')!r}: "
                              f"--floor takes a sweep of the {DEFAULT_VARIANT} TCU with its parameters rounded "
                              f"(`amt-hil sweep C --tcu {DEFAULT_VARIANT} --round-params {'|'.join(ROUNDINGS)}`)")
    if ref_m.get("param_rounding") is not None or ref_m.get("tcu_variant") != DEFAULT_VARIANT:
        raise BackToBackError(f"{Path(ref_dir) / MANIFEST}: with --floor, REF is the {DEFAULT_VARIANT} TCU's sweep "
                              f"as designed (tcu_variant {ref_m.get('tcu_variant')!r}, param_rounding {ref_m.get('param_rounding')!r})")
    if _runs_of(t) != runs:
        raise BackToBackError(f"{Path(floor_dir) / RESULTS}: not the runs of {Path(ref_dir) / RESULTS} (the tables differ in variants)")
    return floor_dir, m, t


def _two_by_two(var_beyond: np.ndarray, floor_beyond: np.ndarray) -> dict:
    """Paired outcomes of the same shifts: beyond a bound in the variant, in the floor, in both;
    and McNemar's exact test (the binomial test of the discordant pairs, scipy.stats.binomtest)
    of "the variant is beyond more often than the floor": p < ALPHA says it is, more than the
    reference's own conditioning explains."""
    from scipy import stats

    v_only = int(np.sum(var_beyond & ~floor_beyond))
    f_only = int(np.sum(floor_beyond & ~var_beyond))
    p = float(stats.binomtest(v_only, v_only + f_only, 0.5, alternative="greater").pvalue) if v_only + f_only else None
    return {"variant": int(var_beyond.sum()), "floor": int(floor_beyond.sum()), "both": int(np.sum(var_beyond & floor_beyond)),
            "variant_only": v_only, "floor_only": f_only, "mcnemar_p": p,
            "more_often_than_floor": p is not None and p < ALPHA}


def _floor(floor: tuple, a_rows: dict, cols: dict) -> dict:
    """The floor's differences from the reference beside the variant's, shift by shift (added
    to `cols` as floor.d.<bound> and floor.within) and counted over the reference's shifts: per
    bound and for any bound, over all shifts and per shift type (`_two_by_two`; a shift of
    another kind, gears or outcome, or on one side only, is beyond every bound, where
    `broken_by` counts it apart); per shift type and metric the quantiles of
    both |differences| over the shifts both have, and the one-sided Wilcoxon signed-rank test
    (scipy.stats.wilcoxon, zero differences dropped) of "the variant's are the larger"."""
    from collections import Counter

    from scipy import stats

    folder, manifest, table = floor
    f_rows = _rows(table)
    # as for the variant: a run with another number of shifts than the reference's has none within
    n_a, n_f = Counter(k[:2] for k in a_rows), Counter(k[:2] for k in f_rows)
    n = len(cols["variant"])
    fd = {m: np.empty(n) for m in BOUNDS}
    f_within = np.empty(n, bool)
    first_beyond = dict.fromkeys(BOUNDARIES, 0)
    for i, key in enumerate(zip(cols["variant"], cols["base"], cols["shift"])):
        a, f = a_rows.get(key), f_rows.get(key)
        d, broken, first = (dict(NO_DIFFS), ["missing"], "") if a is None or f is None else _row_diffs(a, f)
        if first:
            first_beyond[first] += 1
        for m in BOUNDS:
            fd[m][i] = d[m]
        f_within[i] = not broken and n_a[key[:2]] == n_f[key[:2]]
    # the reference's shifts only: a shift the variant has and the reference lacks is the variant's
    ref_has = np.asarray([k in a_rows for k in zip(cols["variant"], cols["base"], cols["shift"])], bool)
    vd = {m: np.asarray(cols[f"d.{m}"], float) for m in BOUNDS}
    v_within = np.asarray(cols["within"], bool)
    types = np.asarray(cols["type"], object)
    for m in BOUNDS:
        cols[f"floor.d.{m}"] = fd[m].tolist()
    cols["floor.within"] = f_within.tolist()
    beyond = {m: (vd[m] > BOUNDS[m], fd[m] > BOUNDS[m]) for m in BOUNDS}
    out = {"folder": str(folder), "tcu_variant": manifest["tcu_variant"], "param_rounding": manifest["param_rounding"],
           "shifts": {"total": int(ref_has.sum()), "within": int(np.sum(f_within & ref_has)),
                      "transition_first_beyond": first_beyond},
           "bounds": {m: _two_by_two(v[ref_has], f[ref_has]) for m, (v, f) in beyond.items()},
           "any_bound": _two_by_two(~v_within[ref_has], ~f_within[ref_has]), "types": {}}
    for t in sorted(set(types[ref_has])):
        sel = ref_has & (types == t)
        entry = {"any_bound": _two_by_two(~v_within[sel], ~f_within[sel]), "abs_diff": {}}
        for m in METRICS:
            ok = sel & np.isfinite(vd[m]) & np.isfinite(fd[m])
            if not ok.any():
                continue
            x, y = vd[m][ok], fd[m][ok]
            w = None
            if np.any(x != y):
                w = float(stats.wilcoxon(x, y, zero_method="wilcox", alternative="greater").pvalue)
            entry["abs_diff"][m] = {"n": int(ok.sum()),
                                    "variant_q50_q95": [float(v) for v in np.quantile(x, [0.5, 0.95])],
                                    "floor_q50_q95": [float(v) for v in np.quantile(y, [0.5, 0.95])],
                                    "wilcoxon_p": w, "larger_than_floor": w is not None and w < ALPHA}
        out["types"][t] = entry
    return out


_OURS = {REPORT, ROWS}


def check_out(out: str | Path, force: bool) -> Path:
    """Fail before any work if DIR cannot take the report: new, empty, or (with `force`) a
    previous report's folder and nothing else."""
    out = Path(out)
    if not str(out) or out.is_symlink() or (out.exists() and not out.is_dir()):
        raise BackToBackError(f"--out {out}: not a folder name (a file or a link is never replaced)")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise BackToBackError(f"{out}: folder exists and is not empty (use --force to replace it)")
        if {p.name for p in out.iterdir()} - _OURS or not (out / REPORT).is_file():
            raise BackToBackError(f"{out}: folder holds more than a back-to-back report ({REPORT}, {ROWS}); not replacing it")
    return out


def write_report(out: str | Path, report: dict, cols: dict, force: bool = False) -> Path:
    """DIR/backtoback.json and DIR/rows.parquet, staged beside DIR and renamed into place; a
    previous report is replaced only once the new one is whole."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hil.runs.outputs import staged_folder

    out = check_out(out, force).absolute()
    with staged_folder(out, f"{REPORT} and {ROWS}") as stage:
        (stage / REPORT).write_text(json.dumps(_finite(report), indent=2, allow_nan=False) + "\n")
        pq.write_table(pa.table({k: pa.array(v) for k, v in cols.items()}), stage / ROWS)
    return out


def _finite(x):
    """JSON has no inf or NaN: null where a difference is undefined, "inf" where one side lacks it."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else "inf"
    return x


def format_report(r: dict) -> str:
    """The report as the terminal's lines."""
    from hil.campaigns.report import tcu_label

    ref, var = (tcu_label(r[k]["tcu_variant"], r[k].get("param_rounding")) for k in ("reference", "variant"))
    lines = [f"{var} against {ref}: campaign '{r['campaign']}', {r['variants']} variants x {len(r['bases'])} base(s)",
             f"runs equivalent on every bound: {r['runs']['equivalent']} of {r['runs']['total']}"
             f" ({r['runs']['shift_count_differs']} with another number of shifts)",
             f"shifts within every bound: {r['shifts']['within']} of {r['shifts']['total']}; beyond: "
             + ", ".join(f"{k} {v}" for k, v in r["shifts"]["broken_by"].items()),
             "the first phase boundary beyond, by the phase that ends there: "
             + ", ".join(f"{k} {v}" for k, v in r["shifts"]["transition_first_beyond"].items())]
    over = r["variant"]["tcu_overflows"]
    if over is not None:
        lines.append(f"fixed-point overflows: {over['total']} in {over['runs']} run(s)")
    lines.append(f"{'shift type':<22} {'metric':<22} {'n':>5} {'mean diff':>11} {'90% CI (TOST)':>23} {'TOST p':>8} {'KS p':>7}")
    for t, ms in r["populations"].items():
        for m, s in ms.items():
            ci = "-" if s["ci90"] is None else f"[{s['ci90'][0]:.3g}, {s['ci90'][1]:.3g}]"
            tost = "-" if s["tost_p"] is None else f"{s['tost_p']:.2g}"
            ks = "-" if s["ks_p"] is None else f"{s['ks_p']:.2g}"
            lines.append(f"{t:<22} {m:<22} {s['n']:>5} {s['mean']:>11.3g} {ci:>23} {tost:>8} {ks:>7}")
    f = r.get("floor")
    if f is not None:
        lines.append(f"floor: {f['tcu_variant']} with its parameters rounded to {f['param_rounding']}: "
                     f"shifts within every bound {f['shifts']['within']} of {f['shifts']['total']}; the first phase "
                     "boundary beyond: " + ", ".join(f"{k} {v}" for k, v in f["shifts"]["transition_first_beyond"].items()))
        lines.append(f"{'beyond':<22} {'variant':>8} {'floor':>8} {'both':>8} {'McNemar p':>10}  variant beyond more often?")
        for name, c in (*f["bounds"].items(), ("any bound", f["any_bound"])):
            p = "-" if c["mcnemar_p"] is None else f"{c['mcnemar_p']:.2g}"
            lines.append(f"{name:<22} {c['variant']:>8} {c['floor']:>8} {c['both']:>8} {p:>10}  "
                         f"{'yes' if c['more_often_than_floor'] else 'no'}")
    return "\n".join(lines)
