"""The TCU block: parameters, phase machine decisions, the SAFE fallback, limits for any input,
no allocation in the compiled step, and jitted == pure Python."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blocks.params import ParamError
from controller.phases import (
    ENGAGED,
    GO_TO_SLIPPING,
    NEUTRAL,
    SAFE,
    SLIPPING_CLOSING,
    SLIPPING_OPENING,
    SYNCHRONIZATION,
)
from controller.status import (
    FLT_INPUT_IMPLAUSIBLE,
    FLT_INPUT_INVALID,
    FLT_SAFE_LATCHED,
    ST_INPUT_HOLD,
    ST_REFUSED_BUSY,
    ST_REFUSED_GEAR,
    ST_REFUSED_SPEED,
    ST_SAFE,
    ST_SHIFT_STARTED,
)
from controller.tcu import (
    TCU_U,
    TCU_Y,
    make_tcu_params,
    new_tcu_records,
    tcu_reset,
    tcu_step,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _driving(p, u, gear, w_e, pedal=0.5, request=7):
    """Inputs of a car driving steadily in `gear` at engine speed `w_e` (clutch locked)."""
    u["w_e_meas_rad_s"] = w_e
    u["w_c_meas_rad_s"] = w_e
    u["w_w_meas_rad_s"] = w_e / p["i_tot"][gear] if gear else 0.0
    u["x_c_meas_mm"] = p["x_full_mm"] if gear else 0.0
    u["T_e_est_nm"] = 100.0
    u["gear_meas"] = gear
    u["pedal"] = pedal
    u["gear_request"] = request
    u["inputs_valid"] = 1


def _engaged(gear=2, w_e=380.0, overrides=None):
    p = make_tcu_params(overrides)
    dw, u, y = new_tcu_records()
    tcu_reset(p, dw, y, gear)
    _driving(p, u, gear, w_e)
    for _ in range(20):
        tcu_step(p, dw, u, y)
    return p, dw, u, y


# ---------------------------------------------------------------- parameters and gain design

def test_make_tcu_params_rejects_bad_values_with_where():
    with pytest.raises(ParamError, match=r"^run\.toml: tcu: unknown parameter 'b9_1_s'"):
        make_tcu_params({"b9_1_s": 1.0}, where="run.toml: ")
    with pytest.raises(ParamError, match=r"tcu\.b_s_1_s = -1.*out of range"):
        make_tcu_params({"b_s_1_s": -1.0})
    make_tcu_params({"KI2_1_s": -1.0})  # retired: old scenario files still load, the value has no effect
    with pytest.raises(ParamError, match=r"x_kiss_min_mm .* above x_kiss_max_mm"):
        make_tcu_params({"x_kiss_min_mm": 5.0, "x_kiss_max_mm": 4.0})
    with pytest.raises(ParamError, match=r"no-kill guard"):
        make_tcu_params({"w_e_shift_min_rad_s": 90.0})


@pytest.mark.parametrize("damping", [0.05, 0.3, 1.0, 4.0, 30.0])
def test_the_mode_overshoot_is_the_peak_over_the_whole_response_at_any_damping(damping):
    # mode_overshoot stops at the first maximum of the windowed response: the peak of the
    # whole 2 s (scipy's step response) at a halfshaft damping from a lightly damped mode to
    # an overdamped one, in every gear
    from controller.design import mode_overshoot

    p = make_tcu_params()
    p["beta_tw"] *= damping
    for g in range(1, 6):
        i = p["i_tot"][g]
        assert mode_overshoot(p, i) == pytest.approx(_windowed_step_overshoot(p, i), abs=2e-3)


def _windowed_step_overshoot(p, i):
    """scipy's step response of G(s) = (beta s + k) / (J_red s^2 + beta s + k) over 2 s,
    averaged over the metrics' 10 ms window: its peak less 1 (0 if it never exceeds 1)."""
    from scipy import signal

    j1 = (p["J_e"] + p["J_c"]) * i * i
    j_red = j1 * p["J_w"] / (j1 + p["J_w"])
    t = np.arange(0, 2.0, 1e-4)
    _, y = signal.step(([p["beta_tw"], p["k_tw"]], [j_red, p["beta_tw"], p["k_tw"]]), T=t)
    win = np.convolve(y, np.ones(100) / 100, mode="valid")
    return max(win.max() - 1.0, 0.0)


