"""Scenario files: what the driver does over time, from which initial state, with which clutch.

A scenario is a TOML file (format in docs/scenarios.md). `load_scenario` reads a built-in name
(`hil/scenarios/<name>.toml`) or a path, checks every key, type and range, and returns a frozen
`Scenario`. Every problem raises `ScenarioError` with one line naming the file and the field,
so the command line can print it as it is.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from blocks.codes import N_GEARS, TICK_S
from blocks.errors import InputError
from blocks.params import ParamError
from controller.calibrations import CALIBRATIONS, DEFAULT_CALIBRATION
from controller.params import TCU, check_tcu_params
from hil.sim.faults import Fault, read_faults
from plant.driver_params import MAX_EVENTS
from plant.params import ACTUATOR_MODELS, WEAR_CURVES, check_plant_params

DURATION_RANGE_S = (0.01, 600.0)
W_E_RANGE_RAD_S = (0.0, 700.0)
KISS_RANGE_MM = (0.5, 8.0)  # the range of the TCU's x_kiss_init_mm, which it initialises
KISS_ERROR_RANGE_MM = (-3.0, 3.0)  # belief minus truth
GRADE_RANGE_PCT = (-30.0, 30.0)
WEARS = {"a": "new", "b": "medium wear", "c": "high wear"}
ACTUATORS = {"first-order": "the paper's first-order equivalent of the closed position loop",
             "electrohydraulic": "the paper's eqs. (8)-(11) in a PI position loop"}
assert set(ACTUATORS) == set(ACTUATOR_MODELS)


class ScenarioError(InputError):
    """A scenario cannot be loaded; the message is one line naming the file and the field."""


@dataclass(frozen=True)
class Event:
    """A driver action at time `t_s` (s): a pedal step (0..1) and/or a gear request (0..5)."""

    t_s: float
    pedal: float | None = None
    shift_to: int | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # path of the TOML file
    description: str
    duration_s: float
    initial_gear: int  # 0 = neutral at standstill
    initial_w_e_rad_s: float
    wear: str  # "a" new, "b" medium, "c" high
    kiss_point_estimate_mm: float | None  # the TCU's initial belief; None = the TCU's default
    grade_pct: float  # road grade, positive uphill
    events: tuple[Event, ...]
    plant_overrides: dict = field(default_factory=dict)
    tcu_overrides: dict = field(default_factory=dict)
    kiss_point_error_mm: float | None = None  # the belief as an error on the true kiss point
    notes: tuple[str, ...] = ()  # one line each, e.g. a retired parameter the file still sets
    actuator_model: str = "first-order"  # the clutch actuator: a key of ACTUATORS
    calibration: str = "standard"  # the TCU's parameter set: a key of controller.calibrations.CALIBRATIONS
    faults: tuple[Fault, ...] = ()  # [[faults]] (hil.sim.faults), in file order

    @property
    def true_kiss_point_mm(self) -> float:
        """The plant's kiss point: its [plant] x_kiss_mm, else the wear curve's."""
        return float(self.plant_overrides.get("x_kiss_mm", WEAR_CURVES[self.wear]["x_kiss_mm"]))

    @property
    def kiss_belief_mm(self) -> float | None:
        """The TCU's initial kiss-point belief (mm), None for the TCU's default."""
        if self.kiss_point_error_mm is not None:
            return self.true_kiss_point_mm + self.kiss_point_error_mm
        return self.kiss_point_estimate_mm

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s / TICK_S)


def _scenario_dir() -> Path:
    # hil/scenarios/*.toml: shipped with the package as data
    return Path(__file__).resolve().parents[1] / "scenarios"


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted."""
    return sorted(p.name[: -len(".toml")] for p in _scenario_dir().iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a built-in scenario by name, or a scenario file by path."""
    text = str(name_or_path)
    if not text:
        raise ScenarioError("scenario: empty name (give a built-in name or a .toml path)")
    builtins = builtin_names()
    if text in builtins:
        path = _scenario_dir() / f"{text}.toml"
        return _load(path, label=f"{text}.toml")
    path = Path(text)
    if not path.is_file():
        if path.exists():
            raise ScenarioError(f"{text}: not a file")
        hint = "no such file" if (path.suffix or "/" in text) else f"no such file, and not a built-in scenario ({', '.join(builtins)})"
        raise ScenarioError(f"{text}: {hint}")
    return _load(path, label=text)


def with_faults(scenario: Scenario, raw: list, label: str) -> Scenario:
    """`scenario` with the [[faults]] tables `raw` (dicts, as in a file) in place of its own,
    checked as a file's are; errors start with `label`."""
    import dataclasses

    return dataclasses.replace(scenario, faults=read_faults(_Reader(label), raw, scenario.duration_s))


def _load(path: Path, label: str) -> Scenario:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{label}: cannot read ({e.strerror})") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{label}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{label}: TOML syntax error: {e}") from None
    return _Reader(label).scenario(doc, str(path.resolve()))


