"""HIL runs over python-can's virtual bus (both nodes in one process): the frame path is the
real one (DBC codecs, E2E, nodes, recorder), only the transport is in-process."""
import math

import can
import cantools
import numpy as np
import pytest

from controller.tcu import tcu_step
from hil.can.bus import BusSpec
from hil.can.dbc import DEFAULT_DBC, load_dbc
from hil.can.interface import INTERFACE
from hil.nodes.runner import run_hil
from hil.runs.metrics import compute_metrics
from hil.sim.cosim import record_plant, record_tcu, simulate
from hil.sim.rig import build_plant_side, build_tcu_side
from hil.sim.scenario import load_scenario
from hil.sim.signals import LOOP_COLUMNS, SIGNALS_DTYPE
from plant.driver import driver_step
from plant.plant import plant_step
from tests.nodes.faultcase import faulted

VIRTUAL = BusSpec("virtual", "amt-hil-test")


@pytest.fixture(scope="module")
def upshift():
    return load_scenario("upshift-2-3")


@pytest.fixture(scope="module")
def hil_run(upshift, tmp_path_factory):
    trace = tmp_path_factory.mktemp("trace") / "run.asc"
    return run_hil(upshift, VIRTUAL, "lockstep", trace=trace)


def _quantised_reference(scenario):
    """The closed loop stepped in Python with every signal passed through its DBC codec: what
    the HIL run must equal exactly (the transport adds nothing, the order is lock-step)."""
    matrix = load_dbc(DEFAULT_DBC)
    codecs = {name: matrix.codec(name) for name in INTERFACE}
    ps, ts = build_plant_side(scenario), build_tcu_side(scenario)
    n = scenario.n_ticks
    sig = np.zeros(n, SIGNALS_DTYPE)
    drv_period = matrix.messages["DRIVER"].cycle_ms

    def through(name, src, dst):
        codec = codecs[name]
        fields = INTERFACE[name].field_of()
        values = codec.decode(codec.encode([src[fields[s]] if fields[s] in src.dtype.names else 0 for s in codec.names]))
        for s, v in zip(codec.names, values):
            if fields[s] in dst.dtype.names:
                dst[fields[s]] = v

    for k in range(n):
        if k > 0:
            driver_step(ps.drv_p, ps.drv_dw, ps.drv_y)
        if k % drv_period == 0:
            through("DRIVER", ps.drv_y, ts.tcu_u)
        through("PLANT_Speeds", ps.plant_y, ts.tcu_u)
        through("PLANT_Actuation", ps.plant_y, ts.tcu_u)
        ts.tcu_u["inputs_valid"] = 1
        status = tcu_step(ts.tcu_p, ts.tcu_dw, ts.tcu_u, ts.tcu_y)
        through("TCU_Command", ts.tcu_y, ps.plant_u)
        record_plant(sig[k], k, ps.plant_y, ps.plant_u, ps.drv_y)
        record_tcu(sig[k], ts.tcu_y, status)
        plant_step(ps.plant_p, ps.plant_dw, ps.plant_u, ps.plant_y)
    return sig


def test_lockstep_over_virtual_bus_equals_the_quantised_closed_loop_exactly(upshift, hil_run):
    ref = _quantised_reference(upshift)
    for name in ("w_e", "w_c", "w_w", "x_c", "x_c_ref", "T_e_ref", "T_c", "gear", "phase", "locked", "w_e_ref", "T_c_hat"):
        np.testing.assert_array_equal(hil_run.signals[name], ref[name], err_msg=name)
    # the loops' internals go out with a HIL run as with a sim (signals.csv's tuning columns)
    for name, _, _ in LOOP_COLUMNS:
        np.testing.assert_array_equal(hil_run.signals[name], ref[name], err_msg=name)
    assert np.abs(hil_run.signals["slip_ff"]).max() > 100.0 and hil_run.signals["sync_lim"].max() == 1


def test_lockstep_signals_match_the_in_process_sim_up_to_can_quantisation(upshift, hil_run):
    sim = simulate(upshift).signals
    hil = hil_run.signals
    # The commands lose at most half an LSB on the bus (0.005 N m, 0.0005 mm, 0.1 N m sync):
    # the closed loop keeps the two runs within a fraction of a rad/s and of a millimetre.
    assert np.max(np.abs(hil["w_e"] - sim["w_e"])) < 1.0
    assert np.max(np.abs(hil["w_c"] - sim["w_c"])) < 1.0
    # a phase change may move by one tick: the bearing then differs by at most one tick of its
    # fastest ramp (rate limit 200 mm/s * 1 ms = 0.2 mm)
    assert np.max(np.abs(hil["x_c"] - sim["x_c"])) < 0.2
    np.testing.assert_array_equal(hil["gear"][:100], sim["gear"][:100])
    m_sim, m_hil = compute_metrics(sim), compute_metrics(hil)
    assert len(m_sim["shifts"]) == len(m_hil["shifts"]) >= 1
    for a, b in zip(m_sim["shifts"], m_hil["shifts"]):
        assert abs(a["duration_s"] - b["duration_s"]) <= 0.005
        assert math.isclose(a["energy_J"], b["energy_J"], rel_tol=0.05, abs_tol=5.0)


