"""Campaign files: a design of experiments over scenario keys, with acceptance bounds.

A campaign is a TOML file (format in docs/campaigns.md). `load_campaign(name_or_path)` reads a
built-in name (`hil/campaigns/<name>.toml`) or a path, checks every key, type and range (a
factor's range must lie inside what the scenario key or the block's parameter table allows),
and returns a frozen `Campaign`. Every problem raises `CampaignError` with one line naming the
file and the key, as scenario files do.

    name = "wear-kiss"
    base = ["upshift-2-3", "launch"]            # built-in scenarios or paths (relative to this file)
    [design]
    method = "lhs"                               # "full-factorial", "lhs" or "sobol"
    variants = 1000                              # lhs and sobol; full factorial: the product of the levels
    seed = 7
    [[factors]]
    key = "clutch.wear"
    levels = ["a", "b", "c"]
    [[factors]]
    key = "clutch.kiss_point_error_mm"
    range = [-1.5, 1.5]
    n_levels = 3                                 # only for full-factorial designs
    [bounds.shift]
    completed = true
    jerk_peak_m_s3 = { max = 17.6 }
    [bounds.launch]
    duration_s = { max = 2.0, when = { "events.pedal" = { min = 0.3 } } }
    [bounds.run]
    w_e_min_rad_s = { min = 80.0 }
"""
from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blocks.codes import N_GEARS
from blocks.errors import InputError
from controller.calibrations import CALIBRATIONS
from controller.params import TCU
from hil.sim.scenario import (
    ACTUATORS,
    GRADE_RANGE_PCT,
    KISS_ERROR_RANGE_MM,
    KISS_RANGE_MM,
    W_E_RANGE_RAD_S,
    WEARS,
    ScenarioError,
    load_scenario,
)
from plant.params import PLANT

METHODS = ("full-factorial", "lhs", "sobol")
MAX_VARIANTS = 1_000_000
SEED_RANGE = (0, 2**63 - 1)

# per-shift metrics a bound may name, with the direction that is worse (for worst cases)
SHIFT_METRICS = {
    "duration_s": "max",
    "energy_J": "max",
    "energy_ratio": "max",
    "slip_accel_lockup_rad_s2": "abs",
    "jerk_peak_m_s3": "max",
    "w_e_min_rad_s": "min",
    "floor_ratio": "max",
}
SHIFT_FLAGS = ("completed",)
RUN_METRICS = {"w_e_min_rad_s": "min", "n_shifts": "max"}
RUN_FLAGS = ("all_shifts_completed", "all_requests_served")
SHIFT_KINDS = ("launch", "upshift", "downshift", "neutral")
BOUND_SCOPES = ("shift", *SHIFT_KINDS, "run")

_EVENT_KEY = re.compile(r"events\[(\d+)\]\.(pedal|t)")


