"""In-process co-simulation: plant + driver + TCU with plain function calls, no CAN.

The fastest path (sweeps, tests, benchmarks) and the reference that a lock-step HIL run must
reproduce up to the CAN quantisation. The order of one tick k is the lock-step order of the rig:

1. the plant's outputs at t_k (sensors) and, every `driver_period_ticks`, the driver's pedal and
   gear request reach the TCU (the DRIVER frame's period in the DBC: 10 ms);
2. the TCU steps and produces its command;
3. the row k of the signals is recorded (state at t_k, command of tick k);
4. the plant integrates [t_k, t_k+1) under that command (zero-order hold).

`build_rig(scenario)` makes and resets every record; `simulate(scenario)` runs it whole.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from blocks.jit import njit
from blocks.params import state_record
from controller.tcu import TCU_DW, TCU_U, TCU_Y, make_tcu_params, tcu_reset, tcu_step
from hil.signals import SIGNALS_DTYPE
from plant.driver import driver_reset, driver_step, make_driver_params, new_driver_records
from plant.params import make_plant_params
from plant.plant import new_plant_records, plant_reset, plant_step

DRIVER_PERIOD_TICKS = 10  # DRIVER frame cycle time in hil/amt.dbc (a test keeps them equal)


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
    """Records of the TCU node, reset to a scenario's start."""

    tcu_p: np.void
    tcu_dw: np.void
    tcu_u: np.void
    tcu_y: np.void


@dataclass
class Rig:
    """All records of one closed loop (plant, driver, TCU)."""

    scenario: object
    plant: PlantSide
    tcu: TcuSide
    n_ticks: int


