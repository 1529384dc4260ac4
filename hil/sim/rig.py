"""The records of one closed loop (plant, driver, TCU) assembled from a scenario.

`build_plant_side(scenario)` and `build_tcu_side(scenario)` validate the scenario's parameter
overrides against the blocks' tables (ParamError, one line, naming the file) and reset the
records to the scenario's start; `build_rig` makes both. The in-process loop (hil.sim.cosim)
and the two HIL nodes (hil.nodes) step the same records.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blocks.jit import njit
from controller.calibrations import CALIBRATIONS, JERK_BOUND_M_S3
from controller.fixedrecords import check_fits, fixed_dtypes
from controller.tcu import tcu_reset
from controller.variants import (
    DEFAULT_VARIANT,
    FLOAT_TYPES,
    check_rounding,
    check_variant,
    make_variant_records,
    round_parameters,
    to_variant,
)
from plant.driver import driver_reset, make_driver_params, new_driver_records
from plant.params import ACTUATOR_MODELS
from plant.plant import make_plant_params, new_plant_records, plant_reset


@dataclass
class PlantSide:
    """Records of the plant node: plant block and driver block, reset to a scenario's start."""

    plant_p: np.void
    plant_dw: np.void
    plant_u: np.void
    plant_y: np.void
    drv_p: np.void
    drv_dw: np.void
    drv_y: np.void


@dataclass
class TcuSide:
    """Records of the TCU node, reset to a scenario's start, in the number format `variant`
    (controller.variants); `design_p` is the float64 parameter record they were made from
    (what a run reports as its parameters); `param_rounding`: the storage the float64 TCU's
    parameters were rounded into after that (controller.variants.round_parameters), or None."""

    tcu_p: np.void
    tcu_dw: np.void
    tcu_u: np.void
    tcu_y: np.void
    variant: str = DEFAULT_VARIANT
    design_p: np.void | None = None
    param_rounding: str | None = None

    def overflows(self) -> dict | None:
        """The fixed-point TCU's saturating stores so far (controller.fixedrecords.overflow_counts:
        total and by signal); None for a float TCU, which has none."""
        if self.variant in FLOAT_TYPES:
            return None
        from controller.fixedrecords import overflow_counts

        return overflow_counts({"dw": self.tcu_dw, "u": self.tcu_u, "y": self.tcu_y})


@dataclass
class Rig:
    """All records of one closed loop (plant, driver, TCU)."""

    scenario: object
    plant: PlantSide
    tcu: TcuSide
    n_ticks: int


@njit
def initial_state(p, gear, w_e_rad_s, pedal0):
    """Plant initial state (gear, w_e, w_c, w_w, x_c, T_e) from the initial gear, engine speed
    (rad/s) and pedal at t = 0, with plant parameter record `p` (derived fields filled).

    In a gear: clutch closed and locked, car at the speed the engine speed gives in that gear,
    engine delivering what the pedal at t = 0 asks of the engine ECU (linear pedal map to
    T_e_max), so that a run starts in steady driving rather than with a torque step.
    In neutral: standstill, clutch open, mainshaft at rest, engine at the given speed (idle),
    no torque. Jitted: a campaign's compiled loop starts every variant with it.
    """
    if gear > 0:
        return gear, w_e_rad_s, w_e_rad_s, w_e_rad_s / p["i_tot"][gear], p["x_full_mm"], pedal0 * p["T_e_max_nm"]
    return 0, w_e_rad_s, 0.0, 0.0, 0.0, 0.0


def pedal_at_start(scenario) -> float:
    """The pedal of the scenario's event at t = 0 (0 if none)."""
    return next((e.pedal for e in scenario.events if e.t_s == 0.0 and e.pedal is not None), 0.0)


def plant_overrides_of(scenario) -> dict:
    """What the plant's parameter record gets from a scenario besides its wear curve: [road]
    grade_pct, [actuator] model and [plant]."""
    return {"grade_pct": scenario.grade_pct, "actuator_model": ACTUATOR_MODELS[scenario.actuator_model],
            **scenario.plant_overrides}