def test_the_jerk_sized_rates_give_the_programs_jerk_through_each_gears_inertia():
    """A torque T at the gearbox input moves the car at r_w i T / J: J_w + J_c i^2 while the
    clutch slips, J_w + (J_e + J_c) i^2 while it is locked, whose ramps are also slowed by the
    locked driveline's first-mode overshoot (mode_overshoot): checked against scipy's step
    response of G(s) = (beta s + k) / (J_red s^2 + beta s + k), averaged over the metrics'
    10 ms window."""
    from controller.design import mode_overshoot

    p = make_tcu_params()
    j = p["j_max_m_s3"]
    for g in range(1, 6):
        i = p["i_tot"][g]
        assert p["T_rate_nm_s"][g] * p["r_w_m"] * i / (p["J_w"] + p["J_c"] * i * i) == pytest.approx(j)
        assert mode_overshoot(p, i) == pytest.approx(_windowed_step_overshoot(p, i), abs=2e-3)
        j1 = (p["J_e"] + p["J_c"]) * i * i
        locked = p["T_fade_rate_nm_s"][g] * p["r_w_m"] * i / (p["J_w"] + j1)
        assert locked * (1.0 + mode_overshoot(p, i)) == pytest.approx(j)
    # C3: Je s^2 + KP3 s + KP3 KI3 with the paper's KI3 = 25 1/s
    r3 = np.roots([p["J_e"], p["kp3"], p["ki3_dt"] / p["dt_s"]])
    assert np.all(r3.real < -20.0)


# ---------------------------------------------------------------- the phase machine's decisions

def test_a_feasible_upshift_request_starts_slipping_opening():
    p, dw, u, y = _engaged(2, 380.0)
    u["gear_request"] = 3
    st_ = tcu_step(p, dw, u, y)
    assert st_ & ST_SHIFT_STARTED
    assert y["phase"] == SLIPPING_OPENING and y["target_gear"] == 3
    assert y["gear_cmd"] == 2  # the old gear stays in until the clutch is open


@pytest.mark.parametrize("gear,w_e,req", [
    (3, 480.0, 1),  # 480 * 3.08 / 1.52 = 973 rad/s: over-speed
    (3, 400.0, 2),  # 400 * 2.23 / 1.52 = 587 rad/s: fine, then 640 rad/s at 436: too fast
    (2, 160.0, 4),  # 160 * 1.16 / 2.23 = 83 rad/s: the engine would stall
])
def test_a_request_whose_engine_speed_is_out_of_range_is_refused(gear, w_e, req):
    if (gear, req) == (3, 2):
        w_e = 436.0
    p, dw, u, y = _engaged(gear, w_e)
    w_new = w_e * p["i_g"][req - 1] / p["i_g"][gear - 1]
    assert not p["w_e_shift_min_rad_s"] <= w_new <= p["w_e_shift_max_rad_s"]
    u["gear_request"] = req
    st_ = tcu_step(p, dw, u, y)
    assert st_ & ST_REFUSED_SPEED
    assert y["phase"] == ENGAGED and y["target_gear"] == gear and y["gear_cmd"] == gear
    for _ in range(10):  # the refused request stays refused (edge-triggered), nothing moves
        assert tcu_step(p, dw, u, y) & ST_SHIFT_STARTED == 0
    assert y["phase"] == ENGAGED and y["x_c_ref_mm"] == pytest.approx(p["x_full_mm"])


def test_the_same_downshift_at_a_lower_speed_is_accepted():
    p, dw, u, y = _engaged(3, 400.0)
    u["gear_request"] = 2
    assert tcu_step(p, dw, u, y) & ST_SHIFT_STARTED
    assert y["phase"] == SLIPPING_OPENING and y["target_gear"] == 2


@pytest.mark.parametrize("req", [6, 8, -1, 99])
def test_a_gear_that_does_not_exist_is_refused(req):
    p, dw, u, y = _engaged()
    u["gear_request"] = req
    assert tcu_step(p, dw, u, y) & ST_REFUSED_GEAR
    assert y["phase"] == ENGAGED and y["target_gear"] == 2


def test_a_request_during_a_shift_is_refused_busy():
    p, dw, u, y = _engaged(2, 380.0)
    u["gear_request"] = 3
    tcu_step(p, dw, u, y)
    u["gear_request"] = 4
    st_ = tcu_step(p, dw, u, y)
    assert st_ & ST_REFUSED_BUSY
    assert y["target_gear"] == 3 and y["phase"] == SLIPPING_OPENING


