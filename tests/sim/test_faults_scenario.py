"""[[faults]] in scenario files: what loads, what a resolved scenario.toml keeps, and every bad
entry as one line naming file, field and what is allowed."""
from __future__ import annotations

import textwrap

import pytest

from hil.sim.faults import FRAME, NODE, SENSOR, SIGNAL
from hil.sim.resolved import resolved_scenario_toml
from hil.sim.rig import build_rig
from hil.sim.scenario import ScenarioError, load_scenario
from tests.sim.test_scenario import MINIMAL


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def load(tmp_path, faults: str, name="my.toml"):
    (tmp_path / name).write_text(MINIMAL + textwrap.dedent(faults))
    return load_scenario(name)


def error(tmp_path, faults: str) -> str:
    with pytest.raises(ScenarioError) as info:
        load(tmp_path, faults)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("my.toml: ")
    return msg[len("my.toml: "):]


def test_each_target_class_loads_with_its_parameters(tmp_path):
    s = load(tmp_path, """
        [[faults]]
        target = "PLANT_Speeds"
        kind = "drop"
        t_start = 1.0
        t_end = 1.2
        probability = 0.1
        seed = 7
        [[faults]]
        target = ["PLANT_Speeds", "PLANT_Actuation"]
        kind = "delay"
        t_start = 1.5
        delay_ticks = 2
        [[faults]]
        target = "PLANT_Speeds.ClutchSpeed"
        kind = "stuck"
        t_start = 0.5
        [[faults]]
        target = "w_c"
        kind = "intermittent"
        t_start = 0.5
        on_ms = 5
        off_ms = 3
        [[faults]]
        target = "tcu"
        kind = "pause"
        t_start = 0.6
        t_end = 0.7
    """)
    f = s.faults
    assert [x.target_class for x in f] == [FRAME, FRAME, SIGNAL, SENSOR, NODE]
    assert (f[0].probability, f[0].seed, f[0].t_end_s) == (0.1, 7, 1.2)
    assert f[1].target == ("PLANT_Speeds", "PLANT_Actuation") and f[1].params == {"delay_ticks": 2, "jitter_ticks": 0}
    assert f[2].target == ("PLANT_Speeds", "ClutchSpeed") and f[2].params == {"value": None}
    assert f[3].params == {"on_ms": 5, "off_ms": 3}


def test_a_resolved_scenario_keeps_its_faults(tmp_path):
    s = load(tmp_path, """
        [[faults]]
        target = ["PLANT_Speeds", "DRIVER"]
        kind = "repeat"
        t_start = 1.0
        count = 3
        insert = true
        [[faults]]
        target = "TCU_Command.EngineTorqueReq"
        kind = "noise"
        t_start = 1.0
        t_end = 1.5
        sigma = 2.5
        seed = 4
    """)
    rig = build_rig(s)
    (tmp_path / "again.toml").write_text(resolved_scenario_toml(s, rig.plant.plant_p, rig.tcu.tcu_p))
    again = load_scenario("again.toml")
    strip = lambda fs: [(x.target, x.kind, x.t_start_s, x.t_end_s, x.probability, x.seed, x.count, x.params) for x in fs]
    assert strip(again.faults) == strip(s.faults)


@pytest.mark.parametrize("faults, want", [
    ('[[faults]]\nkind = "drop"\nt_start = 1.0', "missing faults[0].target"),
    ('[[faults]]\ntarget = "PLANT_Speed"\nkind = "drop"\nt_start = 1.0',
     "faults[0].target = 'PLANT_Speed' must be a message (PLANT_Speeds, PLANT_Actuation, DRIVER, TCU_Command, TCU_Status)"),
    ('[[faults]]\ntarget = "PLANT_Speeds.Clutch"\nkind = "stuck"\nt_start = 1.0',
     "faults[0].target = 'PLANT_Speeds.Clutch': PLANT_Speeds has no data signal 'Clutch' (allowed: EngineSpeed, ClutchSpeed, WheelSpeed)"),
    ('[[faults]]\ntarget = ["PLANT_Speeds", "X"]\nkind = "drop"\nt_start = 1.0', "faults[0].target: 'X' is not a message"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "explode"\nt_start = 1.0', "faults[0].kind = 'explode': expected one of stop, drop,"),
    ('[[faults]]\ntarget = "w_c"\nkind = "crc"\nt_start = 1.0',
     "faults[0].kind = 'crc' does not apply to a sensor target (w_c); a sensor takes: stuck, offset, gain, noise, dropout, intermittent"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 1.0\nwhen = 2', "unknown key 'faults[0].when' (allowed: target, kind,"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 4.0', "faults[0].t_start = 4 s is out of range [0, 3]"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 1.0\nt_end = 0.5', "faults[0].t_end = 0.5 s must be after t_start = 1 s"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 1.0005', "faults[0].t_start = 1.0005 s is not a multiple of the 1 ms tick"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 1.0\nprobability = 1.5', "faults[0].probability = 1.5 is out of range [0, 1]"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "drop"\nt_start = 1.0\nseed = -1', "faults[0].seed = -1 is out of range [0, 4294967295]"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "stop"\nt_start = 1.0\ncount = 2', "faults[0].count: a stop fault acts on every frame or tick of its window"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "delay"\nt_start = 1.0', "missing faults[0].delay_ticks (integer, 1..1000: ticks each frame is held back)"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "dlc"\nt_start = 1.0\ndlc = 9', "faults[0].dlc = 9 is out of range [0, 8]"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "masquerade"\nt_start = 1.0\nas_message = "PLANT_Speeds"',
     "faults[0].as_message = 'PLANT_Speeds': another message's name"),
    ('[[faults]]\ntarget = "PLANT_Speeds"\nkind = "repeat"\nt_start = 1.0\ninsert = 1', "faults[0].insert must be true or false, got 1"),
    ('[[faults]]\ntarget = "tcu"\nkind = "pause"\nt_start = 1.0', "missing faults[0].t_end (a pause ends"),
    ('[[faults]]\ntarget = "tcu"\nkind = "flood"\nt_start = 1.0\nflood_id = 4096', "faults[0].flood_id = 4096 is out of range [0, 2047]"),
    ('[[faults]]\ntarget = "x_c"\nkind = "gain"\nt_start = 1.0', "missing faults[0].value (number, -100..100: the reading is multiplied by it)"),
])
def test_bad_entries_are_one_line_naming_the_field(tmp_path, faults, want):
    assert want in error(tmp_path, faults)


def test_faults_that_are_not_an_array_of_tables(tmp_path):
    (tmp_path / "my.toml").write_text("faults = 3\n" + MINIMAL)
    with pytest.raises(ScenarioError, match=r"^my.toml: faults must be an array of tables \(\[\[faults\]\]\)$"):
        load_scenario("my.toml")