def test_trace_holds_every_frame_sent_and_decodes_with_the_dbc(hil_run):
    db = cantools.database.load_file(str(DEFAULT_DBC))
    frames = list(can.LogReader(str(hil_run.trace)))
    sent = {name: v["sent"] for name, v in hil_run.hil["frames"].items() if "sent" in v}
    by_name = {}
    for f in frames:
        by_name[db.get_message_by_frame_id(f.arbitration_id).name] = by_name.get(db.get_message_by_frame_id(f.arbitration_id).name, 0) + 1
        db.decode_message(f.arbitration_id, f.data)  # raises on a frame the DBC cannot read
    assert by_name == sent
    n = hil_run.hil["ticks"]
    assert sent["PLANT_Speeds"] == sent["PLANT_Actuation"] == sent["TCU_Command"] == n
    assert sent["DRIVER"] == sent["TCU_Status"] == math.ceil(n / 10)
    # lock-step stamps: tick k's frames lie in [k ms, k+1 ms)
    t = np.array([f.timestamp for f in frames])
    assert np.all(np.diff(t) >= -1e-9) and t[-1] < n * 1e-3


def test_clean_run_counts_no_e2e_errors(hil_run):
    h = hil_run.hil
    assert h["crc_errors"] == h["counter_errors"] == h["timeouts"] == h["lost_frames"] == h["late_replies"] == 0
    assert h["tcu_steps_with_invalid_inputs"] == 0 and h["tcu_own_clock_steps"] == 0
    assert 0 < h["bus_load_worst_case_pct"] <= 50.0


def test_corrupted_and_missing_frames_are_counted_and_never_used(tmp_path):
    sc = faulted(tmp_path, """
[[faults]]
target = "PLANT_Speeds"
kind = "crc"
t_start = 0.1
t_end = 0.103
[[faults]]
target = "TCU_Command"
kind = "crc"
t_start = 0.2
t_end = 0.201
[[faults]]
target = "PLANT_Actuation"
kind = "drop"
t_start = 0.3
t_end = 0.341
""")
    r = run_hil(sc, VIRTUAL, "lockstep")
    h, f = r.hil, r.hil["frames"]
    n = h["ticks"]
    assert [x["affected"] for x in r.injected] == [3, 1, 41]
    assert [(x["first_tick"], x["last_tick"]) for x in r.injected] == [(100, 102), (200, 200), (300, 340)]
    assert f["PLANT_Speeds"]["crc_errors"] == 3
    assert f["TCU_Command"]["crc_errors"] == 1 and h["crc_errors"] == 4
    assert f["PLANT_Actuation"]["received"] == n - 41
    # without its trigger frame the TCU answers each of those ticks one tick late (on the next
    # tick's PLANT_Speeds); the corrupted command still counts as an (unusable) answer
    assert h["late_replies"] == 41
    # 41 frames gone: the counter jumps by 42 = 10 (mod 16) > E2EMaxDeltaCounter, a sequence error
    assert f["PLANT_Actuation"]["wrong_sequence"] == 1
    # PLANT_Actuation timed out (E2ETimeoutTime 5 ms) during the gap
    assert f["PLANT_Actuation"]["timeouts"] == 1
    # the E2E state machines (window 3, MaxErrorStateValid 1, MinOkStateInvalid 2) made the
    # inputs invalid: PLANT_Speeds from its second CRC error (101) until two good frames fill
    # the window without an error (105): 4 steps; PLANT_Actuation from its third tick without a
    # frame (302) until the second good frame after the sequence error at 341 (343): 41 steps
    assert f["PLANT_Speeds"]["invalid"] == 1 and f["PLANT_Actuation"]["invalid"] == 1
    assert h["tcu_steps_with_invalid_inputs"] == 4 + 41
    # three stale speeds are within the timeout: the state machine, not the timeout, caught them
    assert f["PLANT_Speeds"]["timeouts"] == 0


def test_frames_of_the_wrong_length_are_counted_and_not_decoded(tmp_path):
    sc = faulted(tmp_path, """
[[faults]]
target = "PLANT_Speeds"
kind = "dlc"
dlc = 7
t_start = 0.15
t_end = 0.152
[[faults]]
target = "TCU_Command"
kind = "dlc"
dlc = 7
t_start = 0.16
t_end = 0.161
""")
    r = run_hil(sc, VIRTUAL, "lockstep")
    f = r.hil["frames"]
    assert [x["affected"] for x in r.injected] == [2, 1]
    assert f["PLANT_Speeds"]["bad_length"] == 2 and f["TCU_Command"]["bad_length"] == 1
    assert f["PLANT_Speeds"]["ok"] == r.hil["ticks"] - 2
    # two bad frames in the E2E state machine's window of 3 (MaxErrorStateValid 1): PLANT_Speeds
    # INVALID from 151 until the window is clear of errors again (154): 3 steps, no timeout
    assert r.hil["tcu_steps_with_invalid_inputs"] == 3 and r.hil["timeouts"] == 0
    assert compute_metrics(r.signals)["all_shifts_completed"]


def test_a_profile_p01_tcu_command_keeps_lock_step_across_its_counter_wrap_at_15(upshift, hil_run, tmp_path):
    # Profile 1 counters run 0..14: the plant's command index must step by the counter modulo
    # of the E2E configuration (15), not by 16, or it loses lock-step at the first wrap
    text = DEFAULT_DBC.read_text().replace('BA_ "E2EProfile" BO_ 176 2;', 'BA_ "E2EProfile" BO_ 176 1;\nBA_ "E2EDataID" BO_ 176 4660;')
    dbc = tmp_path / "p01.dbc"
    dbc.write_text(text)
    assert load_dbc(dbc).messages["TCU_Command"].e2e.counter_modulo == 15
    r = run_hil(upshift, VIRTUAL, "lockstep", dbc_path=dbc)
    h = r.hil
    assert h["frames"]["TCU_Command"]["ok"] == h["ticks"] and h["late_replies"] == 0
    assert h["counter_errors"] == h["crc_errors"] == h["tcu_steps_with_invalid_inputs"] == 0
    # the same run as with Profile 2: the protection changes no data
    for name in ("w_e", "x_c", "T_e_ref", "phase", "gear"):
        np.testing.assert_array_equal(r.signals[name], hil_run.signals[name], err_msg=name)
