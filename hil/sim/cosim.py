"""In-process co-simulation: plant + driver + TCU with plain function calls, no CAN.

The fastest path (sweeps, tests, benchmarks) and the reference that a lock-step HIL run must
reproduce up to the CAN quantisation. The order of one tick k is the lock-step order of the rig:

1. the plant's outputs at t_k (sensors) and, every `driver_period_ticks`, the driver's pedal and
   gear request reach the TCU (the DRIVER frame's period in the DBC: 10 ms);
2. the TCU steps and produces its command;
3. the row k of the signals is recorded (state at t_k, command of tick k);
4. the plant integrates [t_k, t_k+1) under that command (zero-order hold).

`hil.sim.rig.build_rig(scenario)` makes and resets every record; `simulate(scenario)` runs it
whole.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from blocks.codes import TICK_S
from blocks.jit import njit
from controller.precision import as_float
from controller.tcu import tcu_step
from hil.sim.rig import Rig, build_rig
from hil.sim.signals import SIGNALS_DTYPE
from plant.driver import driver_step
from plant.plant import plant_step

DRIVER_PERIOD_TICKS = 10  # DRIVER frame cycle time in hil/amt.dbc (a test keeps them equal)


@dataclass
class SimResult:
    scenario: object
    signals: np.ndarray
    sim_wall_s: float  # the stepping loop alone, without set-up and compile

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time (> 1: faster than real time)."""
        return (len(self.signals) * TICK_S) / self.sim_wall_s if self.sim_wall_s > 0 else float("inf")


class PlantRecords(NamedTuple):
    """The plant's and the driver's records of one closed loop (hil.sim.rig.PlantSide's), as
    one argument of the compiled loop: a named tuple costs nothing there (its fields are the
    records themselves, unpacked at compile time)."""
    p: np.void  # PLANT_P
    dw: np.void  # PLANT_DW
    u: np.void  # PLANT_U
    y: np.void  # PLANT_Y
    drv_p: np.void  # DRIVER_P
    drv_dw: np.void  # DRIVER_DW
    drv_y: np.void  # DRIVER_Y


class TcuRecords(NamedTuple):
    """The TCU's records of one closed loop (hil.sim.rig.TcuSide's), in its number format."""
    p: np.void  # TCU_P
    dw: np.void  # TCU_DW
    u: np.void  # TCU_U
    y: np.void  # TCU_Y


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
    pu["T_e_ref_nm"] = as_float(ty["T_e_ref_nm"])
    pu["x_c_ref_mm"] = as_float(ty["x_c_ref_mm"])
    pu["T_s_ref_nm"] = as_float(ty["T_s_ref_nm"])
    pu["gear_cmd"] = ty["gear_cmd"]


@njit
def record_plant(row, k, py, pu, dy):
    """The plant node's part of a signals row: truth at t_k and the command applied over tick k."""
    row["t"] = k * TICK_S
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
    row["T_c_hat"] = as_float(ty["T_c_hat_nm"])
    row["w_e_ref"] = as_float(ty["w_e_ref_rad_s"])
    row["w_c_ref"] = as_float(ty["w_c_ref_rad_s"])
    row["target_gear"] = ty["target_gear"]
    row["x_kiss_est"] = as_float(ty["x_kiss_est_mm"])
    row["tcu_status"] = status
    row["detectors_tcu"] = ty["detectors"]
    li = ty["loop_info"]
    row["c3_p"] = as_float(li[0, 0])
    row["c3_i"] = as_float(li[0, 1])
    row["c3_ff"] = as_float(li[0, 2])
    row["c3_lim"] = int(li[0, 3])
    row["slip_p"] = as_float(li[1, 0])
    row["slip_i"] = as_float(li[1, 1])
    row["slip_ff"] = as_float(li[1, 2])
    row["slip_lim"] = int(li[1, 3])
    row["sync_p"] = as_float(li[2, 0])
    row["sync_i"] = as_float(li[2, 1])
    row["sync_ff"] = as_float(li[2, 2])
    row["sync_lim"] = int(li[2, 3])


@njit
def run_ticks(plant, tcu, sig, k0, n, driver_period):
    """Run ticks k0 .. k0+n-1 of the closed loop of `plant` (PlantRecords) and `tcu`
    (TcuRecords), filling sig[k]."""
    pp, pdw, pu, py, dp, ddw, dy = plant
    tp, tdw, tu, ty = tcu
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
        record_plant(row, k, py, pu, dy)
        record_tcu(row, ty, status)
        plant_step(pp, pdw, pu, py)


def loop_records(rig: Rig) -> tuple[PlantRecords, TcuRecords]:
    """`run_ticks`' records of `rig` (views of the rig's own: a run steps the rig)."""
    ps, ts = rig.plant, rig.tcu
    return (PlantRecords(ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y, ps.drv_p, ps.drv_dw, ps.drv_y),
            TcuRecords(ts.tcu_p, ts.tcu_dw, ts.tcu_u, ts.tcu_y))


def loop_args(rig: Rig) -> tuple:
    """(plant, tcu, signals): `run_ticks`' records for `rig` and a fresh signal buffer."""
    sig = np.zeros(rig.n_ticks, SIGNALS_DTYPE)
    # touch every page of the signals before the timing, as a real-time program pre-faults its
    # memory: np.zeros maps them lazily, and the kernel's first-touch faults inside the loop
    # were 100-130 ns a tick of an 11 s run (4 MB of signals), more than the plant's tick
    sig.view(np.uint8).fill(0)
    return (*loop_records(rig), sig)


def run_rig(rig: Rig) -> SimResult:
    args = loop_args(rig)
    run_ticks(*args, 0, 0, DRIVER_PERIOD_TICKS)  # compile (or load from cache) outside the timing
    t0 = time.perf_counter()
    run_ticks(*args, 0, rig.n_ticks, DRIVER_PERIOD_TICKS)
    wall = time.perf_counter() - t0
    return SimResult(rig.scenario, args[-1], wall)


def simulate(scenario) -> SimResult:
    """Run `scenario` (a hil.sim.scenario.Scenario) closed loop in-process."""
    return run_rig(build_rig(scenario))
