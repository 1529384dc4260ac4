"""`amt-hil`: exit codes, one-line errors, and the all-or-nothing output folder."""
from __future__ import annotations

import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import hil.runs.outputs
import hil.runs.plot
from blocks.params import ParamError
from hil.cli import main as cli
from hil.sim import rig as real_rig
from hil.sim.scenario import builtin_names
from hil.sim.signals import read_csv
from tests.runs.test_metrics import upshift_2_3

SCRIPT = Path(sys.executable).parent / "amt-hil"


def amt_hil(*args, cwd=None):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "hil.cli"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, cwd=cwd, timeout=120)


def assert_one_line_error(proc, *fragments):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("amt-hil: error: "), lines[0]
    for f in fragments:
        assert f in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


# -- as a user runs it ---------------------------------------------------------------------------


def test_scenarios_lists_every_builtin_with_duration():
    proc = amt_hil("scenarios")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == builtin_names()
    assert "11.00 s" in lines[builtin_names().index("upshifts")]


@pytest.mark.parametrize(
    "args, fragments",
    [
        ((), ["required: COMMAND"]),
        (("bogus",), ["invalid choice: 'bogus'"]),
        (("sim",), ["required: SCENARIO, --out"]),
        (("sim", "upshifts"), ["required: --out"]),
        (("sim", "upshifts", "--out", "o", "--speed", "2"), ["unrecognized arguments: --speed 2"]),
        (("sim", "no-such", "--out", "o"), ["no-such: no such file, and not a built-in scenario"]),
        (("check", "missing.toml"), ["missing.toml: no such file"]),
        (("run", "upshifts", "--out", "o", "--mode", "fast"), ["argument --mode: invalid choice: 'fast'"]),
    ],
)
def test_bad_command_line_is_one_line_and_status_2(tmp_path, args, fragments):
    assert_one_line_error(amt_hil(*args, cwd=tmp_path), *fragments)
    assert not (tmp_path / "o").exists()


def test_bad_scenario_file_names_file_and_field(tmp_path):
    (tmp_path / "my.toml").write_text(
        'name = "x"\nduration_s = 1.0\n[initial]\ngear = 2\nw_e = 300.0\n[clutch]\nwear = "b"\n'
        "[[events]]\nt = 0.5\npedal = 0.3\n[[events]]\nt = 0.4\nshift_to = 3\n"
    )
    proc = amt_hil("sim", "my.toml", "--out", "o", cwd=tmp_path)
    assert_one_line_error(proc, "my.toml: events[1].t = 0.4 s is before events[0].t = 0.5 s")
    assert not (tmp_path / "o").exists()


def test_out_that_is_a_file_or_a_foreign_folder_is_refused_before_running(tmp_path):
    (tmp_path / "afile").write_text("x")
    assert_one_line_error(amt_hil("sim", "upshift-2-3", "--out", "afile", cwd=tmp_path), "afile: exists and is not a folder")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    assert_one_line_error(amt_hil("sim", "upshift-2-3", "--out", "mine", cwd=tmp_path), "mine: folder exists and is not empty")
    proc = amt_hil("sim", "upshift-2-3", "--out", "mine", "--force", cwd=tmp_path)
    assert_one_line_error(proc, "does not hold a previous run")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


def test_check_accepts_good_files():
    proc = amt_hil("check", "upshifts", "launch")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        "upshifts: ok: 'upshifts', 11 s, 5 event(s), wear b",
        "launch: ok: 'launch', 4 s, 1 event(s), wear b",
    ]


# -- sim's file writing, with the closed loop replaced by known signals ------------------------------


class FakeCosim:
    """Stands in for hil.sim.cosim (and wraps hil.sim.rig.build_rig): the records are the real
    ones, the run returns the synthetic upshift of test_metrics."""

    def __init__(self, fail_build=None, fail_run=None):
        self.fail_build, self.fail_run, self.built = fail_build, fail_run, []

    def install(self, monkeypatch):
        cosim = types.ModuleType("hil.sim.cosim")
        cosim.run_rig = self.run_rig
        rig = types.ModuleType("hil.sim.rig")
        rig.build_rig = self.build_rig
        rig.plant_params_of = real_rig.plant_params_of
        rig.jerk_bound_of = real_rig.jerk_bound_of
        monkeypatch.setitem(sys.modules, "hil.sim.cosim", cosim)
        monkeypatch.setitem(sys.modules, "hil.sim.rig", rig)
        return self

    def build_rig(self, scenario, tcu_variant="float64", round_params=None):
        if self.fail_build:
            raise self.fail_build
        self.built.append(scenario)
        return real_rig.build_rig(scenario, tcu_variant=tcu_variant, round_params=round_params)

    def run_rig(self, rig):
        if self.fail_run:
            raise self.fail_run
        return types.SimpleNamespace(signals=upshift_2_3(rig.n_ticks), sim_wall_s=0.125)