@dataclass
class SimResult:
    scenario: object
    signals: np.ndarray
    sim_wall_s: float  # the stepping loop alone, without set-up and compile

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time (> 1: faster than real time)."""
        return (len(self.signals) * 1e-3) / self.sim_wall_s if self.sim_wall_s > 0 else float("inf")


def initial_state(plant_p, scenario):
    """Plant initial state (gear, w_e, w_c, w_w, x_c, T_e) of a scenario.

    In a gear: clutch closed and locked, car at the speed the engine speed gives in that gear,
    engine delivering what the pedal at t = 0 asks of the engine ECU (linear pedal map to
    T_e_max), so that a run starts in steady driving rather than with a torque step.
    In neutral: standstill, clutch open, mainshaft at rest, engine at the given speed (idle),
    no torque.
    """
    g = scenario.initial_gear
    w_e = scenario.initial_w_e_rad_s
    if g > 0:
        pedal0 = next((e.pedal for e in scenario.events if e.t_s == 0.0 and e.pedal is not None), 0.0)
        T_e = pedal0 * plant_p["T_e_max_nm"]
        return g, w_e, w_e, w_e / plant_p["i_tot"][g], plant_p["x_full_mm"], T_e
    return 0, w_e, 0.0, 0.0, 0.0, 0.0


def _where(scenario, where):
    return f"{scenario.source}: " if where is None else where


def build_plant_side(scenario, where: str | None = None) -> PlantSide:
    """Plant and driver records for `scenario`, validated and reset to its start."""
    where = _where(scenario, where)
    overrides = {"grade_pct": scenario.grade_pct, **scenario.plant_overrides}
    plant_p = make_plant_params(overrides, wear=scenario.wear, where=where)
    plant_dw, plant_u, plant_y = new_plant_records()
    gear, w_e, w_c, w_w, x_c, T_e = initial_state(plant_p, scenario)
    plant_reset(plant_p, plant_dw, plant_y, gear, w_e, w_c, w_w, x_c, T_e)
    drv_p = make_driver_params([(e.t_s, e.pedal, e.shift_to) for e in scenario.events], where=where)
    drv_dw, drv_y = new_driver_records()
    driver_reset(drv_p, drv_dw, drv_y)
    return PlantSide(plant_p, plant_dw, plant_u, plant_y, drv_p, drv_dw, drv_y)


def build_tcu_side(scenario, where: str | None = None) -> TcuSide:
    """TCU records for `scenario` (its overrides and kiss-point belief), reset to its start."""
    where = _where(scenario, where)
    tcu_over = dict(scenario.tcu_overrides)
    if scenario.kiss_point_estimate_mm is not None:
        tcu_over["x_kiss_init_mm"] = scenario.kiss_point_estimate_mm
    tcu_p = make_tcu_params(tcu_over, where=where)
    tcu_dw, tcu_u, tcu_y = state_record(TCU_DW), state_record(TCU_U), state_record(TCU_Y)
    tcu_reset(tcu_p, tcu_dw, tcu_y, scenario.initial_gear)
    return TcuSide(tcu_p, tcu_dw, tcu_u, tcu_y)


def build_rig(scenario, where: str | None = None) -> Rig:
    """Records for `scenario`, validated (parameter overrides) and reset to its start."""
    return Rig(scenario, build_plant_side(scenario, where), build_tcu_side(scenario, where), scenario.n_ticks)


@njit
def sensors_to_tcu(py, tu):
    """What the TCU's inputs get from the plant's sensor outputs (the PLANT_* frames)."""
    tu["w_e_meas_rad_s"] = py["w_e_meas_rad_s"]
    tu["w_c_meas_rad_s"] = py["w_c_meas_rad_s"]
    tu["w_w_meas_rad_s"] = py["w_w_meas_rad_s"]
    tu["x_c_meas_mm"] = py["x_c_meas_mm"]
    tu["T_e_est_nm"] = py["T_e_est_nm"]
    tu["gear_meas"] = py["gear_meas"]


@njit
def tcu_to_plant(ty, pu):
    """What the plant's commands get from the TCU's outputs (the TCU_Command frame)."""
    pu["T_e_ref_nm"] = ty["T_e_ref_nm"]
    pu["x_c_ref_mm"] = ty["x_c_ref_mm"]
    pu["T_s_ref_nm"] = ty["T_s_ref_nm"]
    pu["gear_cmd"] = ty["gear_cmd"]


@njit
def record_plant(row, k, dt_s, py, pu, dy):
    """The plant node's part of a signals row: truth at t_k and the command applied over tick k."""
    row["t"] = k * dt_s
    row["gear"] = py["gear"]
    row["w_e"] = py["w_e_rad_s"]
    row["w_c"] = py["w_c_rad_s"]
    row["w_w"] = py["w_w_rad_s"]
    row["x_c"] = py["x_c_mm"]
    row["x_c_ref"] = pu["x_c_ref_mm"]
    row["T_e"] = py["T_e_nm"]
    row["T_e_ref"] = pu["T_e_ref_nm"]
    row["T_c"] = py["T_c_nm"]
    row["gear_cmd"] = pu["gear_cmd"]
    row["gear_request"] = dy["gear_request"]
    row["pedal"] = dy["pedal"]
    row["T_s"] = py["T_s_nm"]
    row["T_s_ref"] = pu["T_s_ref_nm"]
    row["locked"] = py["locked"]
    row["v"] = py["v_m_s"]
    row["a"] = py["a_m_s2"]
    row["E_engine"] = py["E_engine_J"]
    row["E_clutch"] = py["E_clutch_J"]
    row["E_sync"] = py["E_sync_J"]
    row["E_damp"] = py["E_damp_J"]
    row["E_load"] = py["E_load_J"]
    row["E_kin"] = py["E_kin_J"]
    row["plant_status"] = py["status"]


@njit
def record_tcu(row, ty, status):
    """The TCU's part of a signals row: its phase, references and estimates."""
    row["phase"] = ty["phase"]
    row["T_c_hat"] = ty["T_c_hat_nm"]
    row["w_e_ref"] = ty["w_e_ref_rad_s"]
    row["w_c_ref"] = ty["w_c_ref_rad_s"]
    row["target_gear"] = ty["target_gear"]
    row["x_kiss_est"] = ty["x_kiss_est_mm"]
    row["tcu_status"] = status


