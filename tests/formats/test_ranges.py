"""The range instrumentation of the float64 TCU and the Q formats of controller.qformats: the
committed table is what a fresh measurement proposes, every format holds its range (and the
DBC's, for a CAN signal), and every field of the TCU's records has a format."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controller import qformats
from controller.params import TCU
from controller.tcu import TCU_DW, TCU_U, TCU_Y
from hil.formats import ranges

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: the Q-format instrumentation over the built-ins and envelope variants


@pytest.fixture(scope="module")
def measured():
    return ranges.measure(ranges.sample_scenarios())


def test_the_committed_q_formats_are_what_the_instrumentation_proposes(measured):
    fresh = ranges.propose(measured)
    assert fresh.keys() == qformats.FORMATS.keys()
    for name, (lo, hi, storage, frac, src) in fresh.items():
        c_lo, c_hi, c_storage, c_frac, c_src = qformats.FORMATS[name]
        assert (storage, frac, src) == (c_storage, c_frac, c_src), name
        assert lo == pytest.approx(c_lo, rel=1e-9, abs=1e-9) and hi == pytest.approx(c_hi, rel=1e-9, abs=1e-9), name


def test_every_format_holds_its_range_and_the_measured_one_with_margin(measured):
    for name, (lo, hi, storage, frac, _) in qformats.FORMATS.items():
        if storage == "int":
            assert frac == 0 and lo <= measured[name][0] and measured[name][1] <= hi, name
            continue
        top = 2.0 ** ((31 if storage == "int32" else 63) - frac)
        assert max(abs(lo), abs(hi)) < top, name
        if name in measured:
            a, b = measured[name]
            assert lo <= ranges.MARGIN * min(a, 0.0) and ranges.MARGIN * max(b, 0.0) <= hi, name
            # and not wastefully: one bit fewer would not hold the range
            assert max(abs(lo), abs(hi)) >= top / 2 or top <= 1.0, name


def test_every_clamped_pi_integrator_holds_its_clamp():
    """A PI integrator's format holds +- its limit's largest value: a run the sample does not
    have can take it there (the whole envelope campaign did, dw.i5). Every PI of the laws is
    listed: its integrator and its limit read off the source (pi_step's fifth and eighth
    arguments, the field a pi_bumpless result is stored in and its last one), and every state
    integrated within a clamp (`dw["x"] = clamp(dw["x"] + ..., -p["lim"], p["lim"])`)."""
    import ast
    import inspect

    from controller import closing, laws

    def key(node):  # dw["x"] or p["x"] -> "x"
        return node.slice.value if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) else None

    found = set()
    nodes = [n for mod in (laws, closing) for n in ast.walk(ast.parse(inspect.getsource(mod)))]
    for node in nodes:
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "pi_step":
            found.add((key(node.args[4]), key(node.args[7])))
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call) and getattr(node.value.func, "id", "") == "pi_bumpless":
            found.add((key(node.targets[0]), key(node.value.args[-1])))
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Call)
                and getattr(node.value.func, "id", "") == "clamp" and isinstance(node.value.args[0], ast.BinOp)
                and key(node.value.args[0].left) == key(node.targets[0]) is not None
                and isinstance(node.value.args[1], ast.UnaryOp)):  # a clamp to +-p["lim"]
            found.add((key(node.targets[0]), key(node.value.args[2])))
    assert found == set(ranges.INTEGRATOR_CLAMPS.items())
    for integ, lim in ranges.INTEGRATOR_CLAMPS.items():
        lo, hi = qformats.FORMATS[f"dw.{integ}"][:2]
        top = qformats.FORMATS[f"p.{lim}"][1]
        assert lo <= -top and top <= hi, integ


def test_a_clamped_state_the_low_passed_slip_and_the_loop_telemetry_hold_their_design_ranges():
    """The bias fit's gain part may sit on its clamp, +-bias_gain_max, up to the table's maximum;
    the lock detection's low-passed slip anywhere the two speeds' ranges allow; a loop's P part
    anywhere its gain and the slip's span allow. Sized on the samples alone, more samples of the
    envelope-fine-sensors campaign saturated all three (85, 48 and 808 stores)."""
    import inspect

    from controller import estimator

    src = inspect.getsource(estimator._learn_bias)
    for state, lim in ranges.STATE_CLAMPS.items():
        # the clamp this range stands for, both ways
        assert all(c in src for c in (f'if b1 > p["{lim}"]', f'elif b1 < -p["{lim}"]', f'dw["{state}"] = b1'))
        lo, hi = qformats.FORMATS[f"dw.{state}"][:2]
        top = qformats.FORMATS[f"p.{lim}"][1]
        assert lo <= -top and top <= hi and top == 1.0, state
    # the ratio check's wind-up integral: clamped to twice the gear's allowance, which its
    # format (twice the allowance's measured maximum) holds
    from controller import plausibility

    state, lim = ranges.RATIO_CLAMP
    src = inspect.getsource(plausibility._ratio)
    assert f'cap = lit(r, 2.0) * p["{lim}"][g]' in src and f'dw["{state}"] = clamp(dw["{state}"] + r * p["dt_s"], -cap, cap)' in src
    lo, hi = qformats.FORMATS[f"dw.{state}"][:2]
    top = qformats.FORMATS[f"p.{lim}"][1]
    assert lo <= -top and top <= hi
    # the low-passed slip is the observers' (controller.phases): the slip their ranges and the
    # inputs' allow
    from controller import phases

    assert 'dw["w_e_obs_rad_s"] - dw["w_c_obs_rad_s"]' in inspect.getsource(phases.enter_phase)
    s_lo, s_hi = ranges.slip_range(qformats.FORMATS)
    lo, hi = qformats.FORMATS["dw.slip_lock_rad_s"][:2]
    assert lo <= s_lo and s_hi <= hi
    # the loops' telemetry: a P part is the loop's gain (what its format holds) times an error
    # within the slip's span; the twelve parts share the widest format
    span = s_hi - s_lo
    for row, gain in ranges.LOOP_GAINS.items():
        g = 2.0 ** (31 - qformats.FORMATS[f"p.{gain}"][3])
        lo, hi = qformats.FORMATS[f"y.loop_info.{row}.P"][:2]
        assert lo <= -g * span and g * span <= hi, row


def test_can_signals_hold_the_dbcs_range_and_resolve_its_scale():
    from hil.can.dbc import load_dbc

    matrix = load_dbc()
    cases = {"u.w_e_meas_rad_s": ("PLANT_Speeds", "EngineSpeed"), "u.T_e_est_nm": ("PLANT_Actuation", "EngineTorqueEst"),
             "y.T_e_ref_nm": ("TCU_Command", "EngineTorqueReq"), "y.x_kiss_est_mm": ("TCU_Status", "KissPointEst"),
             "u.pedal": ("DRIVER", "AccelPedal"), "y.T_s_ref_nm": ("TCU_Command", "SyncTorqueReq")}
    for name, (msg, sig_name) in cases.items():
        sig = matrix.messages[msg].message.get_signal_by_name(sig_name)
        lo, hi, storage, frac, src = qformats.FORMATS[name]
        assert lo <= sig.minimum and sig.maximum <= hi and f"DBC {sig_name}" in src, name
        assert 2.0 ** -frac < sig.scale / 1000, name  # the raw integer's LSB is resolved a thousandfold


def test_every_record_field_and_float_parameter_has_a_format():
    names = set(qformats.FORMATS)
    for prefix, dt in (("u", TCU_U), ("dw", TCU_DW), ("y", TCU_Y)):
        for f in dt.names:
            assert any(n == f"{prefix}.{f}" or n.startswith(f"{prefix}.{f}.") for n in names), f"{prefix}.{f}"
    for p in TCU.params:
        if p.dtype is not np.int64:
            assert f"p.{p.name}" in names
    assert set(ranges.INTERMEDIATES) <= names
    # the bias fit's sums are weighted means: its n^2 var(T) is at most T's own variance, far
    # inside an int32 (as sums with forgetting it reached 2^28 at tau_bias_s = 0.3 s, and grew with it)
    lo, hi = qformats.FORMATS["dw.bias_acc.n"][:2]
    assert qformats.FORMATS["int.bias_var"][3] >= 16 and lo == 0.0 and 1.0 <= hi < 2.0


def test_int_bits_hold_the_magnitude_itself():
    # 2^m is just out of reach of m integer bits (its largest value is 2^m - 1 LSB)
    assert [ranges.int_bits(a) for a in (0.0, 0.5, 1.0, 1.5, 2.0, 255.9, 256.0, 1e9)] == \
        [0, 0, 1, 1, 2, 8, 9, math.ceil(math.log2(1e9))]


def test_what_the_records_store_holds_each_signals_range():
    """The formats the fixed-point records really store (their dtypes' titles, as the docs'
    table shows them): each holds its signal's range; a state with guard bits keeps its range's
    integer bits and adds fraction bits; only an array that shares one format is coarser than
    an element's own."""
    from controller.fixedrecords import stored_formats

    stored = stored_formats()
    assert stored.keys() == qformats.FORMATS.keys()
    kinds = {}
    for name, (storage, m, f) in stored.items():
        lo, hi, t_storage, t_frac, _ = qformats.FORMATS[name]
        kinds[storage] = kinds.get(storage, 0) + 1
        if storage == "int":
            assert t_storage == "int", name
            continue
        if storage == "typed":
            assert name.startswith("int."), name
            continue
        assert max(abs(lo), abs(hi)) < 2.0 ** m, name
        if storage == "int64":
            assert (m, f - t_frac) == (31 - t_frac, qformats.GUARD), name
        elif ".loop_info." not in name:
            assert (m, f) == (31 - t_frac, t_frac), name
    assert kinds["int64"] >= 20 and kinds["typed"] == 5, kinds  # int.T_hat_nm, bias_cov, bias_var, inv_tab_index, slip_rad_s
