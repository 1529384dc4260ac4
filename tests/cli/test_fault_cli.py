"""`amt-hil run` with [[faults]] (the report table, metrics.json `faults`, the resolved scenario
that reruns the same faults) and `amt-hil sweep` on a fault campaign (coverage matrix)."""
import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: fault runs and a fault campaign's sweeps

AMT = [sys.executable, "-m", "hil.cli"]


def run(*args, timeout=300):
    return subprocess.run(AMT + list(args), capture_output=True, text=True, timeout=timeout, check=False)


def test_run_prints_the_faults_table_and_the_resolved_scenario_reruns_the_same_faults(tmp_path):
    out, again = tmp_path / "o", tmp_path / "again"
    r = run("run", "fault-crc-burst", "--out", str(out), "--no-trace")
    assert r.returncode == 0, r.stderr
    row = [line for line in r.stdout.splitlines() if line.startswith("0  ")]
    assert len(row) == 1 and "PLANT_Speeds,PLANT_Actuation" in row[0] and "40/40" in row[0] and "detected_safe" in row[0]
    assert "false alarms (outside every fault's window): 0" in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    (e,) = m["faults"]
    assert (e["target"], e["kind"], e["injected"], e["detected"], e["outcome"]) == (
        "PLANT_Speeds,PLANT_Actuation", "crc", 40, True, "detected_safe")
    assert e["t_detect_s"] <= e["bound_s"] and m["false_alarms"]["count"] == 0
    assert "[[faults]]" in (out / "scenario.toml").read_text()
    r = run("run", str(out / "scenario.toml"), "--out", str(again), "--no-trace")
    assert r.returncode == 0, r.stderr
    assert json.loads((again / "metrics.json").read_text())["faults"] == m["faults"]


def test_a_run_without_faults_prints_no_table_and_reports_no_false_alarm(tmp_path):
    r = run("run", "upshift-2-3", "--out", str(tmp_path / "o"), "--no-trace")
    assert r.returncode == 0, r.stderr
    assert "false alarms" not in r.stdout
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["faults"] == [] and m["false_alarms"] == {"count": 0, "first": []}


def test_a_bad_fault_is_one_line_before_anything_runs(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nduration_s = 1.0\n[initial]\ngear = 2\nw_e = 300.0\n[clutch]\nwear = "b"\n'
                   '[[faults]]\ntarget = "w_c"\nkind = "crc"\nt_start = 0.5\n')
    for cmd in (["check", str(bad)], ["run", str(bad), "--out", str(tmp_path / "o")]):
        r = run(*cmd)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert lines[0] == (f"amt-hil: error: {bad}: faults[0].kind = 'crc' does not apply to a sensor target (w_c); "
                            "a sensor takes: stuck, offset, gain, noise, dropout, intermittent")
    assert not (tmp_path / "o").exists()


CAMPAIGN = """
name = "tiny-faults"
description = "two kinds on the speeds, two seeds"
base = ["upshift-2-3"]
seeds = [1, 2]
[window]
t_start = 0.7
t_end = 0.72
[[groups]]
kinds = ["crc", "bitflip", "dropout"]
targets = ["PLANT_Speeds"]
params = { bits = 2 }
"""


@pytest.mark.parametrize("tcu", ["float64", "fixed"])
def test_sweep_of_a_fault_campaign_writes_the_coverage_matrix(tmp_path, tcu):
    """The same coverage whichever TCU runs (the fixed-point one detects the same faults,
    and never saturates)."""
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "sweep"
    r = run("sweep", str(path), "--out", str(out), "--jobs", "1", "--tcu", tcu)
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [x["tcu_overflows"] for x in rows] == ([None] * 3 if tcu == "float64" else [0] * 3)
    # crc is deterministic (one run), bitflip draws its bits (one run per seed); dropout is no frame kind
    assert [(x["kind"], x["seed"]) for x in rows] == [("crc", 1), ("bitflip", 1), ("bitflip", 2)]
    assert all(x["detected"] and x["injected"] == 20 and x["first_detector"] == "PLANT_Speeds.crc" for x in rows)
    s = json.loads((out / "summary.json").read_text())
    assert s["tcu_variant"] == tcu
    assert s["kinds"]["bitflip"]["runs"] == 2 and s["kinds"]["bitflip"]["detected"] == 2
    cell = s["matrix"]["crc"]["PLANT_Speeds.crc"]
    assert cell["n"] == 1 and cell["min"] == cell["max"] == 0.0
    assert s["hazard_runs"] == 0 and s["false_alarm_runs"] == 0
    assert "PLANT_Speeds.crc" in r.stdout and "ran 3 fault variants" in r.stdout
    assert [x["phase"] for x in rows] == ["synchronization"] * 3
    assert s["by_phase"]["bitflip"]["synchronization"]["runs"] == 2


