"""Closed loop, in-process (plant + driver + TCU): shift quality, robustness, kiss learning,
bumpless transfer and the SAFE fallback, with the bounds of docs/controller.md section 7."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.phases import ENGAGED, NEUTRAL, SAFE, SYNCHRONIZATION
from controller.status import (
    ST_GTS_TIMEOUT,
    ST_LOCKUP_TIMEOUT,
    ST_SAFE,
    ST_SYNC_TIMEOUT,
)
from controller.tcu import make_tcu_params
from hil.runs.metrics import compute_metrics, scenario_metrics
from hil.sim.cosim import simulate
from hil.sim.rig import build_rig
from hil.sim.scenario import Event, builtin_names, load_scenario
from plant.params import WEAR_CURVES
from tests.helpers import python_closed_loop

P = make_tcu_params()
W_E_MIN = P["w_e_min_rad_s"]

# Regression bounds (docs/controller.md section 7): what the TCU measurably does today, with a
# margin, so that a change that makes a shift worse fails here. The comfort targets
# (0.5 s, 5 rad/s^2, 17.6 m/s^3) are measured against the envelope in bench/, and the reasons
# they are not met everywhere are in docs/controller.md. Two classes: the nominal built-ins
# (the paper's car, as calibrated), and the robust-* corners of the uncertainty envelope.
@dataclasses.dataclass(frozen=True)
class Bounds:
    shift_s: float        # request to lock-up, gearshifts
    launch_s: float       # request to lock-up, launch from standstill
    slip_accel: float     # |d(w_e - w_c)/dt| at lock-up (rad/s^2), eq. (16), gearshifts
    slip_accel_launch: float
    jerk: float           # m/s^3
    energy_j: dict        # eq. (17), per kind of shift
    reported: int = 0     # ST_* timeouts that are designed, reported exits here


NOMINAL = Bounds(shift_s=1.0, launch_s=2.3, slip_accel=60.0, slip_accel_launch=30.0, jerk=30.0,
                 energy_j={"upshift": 2600.0, "downshift": 400.0, "launch": 10000.0})
WRONG_KISS = dataclasses.replace(NOMINAL, jerk=90.0)  # the first shift with a belief 0.8-1.4 mm off the truth
# robust-launch-hill's lock-up lands at 294 rad/s^2 (measured): a 2000 kg car 15 % uphill, whose
# engine near idle cannot follow the landing's request (docs/controller.md section 7)
ROBUST = Bounds(shift_s=2.6, launch_s=2.6, slip_accel=120.0, slip_accel_launch=320.0, jerk=70.0,
                energy_j={"upshift": 30000.0, "downshift": 2500.0, "launch": 38000.0},  # robust-launch-hill 36185 J
                reported=ST_GTS_TIMEOUT)  # a kiss point beyond the belief's band is not felt
DTE_PHASE_MAX = 8.0       # N m per tick of T_e_ref across a phase change
DX_TICK_MAX = P["x_rate_max_mm_s"] * P["dt_s"] + 1e-9  # mm per tick of x_c_ref, anywhere
TIMEOUTS = ST_GTS_TIMEOUT | ST_LOCKUP_TIMEOUT | ST_SYNC_TIMEOUT | ST_SAFE

_RUNS: dict = {}


def _run(name):
    if name not in _RUNS:
        _RUNS[name] = simulate(load_scenario(name)).signals
    return _RUNS[name]


def _kind(shift):
    if shift["from_gear"] == 0:
        return "launch"
    return "upshift" if shift["to_gear"] > shift["from_gear"] else "downshift"


def _check_shift_quality(sig, b=NOMINAL):
    m = compute_metrics(sig)
    assert m["n_shifts"] >= 1 and m["all_shifts_completed"]
    assert m["w_e_min_rad_s"] >= W_E_MIN  # the true engine speed, whole run: no-kill (12)
    assert (m["tcu_status_any"] & TIMEOUTS & ~b.reported) == 0
    for sh in m["shifts"]:
        kind = _kind(sh)
        launch = kind == "launch"
        assert sh["duration_s"] <= (b.launch_s if launch else b.shift_s), sh
        assert abs(sh["slip_accel_lockup_rad_s2"]) <= (b.slip_accel_launch if launch else b.slip_accel), sh
        assert 0.0 <= sh["energy_J"] <= b.energy_j[kind], sh
        assert sh["jerk_peak_m_s3"] <= b.jerk, sh
    return m


def _bounds(sc):
    if sc.name.startswith("robust-"):
        return ROBUST
    return WRONG_KISS if sc.wear == "c" else NOMINAL


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_scenario_completes_its_shifts_within_bounds(name):
    sig = _run(name)
    sc = load_scenario(name)
    m = _check_shift_quality(sig, _bounds(sc))
    requested = [e.shift_to for e in sc.events if e.shift_to is not None]
    assert [sh["to_gear"] for sh in m["shifts"]] == requested
    assert sig["gear"][-1] == requested[-1] and sig["phase"][-1] == ENGAGED and sig["locked"][-1] == 1


FLOOR_MARGIN = 0.95  # a run below its floor means the floor model (plant.floor) is wrong


@pytest.mark.parametrize("calibration", ["standard", "comfort", "sport"])
def test_no_run_falls_below_its_physical_floor(calibration):
    """Every shift of every built-in scenario, with each shift program, takes at least 0.95 of
    the floor its plant allows at its program's jerk bound (docs/plant.md section 9)."""
    ratios = []
    for name in builtin_names():
        sc = dataclasses.replace(load_scenario(name), calibration=calibration)
        sig = _run(name) if calibration == "standard" else simulate(sc).signals
        for sh in scenario_metrics(sc, sig)["shifts"]:
            if sh["outcome"] == "completed" and np.isfinite(sh["duration_floor_s"] or np.inf):
                assert sh["duration_s"] >= FLOOR_MARGIN * sh["duration_floor_s"], (name, sh)
                ratios.append(sh["floor_ratio"])
    assert len(ratios) >= 20 and min(ratios) >= FLOOR_MARGIN


