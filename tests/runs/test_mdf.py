"""MDF4 (issue 30): signals.mf4 and .mf4 bus logs, read back with asammdf itself and with
python-can's reader, against the run's own signals and the BLF of the same lock-step run."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from asammdf import MDF

from blocks.codes import PHASE_NAMES, SLIPPING_CLOSING
from controller.status import ST_KISS_UPDATED, ST_SHIFT_DONE
from hil.can.dbc import DEFAULT_DBC
from hil.runs.outputs import RunFolder
from hil.runs.provenance import run_record
from hil.sim.cosim import run_rig
from hil.sim.rig import build_rig
from hil.sim.scenario import load_scenario
from hil.sim.signals import SIGNAL_FIELDS, read_csv
from tests.cli.test_cli import amt_hil, assert_one_line_error

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: HIL runs and a campaign writing MDF4


@pytest.fixture(scope="module")
def upshifts_mf4(tmp_path_factory):
    """`upshifts` run in-process and written with --mf4: (its signals, metrics, folder)."""
    out = tmp_path_factory.mktemp("mdf") / "run"
    sc = load_scenario("upshifts")
    rig = build_rig(sc)
    record, toml = run_record(sc, rig.plant, rig.tcu, command="sim")
    res = run_rig(rig)
    with RunFolder(out) as folder:
        metrics = folder.commit(sc, res.signals, res.sim_wall_s, record, toml, mf4=True)
    return res.signals, metrics, out


def test_every_column_is_a_channel_with_its_unit_comment_and_values_one_sample_per_tick(upshifts_mf4):
    signals, _, out = upshifts_mf4
    with MDF(out / "signals.mf4") as mdf:
        names = [c.name for c in mdf.groups[0].channels]
        assert names == [f[0] for f in SIGNAL_FIELDS]  # the master is `t`, the others in the CSV's order
        for name, dtype, unit, desc in SIGNAL_FIELDS:
            s = mdf.get(name, group=0, raw=True)
            assert s.unit == unit and (name == "t" or s.comment == desc), name
            assert len(s.samples) == len(signals) == 11_000
            assert np.array_equal(s.timestamps, signals["t"])
            assert s.samples.dtype == np.dtype(dtype) and np.array_equal(s.samples, signals[name]), name


def test_the_file_matches_signals_csv_to_its_ten_digits(upshifts_mf4):
    _, _, out = upshifts_mf4
    csv = read_csv(out / "signals.csv")
    with MDF(out / "signals.mf4") as mdf:
        for name in csv.dtype.names:
            v = mdf.get(name, group=0, raw=True).samples
            np.testing.assert_allclose(v, csv[name], rtol=1e-9, atol=1e-12, err_msg=name)


def test_codes_and_status_words_read_as_their_names(upshifts_mf4):
    signals, _, out = upshifts_mf4
    with MDF(out / "signals.mf4") as mdf:
        phase = mdf.get("phase", group=0)
        k = int(np.flatnonzero(signals["phase"] == SLIPPING_CLOSING)[0])
        assert phase.samples[k] == b"SLIPPING_CLOSING"
        assert {t.decode() for t in phase.samples} == {PHASE_NAMES[p] for p in np.unique(signals["phase"])}
        assert mdf.get("gear", group=0).samples[0] == b"gear 1"
        st = mdf.get("tcu_status", group=0)
        done = int(np.flatnonzero(signals["tcu_status"] & ST_SHIFT_DONE)[0])
        assert b"ST_SHIFT_DONE" in st.samples[done].split(b"|")
        both = np.flatnonzero((signals["tcu_status"] & (ST_SHIFT_DONE | ST_KISS_UPDATED)) == (ST_SHIFT_DONE | ST_KISS_UPDATED))
        for i in both[:3]:
            assert {b"ST_SHIFT_DONE", b"ST_KISS_UPDATED"} <= set(st.samples[i].split(b"|"))
        assert st.samples[0] == b""  # nothing to report


def test_the_header_the_attachments_and_the_shifts_say_what_made_the_run(upshifts_mf4):
    _, metrics, out = upshifts_mf4
    with MDF(out / "signals.mf4") as mdf:
        c = mdf.header.comment
        assert "<e name=\"scenario\">upshifts</e>" in c and "<e name=\"tcu_variant\">float64</e>" in c
        assert f"<e name=\"code_sources_sha256\">{metrics['code']['sources_sha256']}</e>" in c
        files = {a.file_name: i for i, a in enumerate(mdf.attachments)}
        assert bytes(mdf.extract_attachment(files["scenario.toml"])[0]) == (out / "scenario.toml").read_bytes()
        assert json.loads(bytes(mdf.extract_attachment(files["parameters.json"])[0])) == metrics["parameters"]
        d = mdf.get("duration_s", group=1)
        assert d.timestamps.tolist() == [s["t_request"] for s in metrics["shifts"]]
        assert d.samples.tolist() == [s["duration_s"] for s in metrics["shifts"]]
        assert mdf.get("outcome", group=1).samples.tolist() == [b"completed"] * 4


def test_mf4_without_asammdf_is_one_line_naming_the_extra(tmp_path):
    # asammdf made unimportable in the child: what a user without the extra sees
    code = ("import sys; sys.modules['asammdf'] = None; from hil.cli.main import main; "
            "sys.exit(main(sys.argv[1:]))")
    for args in (["sim", "upshift-2-3", "--out", str(tmp_path / "o"), "--mf4"],
                 ["run", "upshift-2-3", "--out", str(tmp_path / "o"), "--trace", str(tmp_path / "t.mf4")]):
        proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
        assert_one_line_error(proc, "asammdf", "amt-hil[mdf]")
        assert not (tmp_path / "o").exists()


def _decoded(path):
    """[(tick, id, physical values)] of a trace, decoded with the DBC by cantools."""
    db = cantools.database.load_file(DEFAULT_DBC)
    with can.LogReader(path) as r:
        # tick from the stamp: frames sit at most 0.9 ms into their tick; .mf4 stamps are
        # stored relative to the measurement's start and come back within 0.1 us
        return [(int(m.timestamp * 1000 + 0.01), m.arbitration_id, db.decode_message(m.arbitration_id, m.data))
                for m in r]


def test_an_mf4_bus_log_decodes_like_the_blf_of_the_same_lockstep_run_and_replays(tmp_path):
    a = amt_hil("run", "upshift-2-3", "--out", str(tmp_path / "a"), "--trace", str(tmp_path / "a" / "trace.mf4"))
    b = amt_hil("run", "upshift-2-3", "--out", str(tmp_path / "b"))
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "metrics.json", "plot.png", "scenario.toml", "signals.csv", "trace.mf4"]  # the staging log is gone
    mf4, blf = _decoded(tmp_path / "a" / "trace.mf4"), _decoded(tmp_path / "b" / "trace.blf")
    assert len(mf4) == json.loads((tmp_path / "a" / "metrics.json").read_text())["hil"]["trace_frames"] > 7000
    assert mf4 == blf
    with MDF(tmp_path / "a" / "trace.mf4") as mdf:  # the ASAM bus-logging layout, decoded by asammdf itself
        assert mdf.groups[0].channel_group.acq_name == "CAN"
        assert {"CAN_DataFrame.ID", "CAN_DataFrame.DataBytes"} <= {c.name for c in mdf.groups[0].channels}
        phys = mdf.extract_bus_logging({"CAN": [(str(DEFAULT_DBC), 0)]})
        speeds_id = cantools.database.load_file(DEFAULT_DBC).get_message_by_name("PLANT_Speeds").frame_id
        speeds = [v for _, i, v in blf if i == speeds_id]
        for sig in ("EngineSpeed", "ClutchSpeed", "WheelSpeed"):
            s = phys.get(sig)
            assert s.unit == "rad/s"
            np.testing.assert_allclose(s.samples, [v[sig] for v in speeds], rtol=0, atol=1e-9)
    r = amt_hil("replay", str(tmp_path / "a" / "trace.mf4"), "--out", str(tmp_path / "rp"), "--mf4")
    assert r.returncode == 0 and "0 mismatches" in r.stdout, r.stdout + r.stderr
    db = cantools.database.load_file(DEFAULT_DBC)
    with can.LogReader(tmp_path / "a" / "trace.mf4") as rd:
        status = [db.decode_message(m.arbitration_id, m.data, decode_choices=False)
                  for m in rd if m.arbitration_id == db.get_message_by_name("TCU_Status").frame_id]
    with MDF(tmp_path / "rp" / "signals.mf4") as mdf:
        for side in ("trace", "replay"):
            ph = mdf.get(f"{side}.TCU_Status.Phase", raw=True)
            assert ph.samples.tolist() == [s["Phase"] for s in status]
        assert mdf.get("replay.TCU_Status.Phase").samples[0] == b"Engaged"


def test_a_killed_run_leaves_every_recorded_frame_readable_and_convertible(tmp_path):
    """The run's process killed outright (SIGKILL: no clean-up runs): the candump log the .mf4
    is recorded into holds the frames, python-can reads it, and can.logconvert makes the .mf4."""
    trace = tmp_path / "t.mf4"
    log = tmp_path / "t.mf4.log"
    cmd = [str(Path(sys.executable).parent / "amt-hil"), "run", "upshifts", "--mode", "realtime",
           "--out", str(tmp_path / "o"), "--trace", str(trace)]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 200_000):
            time.sleep(0.05)
        assert log.exists() and log.stat().st_size >= 200_000, "the run did not record"
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
    assert not trace.exists()
    with can.LogReader(log) as r:
        frames = list(r)
    n_lines = len([ln for ln in log.read_text().splitlines() if ln.endswith(("R", "T")) or "#" in ln])
    assert len(frames) >= n_lines - 1 > 1000  # every complete line a frame (the last may be cut)
    done = subprocess.run([sys.executable, "-m", "can.logconvert", str(log), str(trace)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with can.LogReader(trace) as r:
        back = list(r)
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(m.arbitration_id, bytes(m.data)) for m in frames]


def test_a_campaign_writes_signals_mf4_into_its_worst_cases_when_asked(tmp_path):
    from hil.campaigns.spec import CampaignError, load_campaign
    from hil.campaigns.sweep import run_sweep

    text = ('name = "small"\nbase = ["upshift-2-3"]\n[design]\nmethod = "full-factorial"\n'
            '[[factors]]\nkey = "plant.noise_w_rad_s"\nlevels = [0.0, 0.1]\n[report]\nmf4 = true\n')
    (tmp_path / "c.toml").write_text(text)
    run_sweep(load_campaign(tmp_path / "c.toml"), tmp_path / "o", jobs=1, progress=False)
    worst = sorted((tmp_path / "o" / "worst").rglob("signals.mf4"))
    assert worst and len(worst) == len(sorted((tmp_path / "o" / "worst").rglob("signals.csv")))
    with MDF(worst[0]) as mdf:
        assert len(mdf.get("w_e", group=0).samples) == 2500
    (tmp_path / "bad.toml").write_text(text.replace("mf4 = true", "mf4 = 1"))
    with pytest.raises(CampaignError, match=r"bad.toml: report.mf4 = 1: true or false"):
        load_campaign(tmp_path / "bad.toml")


def test_the_docs_example_plots_two_runs_from_their_mf4_files(upshifts_mf4, tmp_path):
    doc = (Path(__file__).resolve().parents[2] / "docs" / "mdf4.md").read_text()
    script = doc.split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "plot_two.py").write_text(script)
    mf4 = upshifts_mf4[2] / "signals.mf4"
    done = subprocess.run([sys.executable, str(tmp_path / "plot_two.py"), str(mf4), str(mf4), str(tmp_path / "two.png")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "two.png").stat().st_size > 10_000
