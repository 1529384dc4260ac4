"""`amt-hil replay`: a lock-step trace replays into the TCU with zero mismatches in every trace
format, a changed calibration diverges where the shift starts, the tolerance is one LSB for
scaled signals and exact for codes, and bad input is one line with exit status 2."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import can
import pytest

from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.cli.main import main
from hil.runs.replay import REPORT, compare_frames

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: HIL runs and their replays

PLANT_FRAMES = {"PLANT_Speeds": 2500, "PLANT_Actuation": 2500, "DRIVER": 250}  # upshift-2-3: 2.5 s of 1 ms ticks


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """`amt-hil run upshift-2-3` over the virtual bus, lock-step, once per trace format:
    DIR/trace.blf by default, DIR/trace.log and DIR/trace.asc with --trace (scenario.toml
    beside each)."""
    base = tmp_path_factory.mktemp("runs")
    traces = {}
    for fmt in ("blf", "log", "asc"):
        d = base / fmt
        extra = [] if fmt == "blf" else ["--trace", str(d / f"trace.{fmt}")]
        assert main(["run", "upshift-2-3", "--out", str(d), *extra]) == 0
        traces[fmt] = d / f"trace.{fmt}"
    return traces


def replay(capsys, *args) -> tuple[int, dict | None, str]:
    """`amt-hil replay ARGS` in this process: (exit status, replay.json or None, stdout + stderr)."""
    rc = main(["replay", *map(str, args)])
    cap = capsys.readouterr()
    path = args[args.index("--out") + 1] / REPORT
    return rc, (json.loads(path.read_text()) if path.is_file() else None), cap.out + cap.err


def tcu_commands(trace):
    frame_id = load_dbc(DEFAULT_DBC).messages["TCU_Command"].frame_id
    return [m for m in can.LogReader(str(trace)) if m.arbitration_id == frame_id]


@pytest.mark.parametrize("fmt", ["blf", "log", "asc"])
def test_a_lockstep_trace_replays_with_zero_mismatches(runs, tmp_path, capsys, fmt):
    rc, rep, err = replay(capsys, runs[fmt], "--out", tmp_path / "rep")
    assert rc == 0, err
    assert rep["mismatches"] == 0 and rep["first_divergence"] is None
    assert rep["scenario"]["used"] == "scenario.toml beside the trace" and rep["scenario"]["initial_gear"] == 2
    assert rep["fed_to_tcu"] == PLANT_FRAMES
    assert rep["tcu_steps"] == 2500 and rep["tcu_steps_with_invalid_inputs"] == 0
    cmd, status = rep["compared"]["TCU_Command"], rep["compared"]["TCU_Status"]
    # every frame paired, and byte for byte the same, counter and CRC included
    assert (cmd["in_trace"], cmd["in_replay"], cmd["compared"], cmd["identical_bytes"]) == (2500, 2500, 2500, 2500)
    assert (status["in_trace"], status["compared"], status["identical_bytes"]) == (250, 250, 250)
    assert all(n == 0 for per in rep["mismatches_per_signal"].values() for n in per.values())
    assert set(rep["mismatches_per_signal"]["TCU_Command"]) == {"GearCmd", "EngineTorqueReq", "BearingPositionReq",
                                                                "SyncTorqueReq", "Phase"}
    assert rep["unknown_frames"] == {"count": 0, "ids": {}} and rep["tcu_frames_before_start"] == 0
    assert rep["tolerances"]["TCU_Command"]["EngineTorqueReq"] == 0.01 and rep["tolerances"]["TCU_Command"]["Phase"] == 0
    assert rep["tcu_node"]["PLANT_Speeds"]["crc_errors"] == 0 and rep["tcu_node"]["TCU_Command"]["sent"] == 2500


def test_the_command_line_exits_0_and_says_so(runs, tmp_path):
    out = tmp_path / "rep"
    r = subprocess.run([sys.executable, "-m", "hil.cli", "replay", str(runs["blf"]), "--out", str(out)],
                       check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "TCU_Command 2500 compared, TCU_Status 250 compared; 0 mismatches" in r.stdout
    assert json.loads((out / REPORT).read_text())["mismatches"] == 0
    assert sorted(p.name for p in out.iterdir()) == [REPORT]


def test_a_bare_trace_replays_with_the_defaults_and_the_trace_s_first_gear(runs, tmp_path, capsys):
    bare = tmp_path / "elsewhere" / "drive.log"  # no scenario.toml beside it
    bare.parent.mkdir()
    shutil.copy(runs["log"], bare)
    rc, rep, err = replay(capsys, bare, "--out", tmp_path / "rep")
    assert rc == 0, err
    assert rep["scenario"]["used"] == "defaults" and rep["scenario"]["initial_gear"] == 2
    assert rep["scenario"]["initial_gear_from"].startswith("GearEngaged of the first PLANT_Actuation frame (t = 0.000")
    assert rep["mismatches"] == 0  # upshift-2-3 runs the TCU's defaults


def test_a_changed_calibration_diverges_where_the_shift_starts(runs, tmp_path, capsys):
    run_dir = runs["blf"].parent
    text = (run_dir / "scenario.toml").read_text()
    assert "\nj_max_m_s3 = 16.5\n" in text
    changed = tmp_path / "j-12.toml"
    changed.write_text(text.replace("\nj_max_m_s3 = 16.5\n", "\nj_max_m_s3 = 12.0\n"))  # a gentler torque fade
    rc, rep, text = replay(capsys, runs["blf"], "--out", tmp_path / "rep", "--scenario", changed)
    assert rc == 1, text
    assert rep["scenario"]["used"] == "--scenario"
    per = rep["mismatches_per_signal"]
    assert rep["mismatches"] == sum(n for p in per.values() for n in p.values()) > 0
    assert per["TCU_Command"]["EngineTorqueReq"] > 100  # the fade shapes the engine torque from the request on
    # the gear is commanded out once the (slower) fade is done: later than the torque diverges
    gear_first = rep["first_divergence_per_signal"]["TCU_Command"]["GearCmd"]
    assert gear_first["t_s"] > rep["first_divergence"]["t_s"] + 0.05

    first = rep["first_divergence"]
    shift = json.loads((run_dir / "metrics.json").read_text())["shifts"][0]
    assert first["kind"] == "value" and first["message"] == "TCU_Command" and first["signal"] == "EngineTorqueReq"
    assert shift["t_request"] <= first["t_s"] < shift["t_lockup"]  # not before the shift, found before lock-up
    assert abs(first["got"] - first["expected"]) > 0.01  # more than the one-LSB tolerance
    # `expected` is the trace's frame, `frame` its index among the trace's TCU_Command frames
    msg = tcu_commands(runs["blf"])[first["frame"]]
    codec = load_dbc(DEFAULT_DBC).codec("TCU_Command")
    assert codec.decode_dict(msg.data)["EngineTorqueReq"] == pytest.approx(first["expected"], abs=1e-9)
    assert msg.timestamp == pytest.approx(first["t_s"], abs=1e-6)
    assert rep["first_divergence_per_signal"]["TCU_Command"]["EngineTorqueReq"] == first
    assert f"{rep['mismatches']} mismatches; first at t = {first['t_s']:.6f} s: TCU_Command.EngineTorqueReq " \
           f"expected {first['expected']}, got {first['got']}" in text


def test_unknown_frames_are_counted_and_a_missing_reply_is_a_divergence(runs, tmp_path, capsys):
    lines = runs["log"].read_text().splitlines()
    last_cmd = max(i for i, line in enumerate(lines) if " 0B0#" in line)
    t_last = float(lines[last_cmd].split(")")[0][1:])
    edited = lines[:1] + ["(0.000500) vcan0 7FE#AA"] + lines[1:last_cmd] + lines[last_cmd + 1:]
    d = tmp_path / "edited"
    d.mkdir()
    (d / "trace.log").write_text("\n".join(edited) + "\n")
    shutil.copy(runs["log"].parent / "scenario.toml", d)
    rc, rep, err = replay(capsys, d / "trace.log", "--out", tmp_path / "rep")
    assert rc == 1, err
    assert rep["unknown_frames"] == {"count": 1, "ids": {"0x7FE": 1}}
    cmd = rep["compared"]["TCU_Command"]
    assert (cmd["in_trace"], cmd["in_replay"], cmd["missing_in_trace"], cmd["missing_in_replay"]) == (2499, 2500, 1, 0)
    assert rep["mismatches"] == 1
    first = rep["first_divergence"]
    assert (first["kind"], first["message"], first["signal"], first["frame"]) == ("missing_in_trace", "TCU_Command", None, 2499)
    assert 2.499 <= first["t_s"] <= t_last  # the replay's frame, stamped with its tick's trigger


def _msg(codec, values):
    return can.Message(arbitration_id=codec.frame_id, is_extended_id=False, data=codec.encode(values), timestamp=0.001)


def test_tolerance_is_one_lsb_for_scaled_signals_and_exact_for_codes():
    matrix = load_dbc(DEFAULT_DBC)
    codec = matrix.codec("TCU_Command")
    base = {"GearCmd": 2, "EngineTorqueReq": 80.0, "BearingPositionReq": 9.0, "SyncTorqueReq": 0.0, "Phase": 0}

    def mismatches(**change):
        got = _msg(codec, {**base, **change})
        return compare_frames(matrix, {"TCU_Command": [_msg(codec, base)]}, {"TCU_Command": [got]}, names=("TCU_Command",))

    assert mismatches(EngineTorqueReq=80.01)["mismatches"] == 0  # one LSB (0.01 N m): rounding
    assert mismatches(BearingPositionReq=8.999)["mismatches"] == 0  # one LSB (0.001 mm)
    two = mismatches(EngineTorqueReq=80.02)
    assert two["mismatches"] == 1 and two["first_divergence"]["expected"] == 80.0 and two["first_divergence"]["got"] == 80.02
    phase = mismatches(Phase=1)  # one step of a code is another phase
    assert phase["mismatches_per_signal"]["TCU_Command"]["Phase"] == 1
    assert phase["first_divergence"]["signal"] == "Phase" and (phase["first_divergence"]["expected"], phase["first_divergence"]["got"]) == (0, 1)


# -- bad input: one line, exit status 2, no output folder --------------------------------------------

def _bad_inputs(runs, tmp):
    only_tcu = tmp / "only-tcu.log"
    only_tcu.write_text("".join(line for line in runs["log"].read_text().splitlines(True) if " 0B0#" in line or " 1B0#" in line))
    empty_log, empty_blf, garbage, txt = tmp / "empty.log", tmp / "empty.blf", tmp / "garbage.log", tmp / "trace.txt"
    empty_log.write_text("")
    empty_blf.write_bytes(b"")
    garbage.write_text("this is not a candump log\n")
    txt.write_text("(0.000000) vcan0 0A0#00\n")
    folder_trace = tmp / "folder.blf"
    folder_trace.mkdir()
    bad_dbc = tmp / "no_command.dbc"
    bad_dbc.write_text(DEFAULT_DBC.read_text().replace("TCU_Command", "TCU_Cmd"))
    bad_scn = tmp / "gear9.toml"
    bad_scn.write_text('name = "x"\nduration_s = 1.0\n[initial]\ngear = 9\nw_e = 300.0\n[clutch]\nwear = "b"\n')
    a_file = tmp / "a-file"
    a_file.write_text("x")
    full = tmp / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    blf = runs["blf"]
    return [
        ([tmp / "none.blf"], ["none.blf", "no such file"]),
        ([txt], ["trace.txt", "unknown trace format '.txt'"]),
        ([folder_trace], ["folder.blf", "not a file"]),
        ([empty_log], ["empty.log", "empty trace"]),
        ([empty_blf], ["empty.blf", "not a readable .blf trace"]),
        ([garbage], ["garbage.log", "not a readable .log trace"]),
        ([only_tcu], ["only-tcu.log", "no PLANT frames"]),
        ([blf, "--dbc", bad_dbc], ["no_command.dbc", "TCU_Command"]),
        ([blf, "--scenario", tmp / "nope.toml"], ["nope.toml", "no such file"]),
        ([blf, "--scenario", bad_scn], ["gear9.toml", "gear"]),
        ([blf, "--scenario", "no-such-builtin"], ["no-such-builtin", "not a built-in scenario"]),
    ], [
        (a_file, ["a-file", "not a folder"]),
        (full, ["full", "not empty"]),
    ]


def test_bad_input_is_one_line_and_exit_2(runs, tmp_path, capsys):
    inputs, outs = _bad_inputs(runs, tmp_path)
    for i, (args, fragments) in enumerate(inputs):
        out = tmp_path / f"out{i}"
        rc = main(["replay", *map(str, args), "--out", str(out)])
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 2, (args, err)
        assert len(lines) == 1 and lines[0].startswith("amt-hil: error: "), err
        assert all(f in lines[0] for f in fragments), (fragments, lines[0])
        assert not out.exists()
    for out, fragments in outs:
        rc = main(["replay", str(runs["blf"]), "--out", str(out)])
        line = capsys.readouterr().err.strip()
        assert rc == 2 and "\n" not in line and all(f in line for f in fragments), line
    assert sorted(p.name for p in (tmp_path / "full").iterdir()) == ["notes.txt"]  # left alone


def test_force_replaces_a_previous_replay_only(runs, tmp_path, capsys):
    out = tmp_path / "rep"
    assert replay(capsys, runs["blf"], "--out", out)[0] == 0
    assert replay(capsys, runs["blf"], "--out", out)[0] == 2  # exists: refused without --force
    rc, rep, _ = replay(capsys, runs["asc"], "--out", out, "--force")
    assert rc == 0 and rep["trace"].endswith("trace.asc")
    run_dir = runs["blf"].parent  # a run folder is not a replay folder: never replaced
    rc, _, err = replay(capsys, runs["blf"], "--out", run_dir, "--force")
    assert rc == 2 and "does not hold a previous replay" in err
    assert (run_dir / "metrics.json").is_file()