class _Reader:
    """Checks one document; every message starts with the file's label."""

    def __init__(self, label: str):
        self.label = label

    def fail(self, msg: str):
        raise ScenarioError(f"{self.label}: {msg}")

    def table(self, doc: dict, key: str, where: str, allowed: tuple[str, ...], required: bool) -> dict:
        value = doc.get(key)
        if value is None:
            if required:
                self.fail(f"missing table [{where}]")
            return {}
        if not isinstance(value, dict):
            self.fail(f"{where} must be a table, got {_kind(value)}")
        self.no_unknown(value, where, allowed)
        return value

    def no_unknown(self, d: dict, where: str, allowed: tuple[str, ...]):
        for key in d:
            if key not in allowed:
                self.fail(f"unknown key '{where + '.' if where else ''}{key}' (allowed: {', '.join(allowed)})")

    def number(self, d: dict, key: str, where: str, lo: float, hi: float, unit: str, required: bool = True, default=None):
        name = f"{where}.{key}" if where else key
        unit_ = f" {unit}" if unit else ""
        if key not in d:
            if required:
                self.fail(f"missing {name} (a number, {lo:g}..{hi:g}{unit_})")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{name} must be a number, got {_kind(v)} {v!r}")
        v = float(v)
        if not math.isfinite(v) or not lo <= v <= hi:
            self.fail(f"{name} = {v:g}{unit_} is out of range [{lo:g}, {hi:g}]")
        return v

    def integer(self, d: dict, key: str, where: str, lo: int, hi: int, meaning: str, required: bool = True):
        name = f"{where}.{key}" if where else key
        if key not in d:
            if required:
                self.fail(f"missing {name} ({meaning})")
            return None
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"{name} must be an integer, got {_kind(v)} {v!r}")
        if not lo <= v <= hi:
            self.fail(f"{name} = {v} is not a gear of this car (allowed {lo}..{hi}: {meaning})")
        return v

    def string(self, d: dict, key: str, where: str, required: bool, default: str = "") -> str:
        name = f"{where}.{key}" if where else key
        if key not in d:
            if required:
                self.fail(f"missing {name} (a string)")
            return default
        v = d[key]
        if not isinstance(v, str):
            self.fail(f"{name} must be a string, got {_kind(v)} {v!r}")
        return v

    def on_grid(self, value: float, name: str):
        ticks = value / TICK_S
        if abs(ticks - round(ticks)) > 1e-6:
            self.fail(f"{name} = {value:g} s is not a multiple of the {TICK_S * 1e3:g} ms tick")

    def scenario(self, doc: dict, source: str) -> Scenario:
        top = ("name", "description", "duration_s", "calibration", "initial", "clutch", "road", "actuator", "events", "plant", "tcu", "faults")
        self.no_unknown(doc, "", top)

        name = self.string(doc, "name", "", required=True).strip()
        if not name or len(name) > 64 or not name.isprintable():
            self.fail(f"name = {name!r} must be 1..64 printable characters")
        description = self.string(doc, "description", "", required=False)
        if "\n" in description.strip():
            self.fail("description must be one line")
        description = description.strip()

        duration = self.number(doc, "duration_s", "", *DURATION_RANGE_S, "s")
        self.on_grid(duration, "duration_s")

        initial = self.table(doc, "initial", "initial", ("gear", "w_e"), required=True)
        gear0 = self.integer(initial, "gear", "initial", 0, N_GEARS, "0 = neutral at standstill, 1..5")
        w_e0 = self.number(initial, "w_e", "initial", *W_E_RANGE_RAD_S, "rad/s")

        clutch = self.table(doc, "clutch", "clutch", ("wear", "kiss_point_estimate_mm", "kiss_point_error_mm"), required=True)
        wear = self.string(clutch, "wear", "clutch", required=True)
        if wear not in WEARS:
            self.fail(f"clutch.wear = {wear!r}: expected one of " + ", ".join(f"'{k}' ({v})" for k, v in WEARS.items()))
        kiss = self.number(clutch, "kiss_point_estimate_mm", "clutch", *KISS_RANGE_MM, "mm", required=False)
        kiss_err = self.number(clutch, "kiss_point_error_mm", "clutch", *KISS_ERROR_RANGE_MM, "mm", required=False)
        if kiss is not None and kiss_err is not None:
            self.fail("clutch: give kiss_point_estimate_mm or kiss_point_error_mm, not both")

        road = self.table(doc, "road", "road", ("grade_pct",), required=False)
        grade = self.number(road, "grade_pct", "road", *GRADE_RANGE_PCT, "%", required=False, default=0.0)

        calibration = self.string(doc, "calibration", "", required=False, default=DEFAULT_CALIBRATION)
        if calibration not in CALIBRATIONS:
            self.fail(f"calibration = {calibration!r}: expected one of {', '.join(map(repr, CALIBRATIONS))}")
        actuator = self.table(doc, "actuator", "actuator", ("model",), required=False)
        model = self.string(actuator, "model", "actuator", required=False, default="first-order")
        if model not in ACTUATORS:
            self.fail(f"actuator.model = {model!r}: expected one of " + ", ".join(f"'{k}' ({v})" for k, v in ACTUATORS.items()))

        events = self.events(doc.get("events", []), duration)
        faults = read_faults(self, doc.get("faults", []), duration)

        plant_overrides = self.overrides(doc, "plant")
        tcu_overrides = self.overrides(doc, "tcu")
        if "grade_pct" in plant_overrides:
            self.fail("plant.grade_pct: set the grade in [road] grade_pct, not in [plant]")
        if "actuator_model" in plant_overrides:
            self.fail("plant.actuator_model: choose the clutch actuator in [actuator] model, not in [plant]")
        if "x_kiss_init_mm" in tcu_overrides:
            self.fail("tcu.x_kiss_init_mm: set the TCU's initial belief in [clutch] kiss_point_estimate_mm, not in [tcu]")
        if kiss_err is not None:
            truth = float(plant_overrides.get("x_kiss_mm", WEAR_CURVES[wear]["x_kiss_mm"]))
            kiss = truth + kiss_err
            if not KISS_RANGE_MM[0] <= kiss <= KISS_RANGE_MM[1]:
                self.fail(f"clutch.kiss_point_error_mm = {kiss_err:g} mm puts the belief at {kiss:g} mm, "
                          f"outside [{KISS_RANGE_MM[0]:g}, {KISS_RANGE_MM[1]:g}]")
        self.check_params(plant_overrides, {**CALIBRATIONS[calibration], **tcu_overrides}, wear, grade, kiss, model)

        return Scenario(
            name=name,
            source=source,
            description=description,
            duration_s=duration,
            initial_gear=gear0,
            initial_w_e_rad_s=w_e0,
            wear=wear,
            kiss_point_estimate_mm=kiss if kiss_err is None else None,
            grade_pct=grade,
            events=events,
            plant_overrides=plant_overrides,
            tcu_overrides=tcu_overrides,
            kiss_point_error_mm=kiss_err,
            notes=tuple(f"{self.label}: {n}" for n in TCU.retired_in(tcu_overrides)),
            actuator_model=model,
            calibration=calibration,
            faults=faults,
        )

    def events(self, raw, duration: float) -> tuple[Event, ...]:
        if not isinstance(raw, list):
            self.fail(f"events must be an array of tables ([[events]]), got {_kind(raw)}")
        out: list[Event] = []
        for i, ev in enumerate(raw):
            where = f"events[{i}]"
            if not isinstance(ev, dict):
                self.fail(f"{where} must be a table, got {_kind(ev)}")
            self.no_unknown(ev, where, ("t", "pedal", "shift_to"))
            t = self.number(ev, "t", where, 0.0, DURATION_RANGE_S[1], "s")
            self.on_grid(t, f"{where}.t")
            if t > duration:
                self.fail(f"{where}.t = {t:g} s is beyond duration_s = {duration:g} s")
            pedal = self.number(ev, "pedal", where, 0.0, 1.0, "", required=False)
            shift_to = self.integer(ev, "shift_to", where, 0, N_GEARS, "0 = neutral, 1..5", required=False)
            if pedal is None and shift_to is None:
                self.fail(f"{where} at t = {t:g} s has neither pedal nor shift_to")
            if out:
                prev = out[-1]
                if t < prev.t_s:
                    self.fail(
                        f"{where}.t = {t:g} s is before events[{i - 1}].t = {prev.t_s:g} s (events must be in time order)"
                    )
                if t == prev.t_s and ((pedal is not None and prev.pedal is not None) or (shift_to is not None and prev.shift_to is not None)):
                    self.fail(f"{where} at t = {t:g} s sets the same input as events[{i - 1}] at the same time")
            out.append(Event(t_s=t, pedal=pedal, shift_to=shift_to))
        if len(out) > MAX_EVENTS:
            self.fail(f"events: {len(out)} events, at most {MAX_EVENTS}")
        return tuple(out)

    def overrides(self, doc: dict, key: str) -> dict:
        value = doc.get(key, {})
        if not isinstance(value, dict):
            self.fail(f"{key} must be a table of parameter overrides, got {_kind(value)}")
        for k, v in value.items():
            items = v if isinstance(v, list) else [v]
            if not items or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in items):
                self.fail(f"{key}.{k} must be a number or an array of numbers, got {_kind(v)} {v!r}")
        return dict(value)

    def check_params(self, plant_overrides: dict, tcu_overrides: dict, wear: str, grade: float, kiss, model: str):
        """Validate the overrides as the blocks will get them (tables and cross-checks, numba-free)."""
        where = f"{self.label}: "
        try:
            check_plant_params({"grade_pct": grade, "actuator_model": ACTUATOR_MODELS[model], **plant_overrides},
                               wear=wear, where=where)
            tcu = dict(tcu_overrides)
            if kiss is not None:
                tcu["x_kiss_init_mm"] = kiss
            check_tcu_params(tcu, where=where)
        except ParamError as e:
            raise ScenarioError(str(e)) from None


def _kind(v) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array", dict: "a table"}.get(
        type(v), type(v).__name__
    )
