"""A campaign's variants two ways, which must agree bit for bit (tests/campaigns/test_campaign.py):

- `variant_scenario(campaign, b, values, seed)`: the variant as a `Scenario`, the reference.
  `hil.sim.rig.build_rig` turns it into records, `hil.sim.resolved` writes it as the TOML
  that `amt-hil sim` reruns (the worst cases of a campaign are written this way).
- `VariantBatch`: the records of many variants of one base at once, for the compiled loop:
  the base's records built once (`build_rig`, validated), repeated, then each factor written
  into its column of the parameter arrays, as `build_rig` would have written it. The derived
  constants and the resets are left to the loop (hil.campaigns.batch), which calls the
  blocks' own init and reset functions per variant. Setting up a variant therefore costs a few
  array writes, not a parameter table's validation (~1.6 ms a variant; the run itself takes
  about as long), which a campaign does once for all its variants, vectorised (`check`).
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np

from blocks.codes import TICK_S
from controller.calibrations import CALIBRATIONS, JERK_BOUND_M_S3
from controller.params import TCU, tcu_cross_checks
from hil.sim.rig import build_rig, pedal_at_start
from hil.sim.scenario import Event
from plant.params import ACTUATOR_MODELS, WEAR_CURVES, plant_cross_checks

_EVENT_KEY = re.compile(r"events\[(\d+)\]\.(pedal|t)")
_BELIEF = TCU.by_name["x_kiss_init_mm"]


def variant_scenario(campaign, b: int, values: dict, noise_seed: int, index: int | None = None):
    """Variant `values` ({factor key: value}) of base `b` as a Scenario (the reference path)."""
    base = campaign.bases[b]
    plant = dict(base.plant_overrides)
    tcu = dict(base.tcu_overrides)
    fields = {}
    events = list(base.events)
    for key, v in values.items():
        table, _, name = key.partition(".")
        if table == "plant":
            plant[name] = _plain(v)
        elif table == "tcu":
            tcu[name] = _plain(v)
        elif key == "clutch.wear":
            fields["wear"] = str(v)
        elif key == "calibration":
            fields["calibration"] = str(v)
        elif key == "clutch.kiss_point_estimate_mm":
            fields.update(kiss_point_estimate_mm=float(v), kiss_point_error_mm=None)
        elif key == "clutch.kiss_point_error_mm":
            fields.update(kiss_point_error_mm=float(v), kiss_point_estimate_mm=None)
        elif key == "road.grade_pct":
            fields["grade_pct"] = float(v)
        elif key == "actuator.model":
            fields["actuator_model"] = str(v)
        elif key == "initial.w_e":
            fields["initial_w_e_rad_s"] = float(v)
        elif key == "initial.gear":
            fields["initial_gear"] = int(v)
        elif key == "events.pedal":
            events = [dataclasses.replace(e, pedal=float(v)) if e.pedal is not None else e for e in events]
        else:
            i, what = _event_key(key)
            e = events[i]
            events[i] = dataclasses.replace(e, pedal=float(v)) if what == "pedal" else Event(float(v), e.pedal, e.shift_to)
    if "plant.noise_seed" not in values:
        plant["noise_seed"] = int(noise_seed)
    tag = f"v{index}" if index is not None else "variant"
    return dataclasses.replace(base, name=f"{campaign.name}-{base.name}-{tag}"[:64], source=campaign.source,
                               plant_overrides=plant, tcu_overrides=tcu, events=tuple(events), **fields)


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def _event_key(key: str) -> tuple[int, str]:
    m = _EVENT_KEY.fullmatch(key)
    return int(m.group(1)), m.group(2)


@dataclasses.dataclass
class Template:
    """One base's records, built and validated once per process."""

    base: object
    plant_p: np.ndarray  # one-element arrays (parameter records with their derived fields)
    tcu_p: np.ndarray
    drv_p: np.ndarray
    n_ticks: int

    @classmethod
    def of(cls, base) -> Template:
        rig = build_rig(base)
        return cls(base, rig.plant.plant_p.base.copy(), rig.tcu.tcu_p.base.copy(), rig.plant.drv_p.base.copy(),
                   rig.n_ticks)