@pytest.mark.parametrize("name", [n for n in builtin_names() if not load_scenario(n).faults])
def test_no_detector_fires_in_a_fault_free_builtin_scenario(name):
    # the plausibility thresholds (controller.plausibility) against the nominal built-ins and
    # the robust-* corners (sensor noise and lag, torque estimate bias, wear, hill): no false alarm
    sig = _run(name)
    assert not sig["detectors_tcu"].any(), f"{name}: detectors {sorted(set(sig['detectors_tcu'][sig['detectors_tcu'] != 0]))}"


@pytest.mark.parametrize("name", builtin_names())
def test_no_jump_in_the_commands_at_phase_changes(name):
    sig = _run(name)
    k = np.flatnonzero(np.diff(sig["phase"]) != 0) + 1
    assert len(k) >= 4
    dTe = np.abs(np.diff(sig["T_e_ref"]))
    dx = np.abs(np.diff(sig["x_c_ref"]))
    around = np.concatenate([k - 1, k])  # the step into the new phase and its first step
    assert dTe[around].max() <= DTE_PHASE_MAX
    assert dx.max() <= DX_TICK_MAX


def _upshift_2_3(**changes):
    return dataclasses.replace(load_scenario("upshift-2-3"), **changes)


@pytest.mark.parametrize("wear", ["a", "b", "c"])
def test_the_same_upshift_with_every_clutch_wear(wear):
    """The TCU believes a medium-worn clutch (kiss 3.6 mm) whatever the truth (3.0 .. 4.4)."""
    sig = simulate(_upshift_2_3(wear=wear)).signals
    right = WEAR_CURVES[wear]["x_kiss_mm"] == P["x_kiss_init_mm"]
    m = _check_shift_quality(sig, NOMINAL if right else WRONG_KISS)
    assert m["shifts"][0]["to_gear"] == 3


def _repeated_2_3(wear, kiss0, n):
    ev = [Event(0.0, 0.5, None)]
    t = 0.5
    for _ in range(n):
        ev += [Event(round(t, 3), None, 3), Event(round(t + 1.5, 3), None, 2)]
        t += 3.0
    sc = _upshift_2_3(wear=wear, kiss_point_estimate_mm=kiss0, events=tuple(ev), duration_s=round(t, 3))
    sig = simulate(sc).signals
    m = compute_metrics(sig)
    est = [sig["x_kiss_est"][int(round(sh["t_lockup"] / 1e-3))] for sh in m["shifts"]]
    return sig, m, est


@pytest.mark.parametrize("wear,kiss0", [("a", 4.4), ("c", 3.0)])
def test_a_wrong_kiss_estimate_converges_over_repeated_shifts(wear, kiss0):
    sig, m, est = _repeated_2_3(wear, kiss0, 2)
    true_kiss = WEAR_CURVES[wear]["x_kiss_mm"]
    assert m["n_shifts"] == 4 and m["all_shifts_completed"]
    assert m["w_e_min_rad_s"] >= W_E_MIN
    err = np.abs(np.array(est) - true_kiss)
    assert abs(kiss0 - true_kiss) > 1.0
    assert np.all(np.diff(err) <= 1e-3 + np.maximum(0.0, 0.2 - err[:-1]))  # never moves away (beyond 0.2 mm)
    # within 0.3 mm after three shifts (0.5 mm steps; measured 0.01 / 0.03 mm for wear a, 0.25 /
    # 0.24 for wear c, then 0.22): what is left is the TCU map's toe against the wear curve's,
    # which the 10 N m detection threshold sees as a shifted kiss point, and the detection's lag
    # while the bearing rises at the torque plan's rate through the band (no slower creep)
    assert err[2] < 0.3 and err[3] < 0.3
    for i, sh in enumerate(m["shifts"]):
        assert abs(sh["slip_accel_lockup_rad_s2"]) <= NOMINAL.slip_accel
        assert sh["jerk_peak_m_s3"] <= (NOMINAL if i > 0 and err[i - 1] < 0.1 else WRONG_KISS).jerk