def test_launch_request_from_neutral_at_standstill():
    p = make_tcu_params()
    dw, u, y = new_tcu_records()
    tcu_reset(p, dw, y, 0)
    _driving(p, u, 0, 100.0, pedal=0.0)
    u["w_c_meas_rad_s"] = 0.0  # clutch shaft at rest, engine at idle
    for _ in range(10):
        tcu_step(p, dw, u, y)
    assert y["phase"] == NEUTRAL and y["gear_cmd"] == 0
    u["gear_request"] = 5  # launching in 5th is refused
    assert tcu_step(p, dw, u, y) & ST_REFUSED_SPEED and y["phase"] == NEUTRAL
    u["gear_request"] = 1
    assert tcu_step(p, dw, u, y) & ST_SHIFT_STARTED
    assert y["phase"] == SYNCHRONIZATION and y["gear_cmd"] == 1
    u["gear_meas"] = 1
    tcu_step(p, dw, u, y)
    assert y["phase"] == GO_TO_SLIPPING
    for _ in range(50):  # without pedal the launch waits below the kiss band with the engine at idle
        tcu_step(p, dw, u, y)
    assert y["phase"] == GO_TO_SLIPPING
    assert y["x_c_ref_mm"] == pytest.approx(p["x_kiss_init_mm"] - p["x_kiss_unc_mm"] - p["x_gts_margin_mm"])
    u["pedal"] = 0.3
    u["x_c_meas_mm"] = y["x_c_ref_mm"]
    for _ in range(1000):  # creeping through the kiss band until the end of it: nothing is felt here
        u["w_e_meas_rad_s"] = min(u["w_e_meas_rad_s"] + 1.0, 140.0)  # the engine runs up
        tcu_step(p, dw, u, y)
        if y["phase"] == SLIPPING_CLOSING:
            break
    assert y["phase"] == SLIPPING_CLOSING


def test_no_kill_guard_opens_the_clutch_when_the_engine_slows_down_in_gear():
    p, dw, u, y = _engaged(1, 150.0)
    _driving(p, u, 1, p["w_e_min_rad_s"] + p["w_e_guard_rad_s"] - 1.0)
    for _ in range(int(2 * p["tau_est_s"] / p["dt_s"])):  # the speed observer's delay
        tcu_step(p, dw, u, y)
        if y["phase"] != ENGAGED:
            break
    assert y["phase"] == SLIPPING_OPENING and y["target_gear"] == 0


# ---------------------------------------------------------------- SAFE fallback

def test_lost_inputs_hold_then_safe_hold_in_gear_then_recover():
    p, dw, u, y = _engaged(2, 380.0)
    held = (y["T_e_ref_nm"], y["x_c_ref_mm"])
    u["inputs_valid"] = 0
    u["w_e_meas_rad_s"] = 1e6  # garbage behind a bad frame must not matter
    for _ in range(p["n_fault_debounce"] - 1):
        st_ = tcu_step(p, dw, u, y)
        assert st_ & ST_INPUT_HOLD and y["fault_flags"] & FLT_INPUT_INVALID
        assert (y["T_e_ref_nm"], y["x_c_ref_mm"]) == held
    st_ = tcu_step(p, dw, u, y)
    assert st_ & ST_SAFE and y["phase"] == SAFE and y["fault_flags"] & FLT_SAFE_LATCHED
    for _ in range(200):
        tcu_step(p, dw, u, y)
    assert y["gear_cmd"] == 2 and y["x_c_ref_mm"] == pytest.approx(p["x_full_mm"])
    assert y["T_e_ref_nm"] == pytest.approx(min(p["T_safe_max_nm"], 0.5 * p["T_e_max_nm"]))
    _driving(p, u, 2, 380.0)
    for k in range(p["n_recover"]):
        tcu_step(p, dw, u, y)
        if k < p["n_recover"] - 1:
            assert y["phase"] == SAFE
    assert y["phase"] == ENGAGED and y["fault_flags"] == 0 and y["gear_cmd"] == 2


def test_lost_inputs_during_a_shift_abort_it_with_the_clutch_open_and_no_gear():
    p, dw, u, y = _engaged(2, 380.0)
    u["gear_request"] = 3
    tcu_step(p, dw, u, y)
    u["inputs_valid"] = 0
    for _ in range(p["n_fault_debounce"] + p["n_safe_open"] + 100):
        tcu_step(p, dw, u, y)
    assert y["phase"] == SAFE
    assert y["x_c_ref_mm"] == 0.0 and y["gear_cmd"] == 0 and y["T_s_ref_nm"] == 0.0
    assert y["T_e_ref_nm"] == pytest.approx(p["T_safe_open_nm"])
    _driving(p, u, 0, 380.0)  # back with the gearbox in neutral: recover to NEUTRAL
    u["x_c_meas_mm"] = 0.0
    for _ in range(p["n_recover"]):
        tcu_step(p, dw, u, y)
    assert y["phase"] == NEUTRAL and y["target_gear"] == 0


def test_non_finite_input_is_a_fault_not_a_crash():
    p, dw, u, y = _engaged()
    u["T_e_est_nm"] = np.nan
    st_ = tcu_step(p, dw, u, y)
    assert y["fault_flags"] & FLT_INPUT_IMPLAUSIBLE and st_ & ST_INPUT_HOLD
    assert np.isfinite(y["T_e_ref_nm"]) and np.isfinite(y["x_c_ref_mm"])


