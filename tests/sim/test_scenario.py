"""Scenario files: the built-ins load, and every kind of bad input is one line naming file and field."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest

from hil.sim.scenario import Event, ScenarioError, builtin_names, load_scenario

MINIMAL = """\
name = "my-shift"
duration_s = 3.0
[initial]
gear = 2
w_e = 300.0
[clutch]
wear = "b"
kiss_point_estimate_mm = 3.2
[[events]]
t = 0.0
pedal = 0.3
[[events]]
t = 0.5
shift_to = 3
"""


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    # relative paths, so that messages read as a user would see them: "my.toml: ..."
    monkeypatch.chdir(tmp_path)


def write(tmp_path, text, name="my.toml"):
    (tmp_path / name).write_text(textwrap.dedent(text))
    return name


def error_of(path) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_builtins_are_the_papers_figures_and_all_load():
    assert builtin_names() == ["downshift-5-4", "fault-crc-burst", "fault-frozen-counter", "fault-masquerade",
                               "fault-random-loss", "fault-speeds-lost", "fault-stuck-clutch-speed", "fault-tcu-kill",
                               "fault-tcu-pause", "launch", "robust-downshift", "robust-estimate", "robust-kiss",
                               "robust-lag-noise", "robust-launch-hill", "upshift-2-3", "upshift-2-3-high-wear",
                               "upshifts"]
    for name in builtin_names():
        s = load_scenario(name)
        assert s.name == name
        assert s.description
        assert s.source.endswith(f"{name}.toml")


def test_builtin_upshifts_request_each_gear_in_turn_from_first():
    s = load_scenario("upshifts")
    assert s.initial_gear == 1 and s.wear == "b"
    assert [e.shift_to for e in s.events if e.shift_to is not None] == [2, 3, 4, 5]


def test_builtin_downshift_keeps_engine_below_max_speed_in_fourth():
    s = load_scenario("downshift-5-4")
    ig = (3.08, 2.23, 1.52, 1.16, 0.91)
    assert s.initial_gear == 5
    assert s.initial_w_e_rad_s * ig[3] / ig[4] < 650.0


def test_builtin_high_wear_differs_from_fig10_only_in_wear():
    b, c = load_scenario("upshift-2-3"), load_scenario("upshift-2-3-high-wear")
    assert (b.wear, c.wear) == ("b", "c")
    assert b.events == c.events and b.initial_w_e_rad_s == c.initial_w_e_rad_s


def test_minimal_file_gives_every_field(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL))
    assert s.name == "my-shift"
    assert s.duration_s == 3.0 and s.n_ticks == 3000
    assert (s.initial_gear, s.initial_w_e_rad_s) == (2, 300.0)
    assert (s.wear, s.kiss_point_estimate_mm, s.grade_pct) == ("b", 3.2, 0.0)
    assert s.events == (Event(0.0, 0.3, None), Event(0.5, None, 3))
    assert s.plant_overrides == {} and s.tcu_overrides == {}
    assert s.description == ""


def test_optional_tables_are_read(tmp_path):
    text = MINIMAL.replace('name = "my-shift"', 'name = "my-shift"\ndescription = "uphill"') + (
        "[road]\ngrade_pct = 5\n[plant]\ntau_x_s = 0.02\n[tcu]\ni_g = [3.0, 2.2, 1.5, 1.1, 0.9]\n"
    )
    s = load_scenario(write(tmp_path, text))
    assert s.description == "uphill"
    assert s.grade_pct == 5.0
    assert s.plant_overrides == {"tau_x_s": 0.02}
    assert s.tcu_overrides == {"i_g": [3.0, 2.2, 1.5, 1.1, 0.9]}


def test_integer_numbers_are_accepted_for_float_fields(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL.replace("duration_s = 3.0", "duration_s = 3").replace("pedal = 0.3", "pedal = 1")))
    assert s.duration_s == 3.0 and s.events[0].pedal == 1.0


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("duration_s = 3.0", "duration_s = 0.001", "my.toml: duration_s = 0.001 s is out of range [0.01, 600]"),
        ("duration_s = 3.0", "duration_s = 601", "my.toml: duration_s = 601 s is out of range [0.01, 600]"),
        ("duration_s = 3.0", 'duration_s = "3"', "my.toml: duration_s must be a number, got a string '3'"),
        ("duration_s = 3.0", "duration_s = 3.0005", "my.toml: duration_s = 3.0005 s is not a multiple of the 1 ms tick"),
        ("duration_s = 3.0", "duration_s = nan", "my.toml: duration_s = nan s is out of range [0.01, 600]"),
        ("duration_s = 3.0\n", "", "my.toml: missing duration_s (a number, 0.01..600 s)"),
        ("gear = 2", "gear = 6", "my.toml: initial.gear = 6 is not a gear of this car (allowed 0..5"),
        ("gear = 2", "gear = -1", "my.toml: initial.gear = -1 is not a gear of this car"),
        ("gear = 2", "gear = 2.0", "my.toml: initial.gear must be an integer, got a number 2.0"),
        ("gear = 2", "gear = true", "my.toml: initial.gear must be an integer, got a boolean True"),
        ("w_e = 300.0", "w_e = 701.0", "my.toml: initial.w_e = 701 rad/s is out of range [0, 700]"),
        ("w_e = 300.0", "w_e = -1.0", "my.toml: initial.w_e = -1 rad/s is out of range [0, 700]"),
        ('wear = "b"', 'wear = "d"', "my.toml: clutch.wear = 'd': expected one of 'a' (new), 'b' (medium wear), 'c' (high wear)"),
        ('wear = "b"\n', "", "my.toml: missing clutch.wear (a string)"),
        ("kiss_point_estimate_mm = 3.2", "kiss_point_estimate_mm = 8.5", "my.toml: clutch.kiss_point_estimate_mm = 8.5 mm is out of range [0.5, 8]"),
        ("kiss_point_estimate_mm = 3.2", "kiss_point_estimate_mm = 0.4", "my.toml: clutch.kiss_point_estimate_mm = 0.4 mm is out of range [0.5, 8]"),
        ("pedal = 0.3", "pedal = 1.2", "my.toml: events[0].pedal = 1.2 is out of range [0, 1]"),
        ("pedal = 0.3", "pedal = -0.1", "my.toml: events[0].pedal = -0.1 is out of range [0, 1]"),
        ("shift_to = 3", "shift_to = 7", "my.toml: events[1].shift_to = 7 is not a gear of this car (allowed 0..5"),
        ("t = 0.5", "t = 3.5", "my.toml: events[1].t = 3.5 s is beyond duration_s = 3 s"),
        ("t = 0.5", "t = 0.0005", "my.toml: events[1].t = 0.0005 s is not a multiple of the 1 ms tick"),
        ("shift_to = 3", "", "my.toml: events[1] at t = 0.5 s has neither pedal nor shift_to"),
        ("shift_to = 3", "shift = 3", "my.toml: unknown key 'events[1].shift' (allowed: t, pedal, shift_to)"),
        ("gear = 2", "gear = 2\nspeed = 3", "my.toml: unknown key 'initial.speed' (allowed: gear, w_e)"),
        ('name = "my-shift"', 'name = "my-shift"\nlength = 3', "my.toml: unknown key 'length' (allowed: name, description"),
        ('name = "my-shift"', 'name = ""', "my.toml: name = '' must be 1..64 printable characters"),
        ('name = "my-shift"\n', "", "my.toml: missing name (a string)"),
        ("[initial]\ngear = 2\nw_e = 300.0\n", "", "my.toml: missing table [initial]"),
        ("w_e = 300.0", "w_e = 300.0\n[road]\ngrade_pct = 31", "my.toml: road.grade_pct = 31 % is out of range [-30, 30]"),
        ("w_e = 300.0", "w_e = 300.0\n[plant]\ngrade_pct = 3", "my.toml: plant.grade_pct: set the grade in [road] grade_pct"),
        ("w_e = 300.0", "w_e = 300.0\n[tcu]\nx_kiss_init_mm = 4.0", "my.toml: tcu.x_kiss_init_mm: set the TCU's initial belief in [clutch] kiss_point_estimate_mm"),
        ("w_e = 300.0", 'w_e = 300.0\n[plant]\ntau_x_s = "fast"', "my.toml: plant.tau_x_s must be a number or an array of numbers, got a string 'fast'"),
        ('name = "my-shift"', 'name = "my-shift"\nroad = 3', "my.toml: road must be a table, got an integer"),
        ("w_e = 300.0", "w_e = 300.0 +", "my.toml: TOML syntax error:"),
    ],
)
def test_bad_field_is_one_line_naming_file_and_field(tmp_path, old, new, expected):
    assert old in MINIMAL
    msg = error_of(write(tmp_path, MINIMAL.replace(old, new, 1)))
    assert msg.startswith(expected), msg


def test_events_out_of_time_order_name_both_events(tmp_path):
    text = MINIMAL + "[[events]]\nt = 0.4\npedal = 0.5\n"
    msg = error_of(write(tmp_path, text))
    assert msg == "my.toml: events[2].t = 0.4 s is before events[1].t = 0.5 s (events must be in time order)"


def test_two_events_setting_the_same_input_at_the_same_time_are_refused(tmp_path):
    text = MINIMAL + "[[events]]\nt = 0.5\nshift_to = 4\n"
    assert error_of(write(tmp_path, text)) == "my.toml: events[2] at t = 0.5 s sets the same input as events[1] at the same time"


def test_pedal_and_shift_at_the_same_time_in_two_events_are_fine(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL + "[[events]]\nt = 0.5\npedal = 0.6\n"))
    assert s.events[-1] == Event(0.5, 0.6, None)


def test_more_events_than_the_driver_block_holds_are_refused(tmp_path):
    from plant.driver import MAX_EVENTS

    many = "".join(f"[[events]]\nt = {0.6 + 0.001 * i:.3f}\npedal = 0.5\n" for i in range(MAX_EVENTS - 1))
    msg = error_of(write(tmp_path, MINIMAL + many))
    assert msg == f"my.toml: events: {MAX_EVENTS + 1} events, at most {MAX_EVENTS}"
    s = load_scenario(write(tmp_path, MINIMAL + many[: many.rindex("[[events]]")]))
    assert len(s.events) == MAX_EVENTS


def test_kiss_estimate_range_is_the_tcus():
    from controller.params import TCU
    from hil.sim.scenario import KISS_RANGE_MM

    p = TCU.by_name["x_kiss_init_mm"]
    assert KISS_RANGE_MM == (p.lo, p.hi)


def test_plant_overrides_are_checked_against_the_plant_table(tmp_path):
    pytest.importorskip("plant.params")
    text = MINIMAL + "[plant]\ntau_x_s = 5.0\n"
    msg = error_of(write(tmp_path, text))
    assert msg.startswith("my.toml: plant.tau_x_s = 5.0 s is out of range"), msg
    msg = error_of(write(tmp_path, MINIMAL + "[plant]\nno_such = 1.0\n"))
    assert msg.startswith("my.toml: plant: unknown parameter 'no_such'"), msg


def test_missing_file_and_unknown_name(tmp_path):
    missing = tmp_path / "nope.toml"
    assert error_of(missing) == f"{missing}: no such file"
    msg = error_of("upshift")
    assert msg.startswith("upshift: no such file, and not a built-in scenario (downshift-5-4, fault-crc-burst,")


def test_directory_and_non_utf8_file_are_refused(tmp_path):
    assert error_of(tmp_path) == f"{tmp_path}: not a file"
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"name = \"\xff\"\n")
    assert error_of(bad) == f"{bad}: not UTF-8 text"


def test_scenario_is_frozen(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL))
    with pytest.raises(AttributeError):
        s.duration_s = 5.0


@pytest.mark.parametrize("table", ["plant", "tcu"])
def test_the_tick_is_not_a_parameter(tmp_path, table):
    msg = error_of(write(tmp_path, MINIMAL + f"[{table}]\ndt_s = 0.005\n"))
    assert msg == f"my.toml: {table}.dt_s: the tick is fixed at 1 ms for the whole rig (blocks.codes.TICK_S), not a parameter"


def test_cross_checks_of_the_blocks_run_when_the_file_is_checked(tmp_path):
    # found by `amt-hil check`, before any run: the plant's curve geometry and RK4 stability
    msg = error_of(write(tmp_path, MINIMAL + "[plant]\nx_kiss_mm = 8.0\nx_toe_mm = 1.5\n"))
    assert msg.startswith("my.toml: plant.x_kiss_mm + x_toe_mm = 9.5 mm must be below x_full_mm = 9 mm"), msg
    msg = error_of(write(tmp_path, MINIMAL + "[plant]\nn_substeps = 1\n"))
    assert "n_substeps = 1 with the 0.001 s tick: RK4 substeps" in msg and "n_substeps >= " in msg, msg


def test_a_park_depth_above_the_bias_fits_threshold_is_refused(tmp_path):
    # parked shallower than x_bias_open_mm, the open clutch never learns the engine's bias
    msg = error_of(write(tmp_path, MINIMAL + "[tcu]\nx_open_depth_mm = 1.0\n"))
    assert msg.startswith("my.toml: tcu.x_open_depth_mm = 1 mm must be at least x_bias_open_mm = 1.8 mm"), msg
    load_scenario(write(tmp_path, MINIMAL + "[tcu]\nx_open_depth_mm = 1.0\nx_bias_open_mm = 0.9\n"))


# -- the clutch actuator ([actuator] model) --------------------------------------------------------

def test_the_actuator_is_first_order_unless_the_file_chooses_the_electrohydraulic_model(tmp_path):
    assert load_scenario(write(tmp_path, MINIMAL)).actuator_model == "first-order"
    for model in ("first-order", "electrohydraulic"):
        s = load_scenario(write(tmp_path, MINIMAL + f'[actuator]\nmodel = "{model}"\n'))
        assert s.actuator_model == model
    assert load_scenario(write(tmp_path, MINIMAL + "[actuator]\n")).actuator_model == "first-order"


@pytest.mark.parametrize("extra, expected", [
    ('[actuator]\nmodel = "hydraulic"\n',
     "my.toml: actuator.model = 'hydraulic': expected one of 'first-order' (the paper's first-order equivalent"),
    ("[actuator]\nmodel = 1\n", "my.toml: actuator.model must be a string, got an integer 1"),
    ('[actuator]\nmodel = "electrohydraulic"\ntau = 0.01\n', "my.toml: unknown key 'actuator.tau' (allowed: model)"),
    ("[plant]\nactuator_model = 1\n", "my.toml: plant.actuator_model: choose the clutch actuator in [actuator] model, not in [plant]"),
    # the EH model's own checks run when the file is checked, naming the file
    ('[actuator]\nmodel = "electrohydraulic"\n[plant]\ntau_x_s = 0.002\n',
     "my.toml: plant.actuator electrohydraulic: its position loop is unstable"),
    ('[actuator]\nmodel = "electrohydraulic"\n[plant]\neh_V_min_m3 = 2e-6\n', "my.toml: plant.n_substeps = 10 with the 0.001 s tick"),
])
def test_a_bad_actuator_table_is_one_line_naming_file_and_key(tmp_path, extra, expected):
    msg = error_of(write(tmp_path, MINIMAL + extra))
    assert msg.startswith(expected), msg


def test_actuator_as_a_value_instead_of_a_table_is_refused(tmp_path):
    msg = error_of(write(tmp_path, MINIMAL.replace('name = "my-shift"', 'name = "my-shift"\nactuator = "electrohydraulic"')))
    assert msg == "my.toml: actuator must be a table, got a string"


def test_the_resolved_scenario_carries_the_actuator_and_reruns_the_same_run(tmp_path):
    from hil.sim.cosim import simulate
    from hil.sim.resolved import resolved_scenario_toml
    from hil.sim.rig import build_rig

    short = MINIMAL.replace("duration_s = 3.0", "duration_s = 1.0")
    s = load_scenario(write(tmp_path, short + '[actuator]\nmodel = "electrohydraulic"\n[plant]\nteeth_e = 60\ngap_teeth_e = 2\n'))
    rig = build_rig(s)
    assert rig.plant.plant_p["actuator_model"] == 1
    text = resolved_scenario_toml(s, rig.plant.plant_p, rig.tcu.tcu_p)
    assert '[actuator]\nmodel = "electrohydraulic"' in text and "actuator_model" not in text
    again = load_scenario(write(tmp_path, text, "resolved.toml"))
    assert again.actuator_model == "electrohydraulic"
    rig2 = build_rig(again)
    for name in rig.plant.plant_p.dtype.names:
        assert np.array_equal(np.asarray(rig.plant.plant_p[name]), np.asarray(rig2.plant.plant_p[name])), name
    a, b = simulate(s).signals, simulate(again).signals
    assert a.tobytes() == b.tobytes()
    # and the same file with the first-order model is a different run
    fo = load_scenario(write(tmp_path, text.replace('model = "electrohydraulic"', 'model = "first-order"'), "fo.toml"))
    assert fo.actuator_model == "first-order"
    assert not np.array_equal(simulate(fo).signals["x_c"], a["x_c"])