@pytest.fixture
def fake(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    return FakeCosim().install(monkeypatch)


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.slow  # a new interpreter, numba and matplotlib loaded
def test_sim_writes_signals_metrics_and_plot(fake, tmp_path, capsys):
    assert cli.main(["sim", "upshift-2-3", "--out", "runs/a"]) == 0
    out = tmp_path / "runs" / "a"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "plot.png", "scenario.toml", "signals.csv"]
    assert fake.built[0].name == "upshift-2-3"

    sig = read_csv(out / "signals.csv")
    expected = upshift_2_3(2500)
    assert len(sig) == 2500
    np.testing.assert_allclose(sig["E_clutch"], expected["E_clutch"], rtol=1e-9)
    np.testing.assert_array_equal(sig["phase"], expected["phase"])

    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "upshift-2-3"
    assert m["timing"] == {"sim_wall_s": 0.125, "realtime_factor": pytest.approx(2.5 / 0.125)}
    assert [(s["from_gear"], s["to_gear"]) for s in m["shifts"]] == [(2, 3)]
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    printed = capsys.readouterr().out
    assert "2->3" in printed and "0.900" in printed and "20.0x real time" in printed
    assert "runs/a" in printed
    assert leftovers(tmp_path / "runs") == []


def test_sim_replaces_a_previous_run_only_with_force(fake, tmp_path, capsys):
    assert cli.main(["sim", "upshift-2-3", "--out", "o"]) == 0
    (tmp_path / "o" / "stale.txt").write_text("from before")
    assert cli.main(["sim", "launch", "--out", "o"]) == 2
    assert "use --force" in capsys.readouterr().err
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["scenario"] == "upshift-2-3"

    assert cli.main(["sim", "launch", "--out", "o", "--force"]) == 0
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["scenario"] == "launch"
    assert not (tmp_path / "o" / "stale.txt").exists()
    assert leftovers(tmp_path) == []


def test_sim_into_an_existing_empty_folder_is_fine(fake, tmp_path):
    (tmp_path / "empty").mkdir()
    assert cli.main(["sim", "upshift-2-3", "--out", "empty"]) == 0
    assert (tmp_path / "empty" / "metrics.json").is_file()


def test_bad_overrides_found_by_the_blocks_are_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    FakeCosim(fail_build=ParamError("my.toml: plant.x_kiss_mm + x_toe_mm = 9.2 mm must be below x_full_mm = 9 mm")).install(monkeypatch)
    assert cli.main(["sim", "upshift-2-3", "--out", "o"]) == 2
    assert capsys.readouterr().err == "amt-hil: error: my.toml: plant.x_kiss_mm + x_toe_mm = 9.2 mm must be below x_full_mm = 9 mm\n"
    assert not (tmp_path / "o").exists()


def test_ctrl_c_during_the_run_leaves_nothing(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    FakeCosim(fail_run=KeyboardInterrupt()).install(monkeypatch)
    assert cli.main(["sim", "upshift-2-3", "--out", "o"]) == 130
    assert capsys.readouterr().err == "amt-hil: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_failure_while_writing_leaves_no_half_written_folder(fake, tmp_path, monkeypatch):
    def broken_plot(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(hil.runs.plot, "plot_run", broken_plot)
    assert cli.main(["sim", "upshift-2-3", "--out", "o"]) == 130
    assert list(tmp_path.iterdir()) == []


def test_failure_while_replacing_keeps_the_previous_run(fake, tmp_path, monkeypatch, capsys):
    assert cli.main(["sim", "upshift-2-3", "--out", "o"]) == 0
    before = (tmp_path / "o" / "metrics.json").read_text()

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(hil.runs.outputs, "write_csv", disk_full)
    assert cli.main(["sim", "launch", "--out", "o", "--force"]) == 2
    assert capsys.readouterr().err == "amt-hil: error: o: cannot write the run's files (No space left on device)\n"
    assert (tmp_path / "o" / "metrics.json").read_text() == before
    assert leftovers(tmp_path) == []


def test_table_shows_incomplete_shift_as_dashes():
    from hil.runs.metrics import compute_metrics

    m = {"scenario": "cut", **compute_metrics(upshift_2_3()[:1200])}
    lines = hil.runs.outputs.format_table(m).splitlines()
    assert lines[0].split() == ["shift", "t_request", "t_lockup", "duration", "floor", "/floor", "energy", "slip_acc",
                                "jerk_peak", "w_e_min", "outcome"]
    assert lines[2].split()[:6] == ["2->3", "0.500", "-", "-", "-", "-"]  # no plant given: no floor
    assert lines[2].split()[-1] == "incomplete"
    assert lines[-1].startswith("cut: 1 shift(s), all completed: NO; driver requests served: 0/1; w_e min 150.0 rad/s over 1.2 s")


# -- signals.csv --------------------------------------------------------------------------------


def test_signals_csv_keeps_1ms_0001mm_and_001rad_s_over_a_long_run(tmp_path):
    from hil.sim.signals import CONTRACT_COLUMNS, SIGNALS_DTYPE, write_csv

    n = 5000
    s = np.zeros(n, SIGNALS_DTYPE)
    k = np.arange(n)
    s["t"] = 595.0 + k * 0.001  # late in a 600 s run, where digits run out first
    s["w_e"] = 649.987654321 - k * 1e-4
    s["x_c"] = 8.9994321 - k * 1e-6
    s["E_clutch"] = 2.5e6 + k * 0.0123
    s["phase"] = k % 7
    s["gear_request"] = 7
    path = tmp_path / "signals.csv"
    write_csv(path, s)
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header[:14]) == CONTRACT_COLUMNS
    r = read_csv(path)
    assert np.all(np.diff(np.round(r["t"] / 0.001)) == 1)
    assert np.max(np.abs(r["w_e"] - s["w_e"])) < 0.01 * 1e-3
    assert np.max(np.abs(r["x_c"] - s["x_c"])) < 0.001 * 1e-3
    assert np.max(np.abs(r["E_clutch"] - s["E_clutch"])) < 0.01
    np.testing.assert_array_equal(r["phase"], s["phase"])
    assert path.read_text().splitlines()[1].split(",")[1:3] == ["0", "0"]  # ints written as ints


def test_signals_csv_with_other_columns_is_refused(tmp_path):
    from hil.sim.signals import SignalsError

    path = tmp_path / "other.csv"
    path.write_text("t,w_e\n0,1\n")
    with pytest.raises(SignalsError, match="other.csv: header does not match"):
        read_csv(path)
    with pytest.raises(SignalsError, match="cannot read"):
        read_csv(tmp_path / "missing.csv")


def test_python_dash_m_reports_subcommand_errors_as_one_line(tmp_path):
    # under -m this file is __main__; errors raised by subcommand modules must still be caught
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "run", "upshifts", "--bus", "nosuchbus", "--out", "o"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )
    assert_one_line_error(proc, "nosuchbus")
    assert not (tmp_path / "o").exists()