@dataclasses.dataclass
class VariantBatch:
    """Parameter records and start values of M variants of one base (arrays of length M)."""

    plant_p: np.ndarray
    tcu_p: np.ndarray
    drv_p: np.ndarray
    gear0: np.ndarray
    w_e0: np.ndarray
    pedal0: np.ndarray
    n_ticks: int
    jerk_bound: np.ndarray  # m/s^3: each variant's shift program's (hil.sim.rig.jerk_bound_of)

    @classmethod
    def of(cls, template: Template, columns: dict, seeds: np.ndarray) -> VariantBatch:
        """The variants whose factor values are `columns` ({key: array of M}) and noise seeds
        `seeds`, written into the template's records as build_rig would write them."""
        base = template.base
        m = len(seeds)
        pp = np.repeat(template.plant_p, m)
        tp = np.repeat(template.tcu_p, m)
        dp = np.repeat(template.drv_p, m)
        gear0 = np.full(m, base.initial_gear, np.int64)
        w_e0 = np.full(m, base.initial_w_e_rad_s, np.float64)

        # plant: the wear curve first, then [plant] (the base's and the factors'), as make_plant_params does
        if "clutch.wear" in columns:
            wear = columns["clutch.wear"]
            for name in ("x_kiss_mm", "T_c_full_nm"):
                if name not in base.plant_overrides:
                    pp[name] = [WEAR_CURVES[w][name] for w in wear]
        for key, col in columns.items():
            if key.startswith("plant."):
                pp[key[6:]] = col
        if "road.grade_pct" in columns:
            pp["grade_pct"] = columns["road.grade_pct"]
        if "actuator.model" in columns:
            pp["actuator_model"] = [ACTUATOR_MODELS[str(v)] for v in columns["actuator.model"]]
        if "plant.noise_seed" not in columns:
            pp["noise_seed"] = seeds

        # TCU: the calibration, [tcu] (the base's, then the factors'), then the belief (an
        # error follows the variant's true kiss point)
        if "calibration" in columns:
            cal = columns["calibration"]
            for name in {k for c in set(cal) for k in CALIBRATIONS[c]}:
                if name not in base.tcu_overrides:
                    default = template_default(template, base, name)
                    tp[name] = [CALIBRATIONS[c].get(name, default) for c in cal]
        for key, col in columns.items():
            if key.startswith("tcu."):
                tp[key[4:]] = col
        if "clutch.kiss_point_estimate_mm" in columns:
            tp["x_kiss_init_mm"] = columns["clutch.kiss_point_estimate_mm"]
        elif "clutch.kiss_point_error_mm" in columns:
            tp["x_kiss_init_mm"] = pp["x_kiss_mm"] + columns["clutch.kiss_point_error_mm"]
        elif base.kiss_point_error_mm is not None:
            tp["x_kiss_init_mm"] = pp["x_kiss_mm"] + base.kiss_point_error_mm

        # driver: the events
        if "events.pedal" in columns:
            for k, e in enumerate(base.events):
                if e.pedal is not None:
                    dp["ev_pedal"][:, k] = columns["events.pedal"]
        for key, col in columns.items():
            if key.startswith("events["):
                i, what = _event_key(key)
                if what == "pedal":
                    dp["ev_pedal"][:, i] = col
                else:
                    dp["ev_tick"][:, i] = np.round(np.asarray(col, np.float64) / TICK_S).astype(np.int64)
        if "initial.gear" in columns:
            gear0[:] = columns["initial.gear"]
        if "initial.w_e" in columns:
            w_e0[:] = columns["initial.w_e"]
        cal = columns.get("calibration", np.full(m, base.calibration, dtype=object))
        jerk = np.array([JERK_BOUND_M_S3[str(c)] for c in cal], np.float64)
        return cls(pp, tp, dp, gear0, w_e0, _pedal0(dp, base), template.n_ticks, jerk)

    def check(self, where: str, label) -> None:
        """The cross-checks of the plant and TCU tables over every variant at once, and the
        belief's range; ParamError names the first failing variant through `label(i)`."""
        from blocks.params import ParamError

        belief = self.tcu_p["x_kiss_init_mm"]
        bad = np.flatnonzero((belief < _BELIEF.lo) | (belief > _BELIEF.hi))
        if bad.size:
            i = int(bad[0])
            raise ParamError(f"{where}the kiss-point belief {belief[i]:g} mm is outside [{_BELIEF.lo:g}, {_BELIEF.hi:g}] "
                             f"({label(i)})")
        plant_cross_checks(self.plant_p, where, label)
        tcu_cross_checks(self.tcu_p, where, label)


def template_default(template, base, name):
    """A TCU parameter's value without the base's calibration: the table's default."""
    return TCU.by_name[name].value


def _pedal0(dp, base) -> np.ndarray:
    """The pedal at t = 0 of each variant: its first event at tick 0 that sets the pedal, as
    hil.sim.rig.pedal_at_start reads a scenario."""
    out = np.full(len(dp), pedal_at_start(base), np.float64)
    n = int(dp["n_events"][0]) if len(dp) else 0
    done = np.zeros(len(dp), bool)
    for k in range(n):
        hit = (~done) & (dp["ev_tick"][:, k] == 0) & ~np.isnan(dp["ev_pedal"][:, k])
        out[hit] = dp["ev_pedal"][hit, k]
        done |= hit
    out[~done] = 0.0
    return out