STUCK = """
name = "stuck-clutch-speed"
base = ["upshift-2-3"]
[window]
t_start = 0.7
[[groups]]
kinds = ["stuck"]
targets = ["w_c"]
windows = [{ t_start = 0.6, t_end = 1.1 }, { t_start = 0.72, t_end = 1.2 }, { t_start = 0.9, t_end = 1.4 },
           { t_start = 1.2, t_end = 1.7 }]
"""


def test_a_stuck_clutch_speed_sensor_is_detected_in_every_phase_it_sticks_in(tmp_path):
    """Issue 27: a stuck clutch-speed reading, found (by tcu.frozen_w_c) where the shaft moves:
    the torque fade (gear still in; it becomes visible as the synchronizer pulls the shaft),
    the synchronization, the slipping-closing (the car accelerating in the new
    gear) and engaged after the shift; the summary has the time by kind and phase."""
    path = tmp_path / "stuck.toml"
    path.write_text(STUCK)
    r = run("sweep", str(path), "--out", str(tmp_path / "o"), "--jobs", "1")
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(tmp_path / "o" / "results.parquet").to_pylist()
    assert [x["phase"] for x in rows] == ["slipping_opening", "synchronization", "slipping_closing", "engaged"]
    # late in the synchronization the cone's torque is coming down and the gear goes in first:
    # the ratio check's 50 ticks, against the new gear, are as quick there
    assert [x["first_detector"] for x in rows] == ["tcu.frozen_w_c", "tcu.ratio", "tcu.frozen_w_c", "tcu.frozen_w_c"]
    # in the fade the shaft moves by the halfshaft unwinding, not with the wheels, until the
    # synchronizer pulls it: seen 129 ms after the fault, about 80 ms after the shaft moved
    # (docs/notes/stuck-clutch-speed.md); in the other phases within 100 ms of the fault
    t = [x["t_detect_s"] for x in rows]
    assert t[0] <= 0.15 and all(v <= 0.1 for v in t[1:]), t
    assert all(x["false_alarms"] == 0 and not x["hazards"] for x in rows)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert set(s["by_phase"]["stuck"]) == {"slipping_opening", "synchronization", "slipping_closing", "engaged"}
    assert "phase at the start" in r.stdout


def test_a_fixed_point_fault_campaign_refuses_a_calibration_its_formats_cannot_hold_before_running(tmp_path):
    (tmp_path / "stiff.toml").write_text('name = "stiff"\nduration_s = 1.0\n[initial]\ngear = 2\nw_e = 300.0\n'
                                         '[clutch]\nwear = "b"\n[[events]]\nt = 0.0\npedal = 0.4\n'
                                         '[tcu]\nb3_1_s = 450.0\n')
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.replace('base = ["upshift-2-3"]', f'base = ["{tmp_path / "stiff.toml"}"]'))
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep").write_text("x")
    r = run("sweep", str(path), "--out", str(tmp_path / "o"), "--tcu", "fixed", "--force")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "tcu.kp3 = 90: the fixed-point TCU's derived parameter holds |x| < 2^5" in lines[0], r.stderr
    assert (tmp_path / "o" / "keep").exists()  # --force replaced nothing


def test_bad_fault_campaigns_are_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    for old, new, reason in ((' = ["crc", "bitflip", "dropout"]', ' = ["crc", "smash"]', "groups[0].kinds: 'smash' is not a fault kind"),
                             ("seeds = [1, 2]", "seeds = [-1]", "seeds must be an array of integers 0..4294967295"),
                             ("params = { bits = 2 }", "params = { bits = 20 }", "faults[0].bits = 20 is out of range [1, 8]")):
        path.write_text(CAMPAIGN.replace(old, new))
        r = run("sweep", str(path), "--out", str(tmp_path / "o"))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and reason in lines[0], r.stderr
    path.write_text(CAMPAIGN)
    r = run("sweep", str(path), "--out", str(tmp_path / "o"), "--engine", "dask")
    assert r.returncode == 2 and "a fault campaign runs HIL runs on this machine's cores" in r.stderr
