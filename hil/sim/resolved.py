"""What a run really ran: every parameter as the blocks got it, and the scenario written out
with all of them, so that the run can be rerun exactly and compared later.

- `resolved_parameters(plant_p, tcu_p, drv_p)`: every plant, TCU and driver parameter after
  the wear curve and the overrides, by table (metrics.json's `parameters`).
- `resolved_scenario_toml(scenario, plant_p, tcu_p)`: the scenario as TOML with every
  parameter explicit in `[plant]` and `[tcu]` (the run folder's `scenario.toml`); loading it
  with `hil.sim.scenario.load_scenario` and running it gives the same records, hence the same
  signals, whatever defaults a later version of the rig has.
"""
from __future__ import annotations

from controller.params import TCU
from hil.sim import toml_out
from plant.driver_params import DRIVER
from plant.params import ACTUATOR_MODEL_NAMES, PLANT

# set elsewhere in a scenario file than in [plant] / [tcu] (hil.sim.scenario refuses them there)
_PLANT_ELSEWHERE = ("grade_pct", "actuator_model")  # [road] grade_pct, [actuator] model
_TCU_ELSEWHERE = ("x_kiss_init_mm",)         # [clutch] kiss_point_estimate_mm


def _values(table, rec, skip=()) -> dict:
    out = {}
    for p in table.params:
        if p.name in skip:
            continue
        v = rec[p.name]
        out[p.name] = v.tolist() if getattr(v, "shape", ()) else v.item()
    return out


def resolved_parameters(plant_p, tcu_p, drv_p=None) -> dict:
    """{"plant": {...}, "tcu": {...}, "driver": {...}}: every parameter of each table as used."""
    out = {"plant": _values(PLANT, plant_p), "tcu": _values(TCU, tcu_p)}
    if drv_p is not None:
        out["driver"] = _values(DRIVER, drv_p)
    return out


def scenario_doc(scenario, plant_p, tcu_p) -> dict:
    """The scenario as a TOML document (dict) with every parameter explicit."""
    doc = {"name": scenario.name}
    if scenario.description:
        doc["description"] = scenario.description
    doc["duration_s"] = float(scenario.duration_s)
    doc["calibration"] = scenario.calibration
    doc["initial"] = {"gear": int(scenario.initial_gear), "w_e": float(scenario.initial_w_e_rad_s)}
    doc["clutch"] = {"wear": scenario.wear, "kiss_point_estimate_mm": float(tcu_p["x_kiss_init_mm"])}
    doc["road"] = {"grade_pct": float(plant_p["grade_pct"])}
    doc["actuator"] = {"model": ACTUATOR_MODEL_NAMES[int(plant_p["actuator_model"])]}
    doc["plant"] = _values(PLANT, plant_p, _PLANT_ELSEWHERE)
    doc["tcu"] = _values(TCU, tcu_p, _TCU_ELSEWHERE)
    events = []
    for e in scenario.events:
        ev = {"t": float(e.t_s)}
        if e.pedal is not None:
            ev["pedal"] = float(e.pedal)
        if e.shift_to is not None:
            ev["shift_to"] = int(e.shift_to)
        events.append(ev)
    if events:
        doc["events"] = events
    if scenario.faults:
        doc["faults"] = [f.doc() for f in scenario.faults]
    return doc


def resolved_scenario_toml(scenario, plant_p, tcu_p, comment: str = "") -> str:
    """`scenario_doc` as TOML text, with `comment` as its header."""
    return toml_out.dumps(scenario_doc(scenario, plant_p, tcu_p), comment)
