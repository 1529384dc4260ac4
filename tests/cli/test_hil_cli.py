"""`amt-hil run`: bad input is one line on stderr, exit status 2, no hang, no output folder;
a good run over the virtual bus writes the run's files and a trace in the asked format."""
import json
import subprocess
import sys

import can
import pytest

from tests.helpers import shift_scenario_toml

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: HIL runs through the command line, a new interpreter each

AMT = [sys.executable, "-m", "hil.cli"]


def run(*args, timeout=120):
    return subprocess.run(AMT + list(args), capture_output=True, text=True, timeout=timeout)


def _broken_dbc(tmp_path):
    from hil.can.dbc import DEFAULT_DBC

    path = tmp_path / "no_command.dbc"  # the command frame renamed: the TCU has nothing to send
    path.write_text(DEFAULT_DBC.read_text().replace("TCU_Command", "TCU_Cmd"))
    return path


@pytest.mark.parametrize("args, reason", [
    (["--bus", "ethercat:eth0"], "unknown bus 'ethercat'"),
    (["--bus", "socketcan"], "missing channel"),
    (["--bus", "socketcan:vcan9"], "no network interface 'vcan9'"),
    (["--bus", "udp_multicast:10.0.0.1"], "not a multicast address"),
    (["--bus", "udp_multicast:239.74.163.2"], "refusing"),  # the host's namespace has real interfaces
    (["--mode", "fast"], "invalid choice: 'fast'"),
    (["--trace", "x.db"], "unknown trace format '.db'"),
    (["--trace", "/no/such/folder/t.asc"], "does not exist"),
])
def test_bad_run_options_fail_with_one_line_and_no_output(tmp_path, args, reason):
    out = tmp_path / "out"
    r = run("run", "upshift-2-3", "--out", str(out), *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("amt-hil: error: ") and reason in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_a_dbc_without_a_needed_message_is_refused(tmp_path):
    out = tmp_path / "out"
    r = run("run", "upshift-2-3", "--out", str(out), "--dbc", str(_broken_dbc(tmp_path)))
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line and "no_command.dbc" in line and "TCU_Command" in line
    assert not out.exists()


def test_a_bad_scenario_is_refused_before_any_bus_is_opened(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_s = 1.0\n[initial]\ngear = 9\nw_e = 300.0\n[clutch]\nwear = "b"\n')
    r = run("run", str(bad), "--out", str(tmp_path / "out"), "--bus", "socketcan:vcan9")
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and "gear" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_virtual_lockstep_run_writes_outputs_and_a_candump_log(tmp_path):
    out = tmp_path / "out"
    trace = out / "can" / "t.log"  # inside the run folder, which does not exist yet
    r = run("run", "downshift-5-4", "--bus", "virtual", "--out", str(out), "--trace", str(trace), timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["can", "metrics.json", "plot.png", "scenario.toml", "signals.csv"]
    m = json.loads((out / "metrics.json").read_text())
    assert m["hil"]["bus"] == "virtual" and m["hil"]["mode"] == "lockstep"
    assert m["all_shifts_completed"] is True
    first = trace.read_text().splitlines()[0]
    assert first.startswith("(0.000000) ") and "0A0#" in first  # candump -L format, lock-step time
    assert len(list(can.LogReader(str(trace)))) == m["hil"]["trace_frames"]
    assert m["hil"]["trace_frames_missing"] == 0 and "warning" not in r.stderr


def _shift_numbers(metrics):
    keys = ("from_gear", "to_gear", "outcome", "t_request", "t_lockup", "duration_s", "energy_J",
            "slip_accel_lockup_rad_s2", "jerk_peak_m_s3", "w_e_min_rad_s")
    return [{k: s[k] for k in keys} for s in metrics["shifts"]]


def _custom(tmp_path):
    # overrides of every kind a user writes: plant, tcu, the kiss belief, the grade
    path = tmp_path / "my.toml"
    path.write_text(shift_scenario_toml("my-shift", 1.5, w_e_rad_s=320.0, wear="c", pedal=0.45, shift_at_s=0.3,
                                        clutch="kiss_point_estimate_mm = 4.1\n",
                                        tables="[road]\ngrade_pct = 4.0\n[plant]\ntau_x_s = 0.02\nT_e_est_offset_nm = 2.0\n"
                                               "[tcu]\nb3_1_s = 50.0\n"))
    return path


def test_a_run_folder_holds_the_trace_and_the_resolved_scenario_that_reruns_it(tmp_path):
    first, again, sim = tmp_path / "first", tmp_path / "again", tmp_path / "sim"
    r = run("run", str(_custom(tmp_path)), "--out", str(first), timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in first.iterdir()) == ["metrics.json", "plot.png", "scenario.toml", "signals.csv", "trace.blf"]
    m = json.loads((first / "metrics.json").read_text())
    assert len(list(can.LogReader(str(first / "trace.blf")))) == m["hil"]["trace_frames"] > 0

    # everything needed to reproduce it: every parameter as resolved, the rig, the code
    params = m["parameters"]
    from controller.params import TCU
    from plant.params import PLANT
    assert set(params["plant"]) == {p.name for p in PLANT.params}
    assert set(params["tcu"]) == {p.name for p in TCU.params}
    assert params["plant"]["tau_x_s"] == 0.02 and params["plant"]["grade_pct"] == 4.0
    assert params["plant"]["x_kiss_mm"] == 4.4  # wear c's curve
    assert params["tcu"]["b3_1_s"] == 50.0 and params["tcu"]["x_kiss_init_mm"] == 4.1
    assert m["rig"]["command"] == "run" and m["rig"]["bus"] == "virtual" and m["rig"]["mode"] == "lockstep"
    assert len(m["rig"]["dbc_sha256"]) == 64 and m["code"]["version"] and len(m["code"]["sources_sha256"]) == 64

    # scenario.toml reruns the run to the same metrics, over the bus and in-process
    r = run("run", str(first / "scenario.toml"), "--out", str(again), timeout=300)
    assert r.returncode == 0, r.stderr
    m2 = json.loads((again / "metrics.json").read_text())
    assert _shift_numbers(m2) == _shift_numbers(m) and m2["parameters"] == m["parameters"]
    assert (again / "signals.csv").read_text() == (first / "signals.csv").read_text()
    r = run("sim", str(first / "scenario.toml"), "--out", str(sim), timeout=300)
    assert r.returncode == 0, r.stderr
    ms = json.loads((sim / "metrics.json").read_text())
    assert ms["parameters"] == m["parameters"] and ms["rig"] == {"command": "sim"}
    r = run("sim", str(sim / "scenario.toml"), "--out", str(tmp_path / "sim2"), timeout=300)
    assert _shift_numbers(json.loads((tmp_path / "sim2" / "metrics.json").read_text())) == _shift_numbers(ms)


def test_no_trace_writes_none(tmp_path):
    r = run("run", "downshift-5-4", "--out", str(tmp_path / "o"), "--no-trace", timeout=300)
    assert r.returncode == 0, r.stderr
    assert not list((tmp_path / "o").glob("*.blf"))
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["hil"]["trace_frames"] > 0  # recorded, not written