class CampaignError(InputError):
    """A campaign cannot be loaded; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class Factor:
    """One factor: a scenario key (dotted path) and the values it takes.

    `levels`: the values (numbers or strings); `lo`/`hi`: a continuous range, sampled by the
    design (`n_levels` evenly spaced values in a full-factorial design). `integer`: values are
    whole numbers (a range is sampled and rounded)."""

    key: str
    levels: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    n_levels: int | None = None
    integer: bool = False

    @property
    def categorical(self) -> bool:
        return self.levels is not None and any(isinstance(v, str) for v in self.levels)


@dataclass(frozen=True)
class Bound:
    """An acceptance bound on one metric in one scope (a shift kind, every shift, or the run)."""

    scope: str
    metric: str
    min: float | None = None
    max: float | None = None
    abs_max: float | None = None
    equals: bool | None = None
    when: tuple = ()  # ((factor key, lo, hi), ...): the bound applies only where the factors lie there

    @property
    def name(self) -> str:
        return f"{self.scope}.{self.metric}"


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    source: str  # path of the TOML file
    sha256: str  # of the file's bytes
    bases: tuple  # hil.sim.scenario.Scenario, in file order
    factors: tuple[Factor, ...]
    method: str
    variants: int
    seed: int
    bounds: tuple[Bound, ...]
    worst_mf4: bool = False  # [report] mf4: each worst case's folder also gets signals.mf4 (hil.runs.mdf)

    def with_overrides(self, variants: int | None = None, seed: int | None = None) -> Campaign:
        """The campaign with `--variants` / `--seed` from the command line (checked)."""
        import dataclasses

        c = self
        if seed is not None:
            if not SEED_RANGE[0] <= seed <= SEED_RANGE[1]:
                raise CampaignError(f"--seed {seed}: allowed {SEED_RANGE[0]}..{SEED_RANGE[1]}")
            c = dataclasses.replace(c, seed=seed)
        if variants is not None:
            if c.method == "full-factorial":
                raise CampaignError(f"--variants: {self.source} is a full-factorial design with exactly "
                                    f"{c.variants} variants (the product of its levels); use an lhs or sobol design")
            if not 1 <= variants <= MAX_VARIANTS:
                raise CampaignError(f"--variants {variants}: allowed 1..{MAX_VARIANTS}")
            c = dataclasses.replace(c, variants=variants)
        return c


def _campaign_dir() -> Path:
    # hil/campaigns/*.toml: shipped with the package as data
    return Path(__file__).resolve().parent


def builtin_campaigns() -> list[str]:
    return sorted(p.stem for p in _campaign_dir().glob("*.toml"))


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Load and validate a built-in campaign by name, or a campaign file by path."""
    text = str(name_or_path)
    if text in builtin_campaigns():
        path, label = _campaign_dir() / f"{text}.toml", f"{text}.toml"
    else:
        path, label = Path(text), text
        if not path.is_file():
            hint = "not a file" if path.exists() else f"no such file, and not a built-in campaign ({', '.join(builtin_campaigns())})"
            raise CampaignError(f"{text}: {hint}")
    try:
        raw = path.read_bytes()
        doc = tomllib.loads(raw.decode("utf-8"))
    except OSError as e:
        raise CampaignError(f"{label}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{label}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{label}: TOML syntax error: {e}") from None
    return _Reader(label, path).campaign(doc, hashlib.sha256(raw).hexdigest())


