"""The float32 TCU: float32 records throughout, and no double-precision arithmetic anywhere in
the compiled step (PX4's -Wdouble-promotion, done on the LLVM IR numba produced)."""
from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

from blocks.params import ParamError
from controller.tcu import tcu_reset, tcu_step
from controller.variants import VARIANTS, check_variant, make_variant_records, variant_dtypes, variant_of
from tests.fresh_compile import probe

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# a double operand or result, or a widening from float: what a promotion leaves in the IR
DOUBLE = re.compile(r"\bdouble\b|\bfpext\b")


def native_lines(ir: str, pattern) -> dict:
    """{function: lines matching `pattern`} over the module's native functions (the
    Python-object wrappers numba adds, `cpython.*` / `cfunc.*`, box floats and are not the step)."""
    out = {}
    for body in re.split(r"\n(?=define )", ir):
        if not body.startswith("define"):
            continue
        name = re.search(r"@\"?([^\s(\"]+)", body).group(1)
        if "cpython" in name or "cfunc" in name:
            continue
        hits = [ln.strip() for ln in body.splitlines()[1:] if pattern.search(ln)]
        if hits:
            out[name] = hits
    return out


def double_lines(ir: str) -> dict:
    """{function: lines with double arithmetic} (`native_lines` of DOUBLE)."""
    return native_lines(ir, DOUBLE)


# the LLVM IR of the float64 and the float32 step, compiled afresh (a cached load carries no
# IR), with the step run on each so both specialisations exist
@probe("""
    import json
    from controller.tcu import tcu_reset, tcu_step
    from controller.variants import make_variant_records
    out = {}
    for v in ("float64", "float32"):
        p, dw, u, y = make_variant_records(v)
        tcu_reset(p, dw, y, 2)
        u["inputs_valid"] = 1
        tcu_step(p, dw, u, y)
        out[v] = tcu_step.inspect_llvm(tcu_step.signatures[-1])
    print(json.dumps(out))
""")
def test_float32_step_has_no_double_arithmetic_in_its_compiled_code(fresh_compile):
    ir = json.loads(fresh_compile.stdout)
    f64, f32 = double_lines(ir["float64"]), double_lines(ir["float32"])
    # the check finds doubles where they are: the float64 step is full of them
    assert sum(len(v) for v in f64.values()) > 500
    # the float32 IR is the whole step (callees included) and computes in float
    assert "law_closing" in ir["float32"] and "estimator_step" in ir["float32"]
    assert len(re.findall(r"\bf(?:mul|add|sub|div) float\b", ir["float32"])) > 300
    assert f32 == {}, "double arithmetic in the float32 step:\n" + "\n".join(
        f"{k}: {v[:3]}" for k, v in f32.items())


def test_float32_records_hold_every_float_field_in_float32():
    p, dw, u, y = make_variant_records("float32")
    for rec in (p, dw, u, y):
        kinds = {rec.dtype.fields[n][0].base for n in rec.dtype.names}
        assert np.dtype(np.float64) not in kinds
        assert np.dtype(np.float32) in kinds
    assert variant_of(p) == "float32"
    assert variant_dtypes("float32")[0].names == variant_dtypes("float64")[0].names


def test_float32_parameters_are_the_float64_design_rounded_once():
    p64, *_ = make_variant_records("float64", {"b3_1_s": 70.0})
    p32, *_ = make_variant_records("float32", {"b3_1_s": 70.0})
    for name in ("kp3", "obs_e_g1", "inv_tab_mm", "T_rate_nm_s", "n_sync_max"):
        np.testing.assert_array_equal(p32[name], np.asarray(p64[name]).astype(p32.dtype.fields[name][0].base))


def test_float32_step_follows_float64_open_loop_through_a_shift_start():
    """Same inputs, both variants: the same decisions, commands within float32's resolution."""
    recs = {v: make_variant_records(v) for v in ("float64", "float32")}
    outs = {v: [] for v in recs}
    for v, (p, dw, u, y) in recs.items():
        tcu_reset(p, dw, y, 2)
        for k in range(400):
            u["w_e_meas_rad_s"] = 300.0 + 0.01 * k
            u["w_c_meas_rad_s"] = 300.0 + 0.01 * k
            u["w_w_meas_rad_s"] = (300.0 + 0.01 * k) / p["i_tot"][2]
            u["x_c_meas_mm"] = p["x_full_mm"]
            u["T_e_est_nm"] = 80.0
            u["gear_meas"] = 2
            u["pedal"] = 0.4
            u["gear_request"] = 3 if k >= 100 else 7
            u["inputs_valid"] = 1
            st = tcu_step(p, dw, u, y)
            outs[v].append((st, int(y["phase"]), int(y["gear_cmd"]), float(y["T_e_ref_nm"]), float(y["x_c_ref_mm"])))
    a, b = np.array(outs["float64"]), np.array(outs["float32"])
    np.testing.assert_array_equal(a[:, :3], b[:, :3])
    assert a[:, 1].max() > 0  # the shift did start
    # within 1e-4 of each command's range (torque request 400 N m, bearing 9 mm)
    err = np.abs(b[:, 3:] - a[:, 3:]).max(axis=0) / np.array([400.0, 9.0])
    assert (err < 1e-4).all(), err


def test_unknown_variants_are_refused_with_the_choices():
    assert VARIANTS == ("float64", "float32", "fixed")
    with pytest.raises(ParamError, match="use one of float64, float32, fixed"):
        check_variant("float16")
    assert check_variant("fixed") == "fixed"


def test_the_stale_cache_guard_hashes_module_constants_and_overloads():
    """A cached caller freezes the constants it read (N_INV_TAB from controller.params, a file
    without jitted code) and inlines `lit` (an @overload): both files are in the hash."""
    from pathlib import Path

    from blocks.jit import _jitted_sources

    names = {str(Path(f).relative_to(REPO)) for f in _jitted_sources()}
    assert {"controller/params.py", "controller/precision.py", "blocks/codes.py", "controller/tcu.py"} <= names