def _run_with_fault(sc, t_bad, t_good):
    """Closed loop in Python ticks with the TCU's inputs invalid over [t_bad, t_good)."""
    rig = build_rig(sc)
    n = rig.n_ticks
    out = {k: np.zeros(n) for k in ("w_e", "x_c", "gear", "locked", "phase", "T_e_ref", "gear_cmd")}

    def invalid(k, u):
        if t_bad <= k * 1e-3 < t_good:
            u["inputs_valid"] = 0

    def read(k, ps, ts):
        y = ps.plant_y
        for key, v in (("w_e", y["w_e_rad_s"]), ("x_c", y["x_c_mm"]), ("gear", y["gear"]),
                       ("locked", y["locked"]), ("phase", ts.tcu_y["phase"]),
                       ("T_e_ref", ts.tcu_y["T_e_ref_nm"]), ("gear_cmd", ts.tcu_y["gear_cmd"])):
            out[key][k] = v

    python_closed_loop(rig, inputs=invalid, probe=read)
    return out


def test_lost_inputs_while_engaged_hold_the_gear_and_limit_the_torque():
    out = _run_with_fault(_upshift_2_3(duration_s=2.0), 0.2, 0.4)
    safe = out["phase"] == SAFE
    assert safe.sum() > 150  # in SAFE from the debounce to n_recover after the inputs return
    assert np.all(out["gear"][safe] == 2) and np.all(out["locked"][safe] == 1)
    # the torque request ramps (at the engaged rate limit) down to the limp-home limit
    T = out["T_e_ref"][safe]
    n_ramp = int(np.ceil((T[0] - P["T_safe_max_nm"]) / P["T_e_step_nm"])) + 1
    assert np.all(np.abs(np.diff(T)) <= P["T_e_step_nm"] + 1e-9)
    assert T[n_ramp:].max() <= P["T_safe_max_nm"] + 1e-9
    # after recovery the request at 0.5 s is honoured and the shift completes
    assert out["phase"][-1] == ENGAGED and out["gear"][-1] == 3 and out["locked"][-1] == 1
    assert out["w_e"].min() >= W_E_MIN


def test_lost_inputs_during_a_shift_abort_to_neutral_then_serve_the_standing_request():
    ev = (Event(0.0, 0.5, None), Event(0.5, None, 3))
    out = _run_with_fault(_upshift_2_3(events=ev, duration_s=3.0), 0.70, 1.0)
    during = (np.arange(len(out["phase"])) * 1e-3 >= 0.85) & (out["phase"] == SAFE)
    assert during.any()
    kiss_true = WEAR_CURVES["b"]["x_kiss_mm"]
    assert np.all(out["x_c"][during] < kiss_true) and np.all(out["gear"][during] == 0)
    assert out["w_e"].min() >= W_E_MIN
    # recovered with no gear in: the driver still asks for 3rd, so the TCU engages it while
    # rolling (through synchronization and slipping-closing) instead of leaving the car in neutral
    k_rec = np.flatnonzero((out["phase"][1:] != SAFE) & (out["phase"][:-1] == SAFE)) + 1
    assert len(k_rec) == 1 and out["phase"][k_rec[0]] in (NEUTRAL, SYNCHRONIZATION)
    assert out["phase"][-1] == ENGAGED and out["gear"][-1] == 3 and out["locked"][-1] == 1


COMFORT_JERK_M_S3 = 10.0  # the comfort limit


@pytest.mark.parametrize("name", ["upshift-2-3", "downshift-5-4", "launch", "upshifts"])
def test_the_comfort_calibration_trades_time_for_a_lower_jerk(name):
    """`calibration = "comfort"` (controller.calibrations): every shift still completes, with a
    lower jerk peak than the standard calibration's, at the cost of time, and within the
    comfort limit except the 1->2 upshift (measured 12.6 m/s^3, in the synchronization: the
    first mode rings as the clutch lets go; docs/controller.md section 7 has every figure)."""
    std = compute_metrics(_run(name))
    comfort = compute_metrics(simulate(dataclasses.replace(load_scenario(name), calibration="comfort")).signals)
    assert comfort["all_shifts_completed"] and comfort["w_e_min_rad_s"] >= W_E_MIN
    for s, c in zip(std["shifts"], comfort["shifts"], strict=True):
        assert c["jerk_peak_m_s3"] < 0.8 * s["jerk_peak_m_s3"], (s, c)
        assert c["duration_s"] > s["duration_s"]
        if s["from_gear"] != 1:
            assert c["jerk_peak_m_s3"] <= COMFORT_JERK_M_S3, c