# -- end to end: the real closed loop ---------------------------------------------------------------


@pytest.mark.slow  # a new interpreter, numba and matplotlib loaded
def test_sim_end_to_end_on_the_fig10_upshift(tmp_path):
    proc = amt_hil("sim", "upshift-2-3", "--out", "run", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "2->3" in proc.stdout and "wrote run/" in proc.stdout
    out = tmp_path / "run"
    sig = read_csv(out / "signals.csv")
    m = json.loads((out / "metrics.json").read_text())

    assert len(sig) == 2500 and sig["t"][-1] == pytest.approx(2.499)
    assert m["scenario"] == "upshift-2-3" and m["n_ticks"] == 2500
    (sh,) = m["shifts"]
    assert (sh["from_gear"], sh["to_gear"], sh["outcome"]) == (2, 3, "completed")
    # the driver asks at 0.5 s; the TCU hears it with the next 10 ms driver frame
    assert 0.5 <= sh["t_request"] <= 0.51
    assert m["all_requests_served"] is True
    assert sig["gear"][-1] == 3 and sig["locked"][-1] == 1

    # eq. (17) summed from the CSV agrees with the plant's own bookkeeping of E_clutch
    k0, k1 = round(sh["t_request"] / 0.001), round(sh["t_lockup"] / 0.001)
    slip_power = np.abs((sig["w_e"] - sig["w_c"]) * sig["T_c"])[k0:k1]
    assert np.sum(slip_power) * 0.001 == pytest.approx(sh["energy_J"], rel=0.02)
    assert sh["energy_J"] > 0

    # w_e_min is what the CSV shows over the shift window
    assert sh["w_e_min_rad_s"] == pytest.approx(sig["w_e"][k0 : k1 + 1].min(), abs=1e-6)
    t = m["timing"]
    assert t["sim_wall_s"] > 0 and t["realtime_factor"] == pytest.approx(2.5 / t["sim_wall_s"])
    assert (out / "plot.png").stat().st_size > 10_000


def test_a_staged_folder_lands_whole_or_not_at_all(tmp_path):
    # hil.runs.outputs.staged_folder: the one way a command writes a folder besides a run's
    from hil.runs.outputs import OutputError, staged_folder

    out = tmp_path / "rep"
    with staged_folder(out, "a.json") as stage:
        (stage / "a.json").write_text("1")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"] and (out / "a.json").read_text() == "1"
    with pytest.raises(KeyboardInterrupt):  # interrupted: the previous folder stays, no stage is left
        with staged_folder(out, "a.json") as stage:
            (stage / "a.json").write_text("2")
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"] and (out / "a.json").read_text() == "1"
    with staged_folder(out, "a.json", recheck=lambda: None) as stage:  # replaced once the new one is whole
        (stage / "a.json").write_text("3")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"] and (out / "a.json").read_text() == "3"
    with pytest.raises(OutputError, match="rep: cannot write a.json"):
        with staged_folder(out, "a.json") as stage:
            (stage / "a.json").write_text("4")
            raise PermissionError(13, "Permission denied")
    assert (out / "a.json").read_text() == "3" and sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