# ---------------------------------------------------------------- limits for any finite input

BIG = 1e12
finite = st.floats(min_value=-BIG, max_value=BIG, allow_nan=False, allow_infinity=False)
plausible_speed = st.floats(min_value=-50.0, max_value=800.0, allow_nan=False)
step_inputs = st.tuples(
    st.one_of(plausible_speed, finite), st.one_of(plausible_speed, finite),
    st.one_of(st.floats(0.0, 100.0), finite), st.one_of(st.floats(0.0, 9.5), finite),
    st.one_of(st.floats(-30.0, 250.0), finite), st.integers(-3, 8), st.one_of(st.floats(0.0, 1.0), finite),
    st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 7, 7, 7, -1, 12]), st.sampled_from([1, 1, 1, 1, 0]),
)
_P = make_tcu_params()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(start_gear=st.integers(0, 5), seq=st.lists(step_inputs, min_size=1, max_size=60))
def test_outputs_are_finite_and_within_limits_for_any_finite_inputs(start_gear, seq):
    p = _P
    dw, u, y = new_tcu_records()
    tcu_reset(p, dw, y, start_gear)
    for vals in seq:
        for name, v in zip(TCU_U.names, vals):
            u[name] = v
        st_ = tcu_step(p, dw, u, y)
        assert st_ == y["status"]
        for name in ("T_e_ref_nm", "x_c_ref_mm", "T_s_ref_nm", "w_e_ref_rad_s", "w_c_ref_rad_s",
                     "T_c_hat_nm", "x_kiss_est_mm", "T_c_ref_nm"):
            assert np.isfinite(y[name]), name
        assert p["T_e_min_nm"] <= y["T_e_ref_nm"] <= p["T_e_max_nm"]
        assert 0.0 <= y["x_c_ref_mm"] <= p["x_full_mm"]
        assert 0.0 <= y["T_s_ref_nm"] <= p["T_s_max_nm"]
        assert 0 <= y["gear_cmd"] <= 5 and 0 <= y["phase"] <= 6 and 0 <= y["target_gear"] <= 5
        assert p["x_kiss_min_mm"] <= y["x_kiss_est_mm"] <= p["x_kiss_max_mm"]
        for name in ("i3", "i_land_nm"):
            assert np.isfinite(dw[name])


# ---------------------------------------------------------------- compiled code

def _closed_loop_inputs(n_ticks=1400):
    """TCU inputs of the upshift-2-3 scenario (real plant, jitted), recorded tick by tick."""
    from tests.helpers import python_closed_loop

    us = np.zeros(n_ticks, TCU_U)

    def record(k, u):
        us[k] = u

    python_closed_loop("upshift-2-3", n_ticks, inputs=record)
    return us


REPLAY = textwrap.dedent("""
    import sys
    import numpy as np
    from controller.tcu import TCU_Y, make_tcu_params, new_tcu_records, tcu_reset, tcu_step
    us = np.load(sys.argv[1])
    p = make_tcu_params()
    dw, _, y = new_tcu_records()
    tcu_reset(p, dw, y, 2)
    ys = np.zeros(len(us), TCU_Y)
    for k in range(len(us)):
        tcu_step(p, dw, us[k], y)
        ys[k] = y
    np.save(sys.argv[2], ys)
""")


def _replay(tmp_path, us, env_extra):
    src, dst = tmp_path / "u.npy", tmp_path / "y.npy"
    np.save(src, us)
    env = {**os.environ, **env_extra}
    subprocess.run([sys.executable, "-c", REPLAY, str(src), str(dst)], check=True, cwd=REPO, env=env, timeout=600)
    return np.load(dst)


def test_jitted_and_pure_python_steps_agree(tmp_path):
    us = _closed_loop_inputs()
    ys_py = _replay(tmp_path, us, {"NUMBA_DISABLE_JIT": "1"})
    p = make_tcu_params()
    dw, _, y = new_tcu_records()
    tcu_reset(p, dw, y, 2)
    ys = np.zeros(len(us), TCU_Y)
    for k in range(len(us)):
        tcu_step(p, dw, us[k], y)
        ys[k] = y
    phases = set(ys["phase"].tolist())
    assert {ENGAGED, SLIPPING_OPENING, SYNCHRONIZATION, GO_TO_SLIPPING, SLIPPING_CLOSING} <= phases
    for name in TCU_Y.names:
        np.testing.assert_allclose(ys_py[name], ys[name], rtol=1e-12, atol=1e-9, err_msg=name)