@njit
def run_ticks(pp, pdw, pu, py, dp, ddw, dy, tp, tdw, tu, ty, sig, k0, n, driver_period):
    """Run ticks k0 .. k0+n-1 of the closed loop, filling sig[k]."""
    dt_s = pp["dt_s"]
    for k in range(k0, k0 + n):
        if k > 0:
            driver_step(dp, ddw, dy)
        if k % driver_period == 0:
            tu["pedal"] = dy["pedal"]
            tu["gear_request"] = dy["gear_request"]
        sensors_to_tcu(py, tu)
        tu["inputs_valid"] = 1
        status = tcu_step(tp, tdw, tu, ty)
        tcu_to_plant(ty, pu)
        row = sig[k]
        record_plant(row, k, dt_s, py, pu, dy)
        record_tcu(row, ty, status)
        plant_step(pp, pdw, pu, py)


# Entry points for the HIL nodes, which call the blocks from Python once per tick. Each takes
# the one-element arrays behind the records (`record.base`): numba unboxes an array in about
# 1 us, a record of this size in about 20-40 us (bench/RESULTS.md), which is most of a tick.

@njit
def node_driver_step(dp, ddw, dy):
    return driver_step(dp[0], ddw[0], dy[0])


@njit
def node_plant_step(sig, k, pp, pdw, pu, py, dy):
    """Record row k of the plant node (truth at t_k, the command of tick k), then integrate tick k."""
    record_plant(sig[k], k, pp[0]["dt_s"], py[0], pu[0], dy[0])
    return plant_step(pp[0], pdw[0], pu[0], py[0])


@njit
def node_tcu_step(tp, tdw, tu, ty):
    return tcu_step(tp[0], tdw[0], tu[0], ty[0])


def run_rig(rig: Rig) -> SimResult:
    sig = np.zeros(rig.n_ticks, SIGNALS_DTYPE)
    ps, ts = rig.plant, rig.tcu
    args = (ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y, ps.drv_p, ps.drv_dw, ps.drv_y,
            ts.tcu_p, ts.tcu_dw, ts.tcu_u, ts.tcu_y, sig)
    run_ticks(*args, 0, 0, DRIVER_PERIOD_TICKS)  # compile (or load from cache) outside the timing
    t0 = time.perf_counter()
    run_ticks(*args, 0, rig.n_ticks, DRIVER_PERIOD_TICKS)
    wall = time.perf_counter() - t0
    return SimResult(rig.scenario, sig, wall)


def simulate(scenario) -> SimResult:
    """Run `scenario` (a hil.scenario.Scenario) closed loop in-process."""
    return run_rig(build_rig(scenario))


def compile_all(scenario_name: str = "upshift-2-3") -> None:
    """Compile (or load from the cache) every jitted function the sim and the HIL nodes use,
    by running a few ticks of each path; for a cache to be warm before a slow machine (the vcan
    VM) or a real-time run needs it."""
    from hil.scenario import load_scenario

    rig = build_rig(load_scenario(scenario_name))
    ps, ts = rig.plant, rig.tcu
    sig = np.zeros(20, SIGNALS_DTYPE)
    run_ticks(ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y, ps.drv_p, ps.drv_dw, ps.drv_y,
              ts.tcu_p, ts.tcu_dw, ts.tcu_u, ts.tcu_y, sig, 0, 10, DRIVER_PERIOD_TICKS)
    plant = tuple(r.base for r in (ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y, ps.drv_y))
    node_plant_step(sig, 10, *plant)
    node_driver_step(ps.drv_p.base, ps.drv_dw.base, ps.drv_y.base)
    node_tcu_step(ts.tcu_p.base, ts.tcu_dw.base, ts.tcu_u.base, ts.tcu_y.base)