def tcu_overrides_of(scenario) -> dict:
    """What the TCU's parameter record gets from a scenario: its calibration, [tcu] on top,
    and the kiss-point belief."""
    over = {**CALIBRATIONS[scenario.calibration], **scenario.tcu_overrides}  # [tcu] wins
    belief = scenario.kiss_belief_mm
    if belief is not None:
        over["x_kiss_init_mm"] = belief
    return over


def _where(scenario, where):
    return f"{scenario.source}: " if where is None else where


def plant_params_of(scenario, where: str | None = None) -> np.void:
    """The plant parameter record of `scenario` (its wear, road and [plant]), validated, with its
    derived constants."""
    return make_plant_params(plant_overrides_of(scenario), wear=scenario.wear, where=_where(scenario, where))


def jerk_bound_of(scenario) -> float:
    """The vehicle jerk (m/s^3) the scenario's shift program is judged against."""
    return JERK_BOUND_M_S3[scenario.calibration]


def build_plant_side(scenario, where: str | None = None) -> PlantSide:
    """Plant and driver records for `scenario`, validated and reset to its start."""
    where = _where(scenario, where)
    plant_p = plant_params_of(scenario, where)
    plant_dw, plant_u, plant_y = new_plant_records()
    gear, w_e, w_c, w_w, x_c, T_e = initial_state(plant_p, scenario.initial_gear, scenario.initial_w_e_rad_s,
                                                  pedal_at_start(scenario))
    plant_reset(plant_p, plant_dw, plant_y, gear, w_e, w_c, w_w, x_c, T_e)
    drv_p = make_driver_params([(e.t_s, e.pedal, e.shift_to) for e in scenario.events], where=where)
    drv_dw, drv_y = new_driver_records()
    driver_reset(drv_p, drv_dw, drv_y)
    return PlantSide(plant_p, plant_dw, plant_u, plant_y, drv_p, drv_dw, drv_y)


def build_tcu_side(scenario, where: str | None = None, variant: str = DEFAULT_VARIANT,
                   round_params: str | None = None) -> TcuSide:
    """TCU records of `variant` (float64 | float32 | fixed) for `scenario` (its overrides and
    kiss-point belief), reset to its start. The fixed-point records are the float64 ones reset and then converted
    (controller.variants.to_variant). `round_params` (float64 only): the parameters rounded into
    that format's storage before the reset (controller.variants.round_parameters)."""
    where = _where(scenario, where)
    check_variant(variant, where)
    overrides = tcu_overrides_of(scenario)
    if round_params is not None:
        design_p, dw, u, y = make_variant_records(check_rounding(round_params, variant, where), overrides, where=where)
        if round_params == "fixed":
            check_fits(design_p, fixed_dtypes(design_p)[0], where)  # a value its format cannot hold is refused, not clamped
        p = design_p.copy()
        round_parameters(p, round_params)
        tcu_reset(p, dw, y, scenario.initial_gear)
        # the run reports the parameters as designed: its scenario.toml with the same rounding reruns it
        return TcuSide(p, dw, u, y, variant, design_p, round_params)
    if variant not in FLOAT_TYPES:
        p, dw, u, y = make_variant_records(DEFAULT_VARIANT, overrides, where=where)
        tcu_reset(p, dw, y, scenario.initial_gear)
        return TcuSide(*to_variant(variant, p, dw, u, y, where), variant, p)
    # the parameter table validated once: float32's records are float64's rounded
    design_p = make_variant_records(DEFAULT_VARIANT, overrides, where=where)[0]
    tcu_p, tcu_dw, tcu_u, tcu_y = make_variant_records(variant, overrides, where=where, p64=design_p)
    tcu_reset(tcu_p, tcu_dw, tcu_y, scenario.initial_gear)
    return TcuSide(tcu_p, tcu_dw, tcu_u, tcu_y, variant, design_p)


def build_rig(scenario, where: str | None = None, tcu_variant: str = DEFAULT_VARIANT,
              round_params: str | None = None) -> Rig:
    """Records for `scenario`, validated (parameter overrides) and reset to its start; the TCU
    in the number format `tcu_variant`, its parameters rounded into `round_params`'s storage if
    given (float64 only)."""
    return Rig(scenario, build_plant_side(scenario, where), build_tcu_side(scenario, where, tcu_variant, round_params),
               scenario.n_ticks)
