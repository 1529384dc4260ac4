"""What several test files share: the closed loop ticked from Python, and short scenario files.

`python_closed_loop` is hil.sim.cosim.run_ticks' order of a tick (driver, the TCU's inputs from
the sensors, the TCU, its commands to the plant, the plant) with a test's hooks between, for the
tests (and the controller bench) that edit the TCU's inputs or read the records tick by tick.
`shift_scenario_toml` writes the one-shift scenario files the HIL, replay, fault and campaign
tests run (short, so that the slow paths stay cheap).
"""
from __future__ import annotations

from hil.sim.cosim import DRIVER_PERIOD_TICKS, sensors_to_tcu, tcu_to_plant
from hil.sim.rig import build_rig
from hil.sim.scenario import load_scenario


def python_closed_loop(rig_or_scenario="upshift-2-3", n_ticks=None, inputs=None, probe=None):
    """Tick the closed loop of a rig (or of a scenario's rig: a name, a path or a Scenario) for
    `n_ticks` (default: the scenario's). `inputs(k, u)` may edit the TCU's input record after the
    sensors have filled it (inputs_valid is 1 before it); `probe(k, ps, ts)` reads the plant and
    TCU sides after the TCU has stepped and before the plant does. Returns the rig."""
    from controller.tcu import tcu_step
    from plant.driver import driver_step
    from plant.plant import plant_step

    rig = rig_or_scenario
    if not hasattr(rig, "plant"):
        sc = load_scenario(rig) if isinstance(rig, str) or hasattr(rig, "is_file") else rig
        rig = build_rig(sc)
    ps, ts = rig.plant, rig.tcu
    for k in range(rig.n_ticks if n_ticks is None else n_ticks):
        if k > 0:
            driver_step(ps.drv_p, ps.drv_dw, ps.drv_y)
        if k % DRIVER_PERIOD_TICKS == 0:
            ts.tcu_u["pedal"] = ps.drv_y["pedal"]
            ts.tcu_u["gear_request"] = ps.drv_y["gear_request"]
        sensors_to_tcu(ps.plant_y, ts.tcu_u)
        ts.tcu_u["inputs_valid"] = 1
        if inputs is not None:
            inputs(k, ts.tcu_u)
        tcu_step(ts.tcu_p, ts.tcu_dw, ts.tcu_u, ts.tcu_y)
        if probe is not None:
            probe(k, ps, ts)
        tcu_to_plant(ts.tcu_y, ps.plant_u)
        plant_step(ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y)
    return rig


def shift_scenario_toml(name: str, duration_s: float, *, gear: int = 2, w_e_rad_s: float = 380.0, wear: str = "b",
                        pedal: float = 0.5, shift_at_s: float = 0.1, shift_to: int = 3, description: str | None = None,
                        clutch: str = "", tables: str = "") -> str:
    """A scenario file of one shift: engaged in `gear` at `w_e_rad_s`, the clutch `wear`
    (plus `clutch`: more [clutch] lines), the pedal at `pedal` from t = 0 and a shift to
    `shift_to` requested at `shift_at_s`; `tables`: more TOML ([plant], [tcu], [[faults]], ...)."""
    head = f'name = "{name}"\n' + (f'description = "{description}"\n' if description else "")
    return (f"{head}duration_s = {duration_s}\n[initial]\ngear = {gear}\nw_e = {w_e_rad_s}\n"
            f'[clutch]\nwear = "{wear}"\n{clutch}{tables}'
            f"[[events]]\nt = 0.0\npedal = {pedal}\n[[events]]\nt = {shift_at_s}\nshift_to = {shift_to}\n")