def _kind(v) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
            dict: "a table"}.get(type(v), type(v).__name__)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class _Reader:
    def __init__(self, label: str, path: Path):
        self.label = label
        self.path = path

    def fail(self, msg: str):
        raise CampaignError(f"{self.label}: {msg}")

    def no_unknown(self, d: dict, where: str, allowed):
        for k in d:
            if k not in allowed:
                self.fail(f"unknown key '{where + '.' if where else ''}{k}' (allowed: {', '.join(allowed)})")

    def campaign(self, doc: dict, sha: str) -> Campaign:
        self.no_unknown(doc, "", ("name", "description", "base", "design", "factors", "bounds", "report"))
        name = doc.get("name")
        if not isinstance(name, str) or not name.strip() or len(name) > 64:
            self.fail(f"name must be a string of 1..64 characters, got {_kind(name)} {name!r}")
        description = doc.get("description", "")
        if not isinstance(description, str) or "\n" in description.strip():
            self.fail("description must be one line of text")
        bases = self.bases(doc.get("base"))
        factors = self.factors(doc.get("factors", []), bases)
        method, variants, seed = self.design(doc.get("design"), factors)
        bounds = self.bounds(doc.get("bounds", {}), factors)
        return Campaign(name.strip(), description.strip(), str(self.path.resolve()), sha, bases, factors,
                        method, variants, seed, bounds, self.report(doc.get("report", {})))

    def report(self, raw) -> bool:
        """[report] mf4 = true|false (default false): signals.mf4 in every worst case's folder."""
        if not isinstance(raw, dict):
            self.fail(f"report must be a table ([report]), got {_kind(raw)}")
        self.no_unknown(raw, "report", ("mf4",))
        mf4 = raw.get("mf4", False)
        if not isinstance(mf4, bool):
            self.fail(f"report.mf4 = {mf4!r}: true or false")
        return mf4

    def bases(self, raw) -> tuple:
        if isinstance(raw, str):
            raw = [raw]
        if not isinstance(raw, list) or not raw or not all(isinstance(b, str) for b in raw):
            self.fail(f"base must be a scenario name or path, or an array of them, got {_kind(raw)} {raw!r}")
        out = []
        for i, b in enumerate(raw):
            target = b
            if ("/" in b or b.endswith(".toml")) and not Path(b).is_absolute():
                target = str(self.path.resolve().parent / b)
            try:
                out.append(load_scenario(target))
            except ScenarioError as e:
                self.fail(f"base[{i}]: {e}")
        names = [s.name for s in out]
        if len(set(names)) != len(names):
            self.fail(f"base: scenario names must differ (they name the rows): {names}")
        return tuple(out)

    def design(self, raw, factors):
        if not isinstance(raw, dict):
            self.fail(f"missing table [design] (method, variants, seed), got {_kind(raw)}")
        self.no_unknown(raw, "design", ("method", "variants", "seed"))
        method = raw.get("method")
        if method not in METHODS:
            self.fail(f"design.method = {method!r}: expected one of {', '.join(METHODS)}")
        seed = raw.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not SEED_RANGE[0] <= seed <= SEED_RANGE[1]:
            self.fail(f"design.seed = {seed!r}: an integer {SEED_RANGE[0]}..{SEED_RANGE[1]}")
        if method == "full-factorial":
            if "variants" in raw:
                self.fail("design.variants: a full-factorial design has the product of its levels; leave it out")
            n = 1
            for i, f in enumerate(factors):
                if f.levels is None and f.n_levels is None:
                    self.fail(f"factors[{i}] ({f.key}): a range in a full-factorial design needs n_levels")
                n *= len(f.levels) if f.levels is not None else f.n_levels
            if n > MAX_VARIANTS:
                self.fail(f"design: {n} variants in the full factorial, at most {MAX_VARIANTS}")
            return method, n, seed
        v = raw.get("variants")
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_VARIANTS:
            self.fail(f"design.variants = {v!r}: an integer 1..{MAX_VARIANTS} (lhs and sobol designs need it)")
        if not factors:
            self.fail(f"factors: an {method} design needs at least one factor")
        return method, v, seed

    # -- factors --------------------------------------------------------------------------------

    def factors(self, raw, bases) -> tuple[Factor, ...]:
        if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
            self.fail(f"factors must be an array of tables ([[factors]]), got {_kind(raw)}")
        out, seen = [], set()
        for i, f in enumerate(raw):
            where = f"factors[{i}]"
            self.no_unknown(f, where, ("key", "levels", "range", "n_levels"))
            key = f.get("key")
            if not isinstance(key, str):
                self.fail(f"{where}.key must be a scenario key as a string, e.g. 'plant.noise_w_rad_s', got {_kind(key)}")
            if key in seen:
                self.fail(f"{where}.key = '{key}' is a factor twice")
            seen.add(key)
            out.append(self.factor(f, where, key, bases))
        if {"clutch.kiss_point_estimate_mm", "clutch.kiss_point_error_mm"} <= seen:
            self.fail("factors: clutch.kiss_point_estimate_mm and clutch.kiss_point_error_mm set the same belief; use one")
        return tuple(out)

    def factor(self, f: dict, where: str, key: str, bases) -> Factor:
        lo, hi, integer, allowed = self.key_domain(key, where, bases)
        has_levels, has_range = "levels" in f, "range" in f
        if has_levels == has_range:
            self.fail(f"{where} ({key}): give either levels = [...] or range = [lo, hi]")
        n_levels = f.get("n_levels")
        if n_levels is not None:
            if has_levels:
                self.fail(f"{where}.n_levels: only for a range (levels are listed already)")
            if isinstance(n_levels, bool) or not isinstance(n_levels, int) or not 2 <= n_levels <= 1000:
                self.fail(f"{where}.n_levels = {n_levels!r}: an integer 2..1000")
        if has_levels:
            levels = f["levels"]
            if not isinstance(levels, list) or not levels:
                self.fail(f"{where}.levels must be a non-empty array, got {_kind(levels)}")
            if allowed is not None:  # categorical
                for v in levels:
                    if v not in allowed:
                        self.fail(f"{where}.levels: {v!r} is not a value of {key} (allowed: {', '.join(map(repr, allowed))})")
            else:
                for v in levels:
                    if not _is_num(v):
                        self.fail(f"{where}.levels: {key} takes numbers, got {_kind(v)} {v!r}")
                    if integer and v != int(v):
                        self.fail(f"{where}.levels: {key} takes whole numbers, got {v!r}")
                    if not lo <= v <= hi:
                        self.fail(f"{where}.levels: {v:g} is out of range [{lo:g}, {hi:g}] for {key}")
                levels = [int(v) if integer else float(v) for v in levels]
            if len(set(levels)) != len(levels):
                self.fail(f"{where}.levels: repeated values {levels}")
            return Factor(key, levels=tuple(levels), integer=integer)
        if allowed is not None:
            self.fail(f"{where} ({key}): a categorical key takes levels, not a range")
        r = f["range"]
        if not isinstance(r, list) or len(r) != 2 or not all(_is_num(v) for v in r) or not r[0] < r[1]:
            self.fail(f"{where}.range must be [lo, hi] with lo < hi, got {r!r}")
        if not (lo <= r[0] and r[1] <= hi):
            self.fail(f"{where}.range = [{r[0]:g}, {r[1]:g}] is not inside [{lo:g}, {hi:g}] allowed for {key}")
        return Factor(key, lo=float(r[0]), hi=float(r[1]), n_levels=n_levels, integer=integer)

    def key_domain(self, key: str, where: str, bases):
        """(lo, hi, integer, categorical values or None) of a scenario key, or fail naming it."""
        table, _, name = key.partition(".")
        tables = {"plant": PLANT, "tcu": TCU}
        if table in tables:
            t = tables[table]
            refused = {"plant": {"grade_pct": "road.grade_pct", "actuator_model": "actuator.model"},
                       "tcu": {"x_kiss_init_mm": "clutch.kiss_point_estimate_mm"}}
            if name in refused.get(table, {}):
                self.fail(f"{where}.key = '{key}': use '{refused[table][name]}' for that")
            if name in t.fixed:
                self.fail(f"{where}.key = '{key}': {t.fixed[name]}")
            p = t.by_name.get(name)
            if p is None:
                self.fail(f"{where}.key = '{key}': {table} has no parameter '{name}' (see docs/{'controller' if table == 'tcu' else 'plant'}.md)")
            if p.shape:
                self.fail(f"{where}.key = '{key}': an array parameter cannot be a factor")
            return p.lo, p.hi, p.dtype is np.int64, None
        simple = {
            "clutch.wear": (None, None, False, tuple(WEARS)),
            "calibration": (None, None, False, tuple(CALIBRATIONS)),
            "actuator.model": (None, None, False, tuple(ACTUATORS)),
            "clutch.kiss_point_estimate_mm": (*KISS_RANGE_MM, False, None),
            "clutch.kiss_point_error_mm": (*KISS_ERROR_RANGE_MM, False, None),
            "road.grade_pct": (*GRADE_RANGE_PCT, False, None),
            "initial.w_e": (*W_E_RANGE_RAD_S, False, None),
            "initial.gear": (0, N_GEARS, True, None),
            "events.pedal": (0.0, 1.0, False, None),
        }
        if key in simple:
            if key == "events.pedal" and not all(any(e.pedal is not None for e in b.events) for b in bases):
                self.fail(f"{where}.key = 'events.pedal': a base scenario has no pedal event")
            return simple[key]
        m = _EVENT_KEY.fullmatch(key)
        if m:
            i, what = int(m.group(1)), m.group(2)
            for b in bases:
                if i >= len(b.events):
                    self.fail(f"{where}.key = '{key}': base '{b.name}' has {len(b.events)} event(s)")
                if what == "pedal" and b.events[i].pedal is None:
                    self.fail(f"{where}.key = '{key}': event {i} of base '{b.name}' sets no pedal")
            if what == "pedal":
                return 0.0, 1.0, False, None
            lo = max((b.events[i - 1].t_s if i > 0 else 0.0) for b in bases)
            hi = min((b.events[i + 1].t_s if i + 1 < len(b.events) else b.duration_s) for b in bases)
            return lo, hi, False, None  # within its neighbours: the events stay in time order
        self.fail(f"{where}.key = '{key}': not a scenario key that can vary (plant.<param>, tcu.<param>, "
                  "clutch.wear, clutch.kiss_point_estimate_mm, clutch.kiss_point_error_mm, road.grade_pct, actuator.model, initial.w_e, "
                  "initial.gear, events.pedal, events[i].pedal, events[i].t)")

    # -- bounds ---------------------------------------------------------------------------------

    def bounds(self, raw, factors) -> tuple[Bound, ...]:
        if not isinstance(raw, dict):
            self.fail(f"bounds must be a table of [bounds.<scope>] tables, got {_kind(raw)}")
        self.no_unknown(raw, "bounds", BOUND_SCOPES)
        keys = {f.key: f for f in factors}
        out = []
        for scope, table in raw.items():
            where = f"bounds.{scope}"
            if not isinstance(table, dict):
                self.fail(f"{where} must be a table of metric bounds, got {_kind(table)}")
            metrics, flags = (RUN_METRICS, RUN_FLAGS) if scope == "run" else (SHIFT_METRICS, SHIFT_FLAGS)
            self.no_unknown(table, where, (*flags, *metrics))
            for metric, spec in table.items():
                w = f"{where}.{metric}"
                if metric in flags:
                    if not isinstance(spec, bool):
                        self.fail(f"{w} must be true or false, got {_kind(spec)} {spec!r}")
                    out.append(Bound(scope, metric, equals=spec))
                    continue
                if not isinstance(spec, dict):
                    self.fail(f"{w} must be a table like {{ max = 1.0 }}, got {_kind(spec)} {spec!r}")
                self.no_unknown(spec, w, ("min", "max", "abs_max", "when"))
                vals = {}
                for k in ("min", "max", "abs_max"):
                    if k in spec:
                        if not _is_num(spec[k]):
                            self.fail(f"{w}.{k} must be a number, got {_kind(spec[k])} {spec[k]!r}")
                        vals[k] = float(spec[k])
                if not vals:
                    self.fail(f"{w}: give at least one of min, max, abs_max")
                if "min" in vals and "max" in vals and vals["min"] > vals["max"]:
                    self.fail(f"{w}: min {vals['min']:g} is above max {vals['max']:g}")
                out.append(Bound(scope, metric, when=self.when(spec.get("when"), w, keys), **vals))
        return tuple(out)

    def when(self, raw, where, keys) -> tuple:
        if raw is None:
            return ()
        if not isinstance(raw, dict) or not raw:
            self.fail(f"{where}.when must be a table of factor conditions, e.g. {{ \"events.pedal\" = {{ min = 0.3 }} }}")
        out = []
        for key, cond in raw.items():
            f = keys.get(key)
            if f is None:
                self.fail(f"{where}.when: '{key}' is not a factor of this campaign ({', '.join(keys) or 'none'})")
            if f.categorical:
                self.fail(f"{where}.when: '{key}' is categorical; conditions take numeric factors")
            if not isinstance(cond, dict) or not cond or set(cond) - {"min", "max"} or not all(_is_num(v) for v in cond.values()):
                self.fail(f"{where}.when.\"{key}\" must be a table with min and/or max numbers, got {cond!r}")
            out.append((key, float(cond.get("min", -math.inf)), float(cond.get("max", math.inf))))
        return tuple(out)
