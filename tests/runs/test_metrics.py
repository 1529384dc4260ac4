"""Shift metrics on synthetic signals whose indexes can be worked out by hand."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blocks.codes import PHASE_NAMES
from hil.runs.metrics import compute_metrics
from hil.sim.signals import SIGNALS_DTYPE

DT = 0.001
T_C_NM = 100.0
SLIP_SLOPE = 50.0  # rad/s^2: slip falls linearly to zero before lock-up


def upshift_2_3(n=3000):
    """Engaged in 2nd; TCU takes the request at tick 500, opens 501-699, synchronises 700-899,
    goes to the kiss point 900-999, closes 1000-1399, ENGAGED from 1400. The plant's clutch
    slips from 520 and locks at 1397, three ticks before the TCU declares ENGAGED."""
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear_request"] = np.where(k >= 495, 3, 7)  # the driver asked 5 ms before the TCU acted
    s["target_gear"] = np.where(k >= 500, 3, 2)
    s["gear"] = np.where(k < 700, 2, np.where(k < 900, 0, 3))
    s["phase"] = np.select([k < 501, k < 700, k < 900, k < 1000, k < 1400], [0, 1, 2, 3, 4], 0)
    s["locked"] = ((k < 520) | (k >= 1397)).astype(np.int64)
    s["w_c"] = 200.0
    slip = np.where((k >= 1300) & (k < 1397), SLIP_SLOPE * (1397 - k) * DT, 0.0)
    s["w_e"] = s["w_c"] + slip
    s["w_e"][900] = 150.0  # lowest engine speed inside the shift
    s["w_e"][n - 100] = 90.0  # lower still, but after the shift
    s["T_c"] = np.where(s["locked"] == 1, 80.0, T_C_NM)
    s["E_clutch"] = np.cumsum(np.abs(s["T_c"] * slip) * DT)
    a = np.ones(n)
    a[520:620] = 1.0 - (np.arange(520, 620) - 520) * 0.01  # -10 m/s^3 for 100 ms
    a[620:1850] = 0.0
    a[1850:1900] = (np.arange(1850, 1900) - 1850) * 0.02  # +20 m/s^3, inside lock-up + 0.5 s
    a[1900:] = 1.0
    a[2000:] = 6.0  # a step after the jerk window: excluded
    s["a"] = a
    return s


def test_completed_upshift_has_hand_computed_indexes():
    m = compute_metrics(upshift_2_3())
    assert m["n_shifts"] == 1 and m["all_shifts_completed"] is True
    (sh,) = m["shifts"]
    assert (sh["from_gear"], sh["to_gear"], sh["completed"]) == (2, 3, True)
    # the request is the target change one tick before the phase leaves ENGAGED
    assert sh["t_request"] == pytest.approx(0.500)
    assert sh["t_lockup"] == pytest.approx(1.400)
    assert sh["duration_s"] == pytest.approx(0.900)
    # eq. (17): sum over the ramp of T_c * slope * (1397 - k) * dt * dt, k = 1300..1396
    expected_energy = T_C_NM * SLIP_SLOPE * DT * DT * sum(range(1, 98))
    assert sh["energy_J"] == pytest.approx(expected_energy, rel=1e-9)
    assert sh["slip_accel_lockup_rad_s2"] == pytest.approx(-SLIP_SLOPE, rel=1e-9)
    assert sh["jerk_peak_m_s3"] == pytest.approx(20.0, rel=1e-9)
    assert sh["w_e_min_rad_s"] == pytest.approx(150.0)
    assert sh["phase_durations_s"] == pytest.approx(
        {"slipping_opening": 0.199, "synchronization": 0.200, "go_to_slipping": 0.100, "slipping_closing": 0.400}
    )
    assert m["w_e_min_rad_s"] == pytest.approx(90.0)
    assert m["driver_requests"] == [{"t": pytest.approx(0.495), "gear": 3, "served": True}]
    assert m["all_requests_served"] is True
    assert m["timing"] == {"sim_wall_s": None, "realtime_factor": None}


def test_metrics_are_strict_json():
    m = compute_metrics(upshift_2_3())
    assert json.loads(json.dumps(m, allow_nan=False)) == m


def test_shift_cut_off_by_the_end_of_the_run_is_incomplete():
    m = compute_metrics(upshift_2_3()[:1200])
    assert m["all_shifts_completed"] is False
    (sh,) = m["shifts"]
    assert sh["completed"] is False
    assert sh["t_lockup"] is None and sh["duration_s"] is None and sh["slip_accel_lockup_rad_s2"] is None
    assert sh["energy_J"] == pytest.approx(0.0)  # the slip ramp starts after tick 1200
    assert sh["jerk_peak_m_s3"] == pytest.approx(10.0, rel=1e-9)  # only the first ramp is in
    assert sh["phase_durations_s"]["slipping_closing"] == pytest.approx(0.200)


def test_two_shifts_in_a_row_are_found_separately():
    first = upshift_2_3(2000)
    second = upshift_2_3(2000)
    second["t"] += 2.0
    second["target_gear"] += 1
    second["gear_request"] = np.where(second["gear_request"] == 7, 3, 4)
    second["gear"] = np.where(second["gear"] == 0, 0, second["gear"] + 1)
    second["E_clutch"] += first["E_clutch"][-1]
    m = compute_metrics(np.concatenate([first, second]))
    assert [(s["from_gear"], s["to_gear"]) for s in m["shifts"]] == [(2, 3), (3, 4)]
    assert [s["t_request"] for s in m["shifts"]] == pytest.approx([0.5, 2.5])
    assert m["shifts"][0]["energy_J"] == pytest.approx(m["shifts"][1]["energy_J"], rel=1e-9)
    assert [(r["gear"], r["served"]) for r in m["driver_requests"]] == [(3, True), (4, True)]


def test_request_the_tcu_never_acted_on_is_reported_unserved():
    s = upshift_2_3()
    s["gear_request"][2200:] = 4  # the TCU stays in 3rd: a refused shift
    m = compute_metrics(s)
    assert m["all_shifts_completed"] is True
    assert m["all_requests_served"] is False
    assert m["driver_requests"][-1] == {"t": pytest.approx(2.2), "gear": 4, "served": False}


def test_request_for_the_engaged_gear_is_served_without_a_shift():
    s = upshift_2_3()
    s["gear_request"][2200:] = 3
    s["gear_request"][2100:2200] = 7
    m = compute_metrics(s)
    assert [(r["gear"], r["served"]) for r in m["driver_requests"]] == [(3, True), (3, True)]


def test_launch_from_neutral_starts_at_the_request_and_ends_at_lockup():
    n = 2000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear_request"] = np.where(k >= 195, 1, 7)
    s["target_gear"] = np.where(k >= 200, 1, 0)
    s["gear"] = np.where(k >= 230, 1, 0)
    s["phase"] = np.select([k < 210, k < 400, k < 1200], [5, 3, 4], 0)
    s["locked"] = (k >= 1190).astype(np.int64)
    s["w_e"] = 100.0
    ramp = 100.0 / 790 / DT  # rad/s^2: the clutch reaches the engine's 100 rad/s at tick 1190
    s["w_c"] = np.clip((k - 400) * ramp * DT, 0.0, 100.0)
    (sh,) = compute_metrics(s)["shifts"]
    assert (sh["from_gear"], sh["to_gear"]) == (0, 1)
    assert sh["t_request"] == pytest.approx(0.200) and sh["t_lockup"] == pytest.approx(1.200)
    assert sh["slip_accel_lockup_rad_s2"] == pytest.approx(-ramp, rel=1e-9)
    assert sh["phase_durations_s"]["go_to_slipping"] == pytest.approx(0.190)


def test_shift_to_neutral_completes_in_neutral_without_slip_index():
    n = 1000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear"] = np.where(k < 300, 3, 0)
    s["gear_request"] = np.where(k >= 95, 0, 7)
    s["target_gear"] = np.where(k >= 100, 0, 3)
    s["phase"] = np.select([k < 100, k < 300], [0, 1], 5)
    s["locked"] = (k < 150).astype(np.int64)
    m = compute_metrics(s)
    (sh,) = m["shifts"]
    assert m["all_requests_served"] is True
    assert (sh["from_gear"], sh["to_gear"], sh["completed"]) == (3, 0, True)
    assert sh["t_lockup"] == pytest.approx(0.300)
    assert sh["slip_accel_lockup_rad_s2"] is None


def test_run_without_shifts_reports_engine_minimum_and_status_bits():
    s = np.zeros(100, SIGNALS_DTYPE)
    s["t"] = np.arange(100) * DT
    s["w_e"] = np.linspace(300.0, 250.0, 100)
    s["locked"] = 1
    s["gear_request"] = 7
    s["tcu_status"][10] = 0b01
    s["tcu_status"][20] = 0b100
    m = compute_metrics(s)
    assert m["shifts"] == [] and m["all_shifts_completed"] is True
    assert m["driver_requests"] == [] and m["all_requests_served"] is True
    assert m["w_e_min_rad_s"] == pytest.approx(250.0)
    assert m["tcu_status_any"] == 0b101 and m["plant_status_any"] == 0
    assert m["duration_s"] == pytest.approx(0.1) and m["n_ticks"] == 100


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="SIGNALS_DTYPE"):
        compute_metrics(np.zeros(10))


def test_phase_names_match_the_controller():
    import controller.phases as phases

    for code, name in enumerate(PHASE_NAMES):
        assert getattr(phases, name) == code


def test_lockup_is_the_first_locked_tick_when_the_plant_locks_after_the_tcu_declares_it():
    s = upshift_2_3()
    s["locked"][1397:1403] = 0
    (sh,) = compute_metrics(s)["shifts"]
    assert sh["outcome"] == "completed"
    assert sh["t_lockup"] == pytest.approx(1.403) and sh["duration_s"] == pytest.approx(0.903)


def test_synchronization_timeout_is_aborted_and_the_retry_from_neutral_is_a_shift_of_its_own():
    n = 4000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear_request"] = np.where(k >= 100, 3, 7)
    s["target_gear"] = np.where(k >= 100, 3, 2)
    # opening 101-299, synchronization times out into NEUTRAL at 1100; the TCU retries at 2000
    s["phase"] = np.select([k < 101, k < 300, k < 1100, k < 2000, k < 2300, k < 2600, k < 3000], [0, 1, 2, 5, 2, 3, 4], 0)
    s["gear"] = np.select([k < 300, k < 2300], [2, 0], 3)
    s["locked"] = ((k < 120) | (k >= 3000)).astype(np.int64)
    m = compute_metrics(s)
    first, second = m["shifts"]
    assert (first["outcome"], first["completed"], first["to_gear"]) == ("aborted", False, 3)
    assert first["t_end"] == pytest.approx(1.1) and first["t_lockup"] is None
    assert first["phase_durations_s"]["synchronization"] == pytest.approx(0.8)
    assert (second["from_gear"], second["outcome"]) == (0, "completed")
    assert second["t_request"] == pytest.approx(2.0) and second["t_lockup"] == pytest.approx(3.0)
    assert m["all_shifts_completed"] is False
    assert m["driver_requests"] == [{"t": pytest.approx(0.1), "gear": 3, "served": True}]


def test_a_shift_back_into_the_gear_it_left_is_aborted():
    # the upshift gives up in the synchronization (the TCU's target back to 2, the old gear put
    # back in) and ends ENGAGED and locked in 2nd: no shift was done, and its request unserved
    n = 2000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear_request"] = np.where(k >= 100, 3, 7)
    s["target_gear"] = np.where((k >= 100) & (k < 900), 3, 2)
    s["phase"] = np.select([k < 101, k < 300, k < 900, k < 1000, k < 1300], [0, 1, 2, 3, 4], 0)
    s["gear"] = np.select([k < 300, k < 950], [2, 0], 2)
    s["locked"] = ((k < 120) | (k >= 1300)).astype(np.int64)
    m = compute_metrics(s)
    (sh,) = m["shifts"]
    assert (sh["from_gear"], sh["to_gear"], sh["outcome"], sh["completed"]) == (2, 2, "aborted", False)
    assert sh["duration_s"] is None and sh["t_end"] == pytest.approx(1.3)
    assert m["all_shifts_completed"] is False
    assert m["driver_requests"] == [{"t": pytest.approx(0.1), "gear": 3, "served": False}]
    # a launch that goes back to neutral is aborted too; a shift to neutral still completes there
    s["target_gear"] = np.where((k >= 100) & (k < 900), 1, 0)
    s["gear"] = 0
    s["phase"] = np.select([k < 101, k < 900], [5, 4], 5)
    (sh,) = compute_metrics(s)["shifts"]
    assert (sh["from_gear"], sh["to_gear"], sh["outcome"]) == (0, 0, "aborted")


def test_a_shift_from_neutral_after_a_fault_with_the_old_gear_still_in_is_completed():
    # a fault in slipping-closing: SAFE, then NEUTRAL (target 0) while 3rd is still in (the
    # safe state pulls it only later); the standing request for 3 is taken at 800 and the
    # clutch locks in 3rd: that second shift is done, not a return to the gear it left
    n = 2000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = k * DT
    s["gear_request"] = np.where(k >= 100, 3, 7)
    s["target_gear"] = np.select([k < 100, k < 700, k < 800], [2, 3, 0], 3)
    s["phase"] = np.select([k < 101, k < 300, k < 400, k < 500, k < 700, k < 801, k < 900, k < 1100],
                           [0, 1, 2, 3, 6, 5, 3, 4], 0)
    s["gear"] = np.select([k < 300, k < 400], [2, 0], 3)
    s["locked"] = ((k < 120) | (k >= 1100)).astype(np.int64)
    m = compute_metrics(s)
    second = m["shifts"][-1]
    assert (second["from_gear"], second["to_gear"], second["outcome"]) == (3, 3, "completed")
    assert second["t_request"] == pytest.approx(0.8) and second["t_lockup"] == pytest.approx(1.1)
    assert m["driver_requests"] == [{"t": pytest.approx(0.1), "gear": 3, "served": True}]


def test_run_that_ends_engaged_but_not_yet_locked_is_incomplete():
    s = upshift_2_3()[:1450]
    s["locked"][1397:] = 0
    (sh,) = compute_metrics(s)["shifts"]
    assert sh["outcome"] == "incomplete" and sh["t_end"] is None


@settings(max_examples=60, deadline=None)
@given(
    stretches=st.lists(
        st.tuples(st.sampled_from([0, 1, 2, 3, 4, 5, 6]), st.integers(1, 60), st.integers(0, 5), st.booleans()),
        min_size=1,
        max_size=25,
    )
)
def test_any_phase_sequence_gives_ordered_non_overlapping_shifts(stretches):
    phase, target, locked = [], [], []
    for code, length, gear, lock in stretches:
        phase += [code] * length
        target += [gear] * length
        locked += [int(lock)] * length
    n = len(phase)
    s = np.zeros(n, SIGNALS_DTYPE)
    s["t"] = np.arange(n) * DT
    s["phase"], s["target_gear"], s["locked"] = phase, target, locked
    s["gear_request"] = 7
    s["w_e"] = np.linspace(300.0, 200.0, n)
    m = compute_metrics(s)
    assert json.loads(json.dumps(m, allow_nan=False)) == m
    last_end = -1.0
    for sh in m["shifts"]:
        assert sh["t_request"] > last_end
        if sh["outcome"] == "incomplete":
            assert sh["t_end"] is None and sh is m["shifts"][-1]
            break
        assert sh["t_request"] <= sh["t_end"]
        assert (sh["t_lockup"] is not None) == (sh["outcome"] == "completed")
        assert sum(sh["phase_durations_s"].values()) <= sh["t_end"] - sh["t_request"] + 1e-9
        last_end = sh["t_end"]
    assert m["all_shifts_completed"] == all(sh["outcome"] == "completed" for sh in m["shifts"])
