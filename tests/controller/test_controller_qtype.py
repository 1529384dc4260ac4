"""The fixed-point number type (controller.qtype, issue 9's route 1 as a prototype): operators,
quotients, literals and bounds bit for bit against Python integers and rationals; records that
read Q values and store them rounded and saturated with a per-field overflow count; two laws
of controller.laws compiled unchanged on fixed-point records against float64 over sweeps; the
whole tcu_step from its one source replaying a closed loop's inputs against float64, and its
compiled code free of floating point and division."""
from __future__ import annotations

import json
import re
from fractions import Fraction
from math import floor

import numba
import numpy as np
import pytest
from numba.core.errors import TypingError

from controller import qtype as qt
from blocks.fixedpoint import GUARD, INT32_MAX, INT32_MIN
from controller.fixedrecords import fixed_dtypes
from controller.laws import engine_speed_law, governed_torque_nm
from controller.precision import bound, lit
from controller.qformats import FORMATS
from controller.saturation import clamp
from controller.tcu import TCU_DW, TCU_U, make_tcu_params, tcu_step
from tests.controller.test_controller_float32 import native_lines
from tests.fresh_compile import probe

RNG = np.random.default_rng(90)


def nearest_up(x: Fraction) -> int:
    return floor(x + Fraction(1, 2))


# -- formats of the records -------------------------------------------------------------------

P64 = make_tcu_params()
P_DT, DW_DT, U_DT, Y_DT = fixed_dtypes(P64)  # the rig's (controller.fixedrecords)
PQ = qt.to_fixed(P64, P_DT)


def test_every_parameter_set_gets_the_tables_formats_and_one_they_cannot_hold_is_refused():
    """The formats come from the table alone (a campaign's variants share one compiled step); a
    calibration whose derived constant leaves its measured range x2 is refused by name, not
    saturated."""
    from controller.fixedrecords import to_fixed_records
    from controller.params import ParamError
    from controller.tcu import TCU_Y

    p2 = make_tcu_params({"b3_1_s": 90.0})  # kp3 = b3 J_e: 18, inside Q5's 32
    assert fixed_dtypes(p2) == fixed_dtypes(P64)
    recs = (np.zeros(1, TCU_DW)[0], np.zeros(1, TCU_U)[0], np.zeros(1, TCU_Y)[0])
    assert to_fixed_records(p2, *recs)[0]["kp3"] == round(p2["kp3"] * 2**26)
    with pytest.raises(ParamError, match=r"^my.toml: tcu.kp3 = 90: the fixed-point TCU's derived parameter holds "
                                         r"\|x\| < 2\^5 \(controller/qformats.py"):
        to_fixed_records(make_tcu_params({"b3_1_s": 450.0}), *recs, where="my.toml: ")


def test_every_float_field_of_the_records_has_a_format():
    for fdt, dt in ((P_DT, P64.dtype), (DW_DT, TCU_DW), (U_DT, TCU_U)):
        q = qt.qfields_of(fdt)
        floats = [n for n in dt.names if (dt.fields[n][0].subdtype or (dt.fields[n][0],))[0].kind == "f"]
        assert floats and set(floats) <= set(q)
        assert numba.typeof(np.zeros(1, fdt)[0]).__class__ is qt.QRecord
    # the table's Q9.22, with GUARD more fraction bits in an int64: an integrator
    # (controller.fixedrecords.guard_bits); a state that does not accumulate keeps its int32
    assert qt.qfields_of(DW_DT)["i3"][:2] == (9, 22 + GUARD) and DW_DT.fields["i3"][0] == np.int64
    assert qt.qfields_of(DW_DT)["w_e_ref_rad_s"][:2] == (11, 20 + GUARD)  # the tracker's reference
    frac = FORMATS["dw.T_c_hat_nm"][3]
    assert qt.qfields_of(DW_DT)["T_c_hat_nm"][:2] == (31 - frac, frac) and DW_DT.fields["T_c_hat_nm"][0] == np.int32
    assert qt.qfields_of(DW_DT)["loop_info"][:2] == (17, 14)  # y.loop_info.c3.P's Q17.14 (kp3's format x the slip's span)


# -- operators against Python integers --------------------------------------------------------

OPS_DT = qt.fixed_dtype(np.dtype([("a", "f8"), ("b", "f8"), ("c", "f8"), ("s", "f8"), ("n", "i4")]),
                        {"a": 22, "b": 29, "c": 22, "s": 30})


@numba.njit
def _ops(r, out):
    a, b = r["a"], r["b"]
    out[0] = qt._raw(a + b)
    out[1] = qt._raw(a - b)
    out[2] = qt._raw(a * b)
    out[3] = qt._raw(-a)
    out[4] = qt._raw(abs(b))
    out[5] = qt._raw(min(a, b))
    out[6] = qt._raw(max(a, b))
    out[7] = (a < b) + 2 * (a <= b) + 4 * (a > b) + 8 * (a >= b) + 16 * (a == b) + 32 * (a != b)
    out[8] = qt._raw(a * r["n"])
    out[9] = qt._raw(lit(a, 0.3))  # a literal in its own format
    out[10] = qt._raw(lit(a, r["n"]))
    out[11] = qt._raw((a * b) * (a * b))  # a product of products: each factor rounded to 31 bits
    r["c"] = a * b  # stored rounded to Q9.22 (the product needs Q11), saturated, counted
    r["s"] = a


def _oracle(a, b, n):
    """The same, from Python integers: a Q9.22, b Q2.29 (raws), n an int."""
    fa = 22  # b has 29
    add = a * (1 << 7) + b  # at 29 fraction bits, Q10.29
    prod = a * b  # Q11.51: both already fit 31 bits
    sq = nearest_up(Fraction(prod, 1 << 31))  # Q11.51 narrowed to 31 significant bits: Q11.20
    va, vb = Fraction(a, 1 << fa), Fraction(nearest_up(Fraction(b, 1 << 7)), 1 << fa)  # on a's coarser grid
    cmp = (va < vb) + 2 * (va <= vb) + 4 * (va > vb) + 8 * (va >= vb) + 16 * (va == vb) + 32 * (va != vb)
    c = nearest_up(Fraction(prod, 1 << 29))
    return [add, a * (1 << 7) - b, prod, -a, abs(b), min(a << 7, b), max(a << 7, b), cmp,
            a * n, nearest_up(Fraction(3, 10) * (1 << 32)), n, sq * sq], c


def test_operators_bit_for_bit_against_python_integers():
    corners = [INT32_MIN, INT32_MIN + 1, -1, 0, 1, INT32_MAX, 1 << 21, -(1 << 21), (1 << 28) + 1]
    cases = [(a, b) for a in corners for b in corners] + [tuple(RNG.integers(INT32_MIN, INT32_MAX, 2)) for _ in range(300)]
    slots = qt.overflow_slots(OPS_DT)
    n_over = 0
    for a, b in cases:
        r = np.zeros(1, OPS_DT)[0]
        r["a"], r["b"], r["n"] = a, b, -7
        out = np.zeros(12, np.int64)
        _ops(r, out)
        want, c = _oracle(int(a), int(b), -7)
        # min/max come back at the finer fraction (29 bits) and saturate nothing
        assert [int(v) for v in out] == want, (a, b)
        n_over += c != min(max(c, INT32_MIN), INT32_MAX)
        assert int(r["c"]) == min(max(c, INT32_MIN), INT32_MAX)
        assert int(r["q_overflow"][slots["c"]]) == (c != int(r["c"]))
        # a Q9.22 into a Q1.30 field: saturated outside [-2, 2)
        s = a * (1 << 8)
        assert int(r["s"]) == min(max(s, INT32_MIN), INT32_MAX)
        assert int(r["q_overflow"][slots["s"]]) == (s != int(r["s"]))
    assert n_over > 10  # the corners and large products do overflow the Q9.22 store


def test_ties_round_toward_plus_infinity_on_narrowing():
    r = np.zeros(1, OPS_DT)[0]
    out = np.zeros(12, np.int64)
    for a, want in ((3, 2), (-3, -1), (1, 1), (-1, 0), (5, 3), (-5, -2)):
        r["a"], r["b"] = a, 1 << 28  # a * b = a 2^28 at 51 fraction bits: a / 2 at the store's 22
        _ops(r, out)
        assert int(r["c"]) == want == nearest_up(Fraction(a, 2))


@numba.njit
def _clamp_wide(r):
    return clamp(r["a"] * r["n"], lit(r["a"], -2.0), lit(r["a"], 3.0))


def test_a_clamps_result_carries_its_bounds_integer_bits():
    """a Q9.22 times an int is typed Q40.22; clamped into [-2, 3] (constants Q2.29) it is a
    Q2.22 (precision.within), not the Q40.22 typing joins from the branches, which would leave
    a 31-bit factor of the next product no fraction at all."""
    r = np.zeros(1, OPS_DT)[0]
    for a, n, want in ((3 << 20, 1, 0.75), (1 << 22, 5, 3.0), (-(1 << 22), 7, -2.0), (-(1 << 20), 1, -0.25)):
        r["a"], r["n"] = a, n
        assert _clamp_wide(r) == want
    assert _clamp_wide.nopython_signatures[0].return_type == qt.QType(2, 22)


WIDE_DT = qt.fixed_dtype(np.dtype([("x", "f8"), ("y", "f8")]), {"x": 22, "y": 22}, {"x": GUARD})


@numba.njit
def _double(r):
    r["x"] = r["x"] + r["x"]
    r["y"] = r["x"]


def test_a_guarded_state_is_an_int64_raw_stored_rounded_saturated_and_counted():
    """x: the Q9.22 of the table with GUARD more fraction bits, an int64 (fixedrecords'
    guard_bits); a store beyond its range saturates to it and counts, as an int32 field's does."""
    assert qt.qfields_of(WIDE_DT)["x"][:2] == (9, 22 + GUARD) and WIDE_DT.fields["x"][0] == np.int64
    slots = qt.overflow_slots(WIDE_DT)
    r = np.zeros(1, WIDE_DT)[0]
    r["x"] = qt.raw_for(WIDE_DT, "x", 100.0 + 2.0 ** -30)  # below the int32's 2^-22, kept here
    _double(r)
    assert int(r["x"]) == (200 << 30) + 2 and int(r["y"]) == 200 << 22  # y: rounded to its Q9.22
    big = (1 << (9 + 22 + GUARD)) - 1
    r["x"] = qt.raw_for(WIDE_DT, "x", 400.0)
    _double(r)  # 800 > 2^9: saturated, counted; y saturates at the int32's bound, counted
    assert int(r["x"]) == big and int(r["q_overflow"][slots["x"]]) == 1
    assert int(r["y"]) == INT32_MAX and int(r["q_overflow"][slots["y"]]) == 1
    assert qt.value_of(r, "x") == pytest.approx(512.0)


DIV_DT = qt.fixed_dtype(np.dtype([("a", "f8"), ("b", "f8"), ("c", "f8"), ("g", "f8")]), {"a": 22, "b": 22, "c": 22, "g": 30})


@numba.njit
def _quotients(r):
    q = r["a"] / r["b"]
    r["c"] = q  # divided (fixedpoint.q_div) into the store's Q9.22
    lim = lit(r["a"], 1.5)
    if q > lim:  # the quotient meets a Q1.30 constant: divided into it, then merged with it
        q = lim
    r["g"] = q


def test_a_quotient_is_divided_into_the_format_it_meets_bit_for_bit():
    corners = [INT32_MIN, -5, -1, 0, 1, 3, INT32_MAX, 1 << 20, -(1 << 27)]
    cases = [(a, b) for a in corners for b in corners] + [tuple(RNG.integers(INT32_MIN, INT32_MAX, 2)) for _ in range(300)]
    slots = qt.overflow_slots(DIV_DT)
    sat = 0
    for a, b in cases:
        a, b = int(a), int(b)
        r = np.zeros(1, DIV_DT)[0]
        r["a"], r["b"] = a, b
        _quotients(r)
        # a (2^-22) / b (2^-22) at 2^-22: a 2^22 / b, to nearest, ties up; b = 0: one past int32
        q = nearest_up(Fraction(a << 22, b)) if b else (INT32_MAX + 1 if a >= 0 else INT32_MIN - 1)
        c = min(max(q, INT32_MIN), INT32_MAX)
        assert int(r["c"]) == c, (a, b)
        assert int(r["q_overflow"][slots["c"]]) == (q != c)
        sat += q != c
        g = nearest_up(Fraction(a << 30, b)) if b else (INT32_MAX + 1 if a >= 0 else INT32_MIN - 1)  # at 2^-30
        g = min(max(g, INT32_MIN - 1), INT32_MAX + 1)  # q_div's quotient: one past int32 at most
        g = min(g, 3 << 29)  # min(q, 1.5), q divided into the Q1.30 of 1.5
        assert int(r["g"]) == min(max(g, INT32_MIN), INT32_MAX), (a, b)
    assert sat > 10


def test_a_float_or_a_floor_division_in_fixed_point_is_refused_at_typing():
    @numba.njit
    def with_float(r):
        return r["a"] * 0.5

    @numba.njit
    def with_floor(r):
        return r["a"] // r["b"]

    r = np.zeros(1, OPS_DT)[0]
    with pytest.raises(TypingError, match="a float in the fixed-point step"):
        with_float(r)
    with pytest.raises(TypingError, match="no floor division"):
        with_floor(r)


def test_literals_take_their_own_format_and_bound_narrows_saturating():
    assert [(q.m, q.f) for q in map(qt.const_format, (0.0, 0.5, 1.0, 3.0, 6.0, 1e-9, 1e9, -0.3))] == \
        [(0, 31), (0, 31), (1, 30), (2, 29), (3, 28), (-29, 60), (30, 1), (-1, 32)]

    @numba.njit
    def f(r, n):
        x = bound(r["a"] * lit(r["a"], 1000.0), 3)  # Q9.22 x 1000: declared below 8, saturated
        r["c"] = x
        r["s"] = lit(r["a"], n) * lit(r["a"], 0.25)  # an int: Q16.0, saturated to +-65535
        return qt._raw(x)

    r = np.zeros(1, OPS_DT)[0]
    r["a"] = qt.to_q_raw(0.004, 22)
    f(r, 70000)
    assert qt.value_of(r, "c") == qt.value_of(r, "a") * 1000  # exact: 1000 is a Q10.21
    assert qt.value_of(r, "s") == pytest.approx(1.999999999)  # 65535 / 4 into Q1.30: saturated, counted
    assert r["q_overflow"][qt.overflow_slots(OPS_DT)["s"]] == 1
    r["a"] = qt.to_q_raw(0.5, 22)
    f(r, 3)
    assert qt.value_of(r, "c") == pytest.approx(8.0 - 2.0 ** -22, abs=1e-6)  # saturated at the bound
    assert qt.value_of(r, "s") == 0.75


VEC_DT = qt.fixed_dtype(np.dtype([("v", "f8", (3,)), ("x", "f8")]), {"v": [30, 20, 8], "x": 22})


@numba.njit
def _vec(r, i):
    v = r["v"]
    v[0] = v[0] + r["x"]  # Q1.30 + Q9.22: stored back at 30 bits, saturated
    v[1] = v[1] * r["x"]  # Q11.20 x Q9.22, rounded to 20 bits
    v[i] = r["x"]  # a run-time index: the element's own format
    return qt._raw(v[2])


def test_array_elements_with_their_own_formats_bit_for_bit():
    for a, b, c, x in ((1 << 28, 3 << 19, 5, 3 << 21), (-(1 << 29), -(7 << 20), -1, -(1 << 20)), (INT32_MAX, 1, 0, 1 << 22)):
        for i in (0, 1, 2):
            r = np.zeros(1, VEC_DT)[0]
            r["v"] = [a, b, c]
            r["x"] = x
            got = _vec(r, i)
            want = [min(max(a + (x << 8), INT32_MIN), INT32_MAX), nearest_up(Fraction(b * x, 1 << 22)), c]
            want[i] = [x << 8, nearest_up(Fraction(x, 1 << 2)), nearest_up(Fraction(x, 1 << 14))][i]
            stores = [a + (x << 8), nearest_up(Fraction(b * x, 1 << 22)), want[i]]
            want = [min(max(w, INT32_MIN), INT32_MAX) for w in want]
            assert [int(w) for w in r["v"]] == want, (a, b, c, x, i)
            assert got == want[2]
            # every clamped element store counted in the field's one slot
            clamps = sum(not INT32_MIN <= w <= INT32_MAX for w in stores)
            assert r["q_overflow"][qt.overflow_slots(VEC_DT)["v"]] == clamps, (a, b, c, x, i)
    np.testing.assert_allclose(qt.value_of(r, "v"), np.array(r["v"], float) * [2.0 ** -30, 2.0 ** -20, 2.0 ** -8])


GVEC_DT = qt.fixed_dtype(np.dtype([("v", "f8", (3,)), ("x", "f8")]), {"v": [30, 20, 8], "x": 22}, {"v": GUARD})


def test_array_elements_with_guard_bits_are_int64_raws_bit_for_bit():
    """The same array with GUARD more fraction bits per element (the bias fit's five means,
    fixedrecords.guard_bits): int64 elements in Q1.38 / Q11.28 / Q23.16, each store rounded to
    its element's format and saturated to that format's range (m + f = 31 + GUARD bits), every
    clamp counted in the field's one slot."""
    assert qt.qfields_of(GVEC_DT)["v"][3] == ((1, 30 + GUARD), (11, 20 + GUARD), (23, 8 + GUARD))
    assert GVEC_DT.fields["v"][0].base == np.int64
    top = (1 << (31 + GUARD)) - 1
    for a, b, c, x in ((1 << 36, 3 << 27, 5, 3 << 21), (-(1 << 37), -(7 << 28), -1, -(1 << 20)), (top, 1, 0, 1 << 22)):
        for i in (0, 1, 2):
            r = np.zeros(1, GVEC_DT)[0]
            r["v"] = [a, b, c]
            r["x"] = x
            got = _vec(r, i)
            # the product takes the int64 element narrowed to 31 significant bits (Q11.20), as
            # every product of a guarded state does: int64 products of 31-bit factors
            stores = [a + (x << 16), nearest_up(Fraction(nearest_up(Fraction(b, 1 << GUARD)) * x, 1 << (22 - GUARD)))]
            stores.append([x << 16, x << 6, nearest_up(Fraction(x, 1 << 6))][i])
            want = [stores[0], stores[1], c]
            want[i] = stores[2]
            want = [min(max(w, -top), top) for w in want]
            assert [int(w) for w in r["v"]] == want, (a, b, c, x, i)
            assert got == want[2]
            clamps = sum(not -top <= w <= top for w in stores)
            assert r["q_overflow"][qt.overflow_slots(GVEC_DT)["v"]] == clamps, (a, b, c, x, i)
    np.testing.assert_allclose(qt.value_of(r, "v"), np.array(r["v"], float) * [2.0 ** -38, 2.0 ** -28, 2.0 ** -16])
    # made from float values as the records are: rounded to nearest, saturated to the format
    f = qt.to_fixed(np.array([((0.5 + 2.0 ** -40, 1000.0, -1e9), 1.0)], [("v", "f8", (3,)), ("x", "f8")])[0], GVEC_DT)
    assert [int(w) for w in f["v"]] == [1 << 37, 1000 << 28, -top]


ARR_DT = qt.fixed_dtype(np.dtype([("m", "f8", (2, 3)), ("x", "f8")]), {"m": 20, "x": 22})


@numba.njit
def _arr(r, i, j):
    m = r["m"]
    m[i, j] = m[i, j] + r["x"] * r["x"]  # Q11.20 + Q18.44: stored rounded at 20 bits, saturated
    m[0, 0] = 0.25  # a float constant, converted
    return qt._raw(m[1, 2])


def test_array_elements_of_one_format_bit_for_bit_and_counted():
    slot = qt.overflow_slots(ARR_DT)["m"]
    r = np.zeros(1, ARR_DT)[0]
    for start, x, (i, j) in ((5 << 20, 3 << 21, (1, 2)), (-(1 << 29), -(1 << 22), (0, 1)), (INT32_MAX - 7, 1 << 22, (1, 0))):
        r["m"][i, j] = start
        r["x"] = x
        n0 = int(r["q_overflow"][slot])
        _arr(r, i, j)
        want = start + nearest_up(Fraction(x * x, 1 << 24))
        assert int(r["m"][i, j]) == min(max(want, INT32_MIN), INT32_MAX)
        assert int(r["q_overflow"][slot]) - n0 == int(not INT32_MIN <= want <= INT32_MAX)
        assert int(r["m"][0, 0]) == 1 << 18
    assert int(r["q_overflow"][slot]) == 1  # the last one, INT32_MAX - 7 + 1.0: clamped once


# -- two laws of controller.laws, unchanged ---------------------------------------------------

@numba.njit
def engine_tick(p, dw):
    """How _engine_tracking calls the law: inputs from the state record, output into it."""
    dw["T_e_ref_nm"] = engine_speed_law(p, dw, dw["w_e_obs_rad_s"], dw["w_e_ref_rad_s"], dw["dw_e_ref_rad_s2"], dw["entry"])


@numba.njit
def governor_tick(p, dw, u):
    dw["T_c_ref_nm"] = governed_torque_nm(p, dw["w_e_obs_rad_s"], u["pedal"])


def _range(name):
    lo, hi = FORMATS[name][:2]
    return lo, hi


def _random_state(n):
    """n states within the table's ranges (the law's inputs and the states it reads)."""
    keys = {"w_e_obs_rad_s": "dw.w_e_obs_rad_s", "w_e_ref_rad_s": "dw.w_e_ref_rad_s", "dw_e_ref_rad_s2": "dw.dw_e_ref_rad_s2",
            "T_c_hat_nm": "dw.T_c_hat_nm", "T_e_ref_nm": "dw.T_e_ref_nm", "i3": "dw.i3"}
    out = []
    for _ in range(n):
        d = {k: RNG.uniform(*_range(v)) for k, v in keys.items()}
        d["w_e_ref_rad_s"] = d["w_e_obs_rad_s"] + RNG.uniform(-60.0, 60.0) * RNG.choice([0.01, 0.1, 1.0])  # near, as it runs
        d["entry"] = int(RNG.random() < 0.3)
        out.append(d)
    return out


def _both(state):
    """(float64 dw, fixed dw) holding the same (quantised) state."""
    dq = np.zeros(1, DW_DT)[0]
    for k, v in state.items():
        dq[k] = v if k == "entry" else qt.raw_for(DW_DT, k, v)
    d64 = np.zeros(1, TCU_DW)[0]
    for k in state:
        d64[k] = qt.value_of(dq, k)
    return d64, dq


def test_engine_speed_law_in_fixed_point_follows_float64_over_a_sweep():
    errs = {"T_e_ref_nm": [], "i3": [], "loop_info": []}
    limited = 0
    for state in _random_state(3000):
        d64, dq = _both(state)
        engine_tick(P64, d64)
        engine_tick(PQ, dq)
        for k in ("T_e_ref_nm", "i3"):
            errs[k].append(abs(qt.value_of(dq, k) - d64[k]))
        errs["loop_info"].append(np.abs(qt.value_of(dq, "loop_info")[0] - d64["loop_info"][0]))
        limited += d64["loop_info"][0, 3] != 0
        assert (dq["q_overflow"] == 0).all()
    span_T = P64["T_e_max_nm"] - P64["T_e_min_nm"]
    e_T = max(errs["T_e_ref_nm"]) / span_T
    e_i = max(errs["i3"]) / (2 * P64["i3_lim"])
    e_li = np.max(errs["loop_info"], axis=0)
    print(f"engine_speed_law: max |err| / range: T_e_ref {e_T:.2e}, i3 {e_i:.2e}; loop_info P/I/FF {e_li[:3]}")
    assert 100 < limited < 2900  # the sweep exercises both sides of the saturations
    assert e_T < 1e-6 and e_i < 1e-6
    assert (e_li[:3] < 1e-3).all()
    assert e_li[3] == 0  # the limit flag is the same decision


def test_engine_speed_law_in_fixed_point_carries_its_integrator_like_float64():
    """3000 ticks with each variant carrying its own integrator and torque request: a speed
    reference ramp and a disturbance, the engine a first-order model driven by the request."""
    d64 = np.zeros(1, TCU_DW)[0]
    dq = np.zeros(1, DW_DT)[0]
    w = 100.0
    err = 0.0
    dt = float(P64["dt_s"])
    for k in range(3000):
        w_ref = 100.0 + min(k, 1000) * 0.3
        for d, fixed in ((d64, False), (dq, True)):
            st = {"w_e_obs_rad_s": w, "w_e_ref_rad_s": w_ref, "dw_e_ref_rad_s2": 300.0 if k < 1000 else 0.0,
                  "T_c_hat_nm": 40.0 + 30.0 * np.sin(k / 200.0), "entry": int(k == 0)}
            for name, v in st.items():
                d[name] = v if (name == "entry" or not fixed) else qt.raw_for(DW_DT, name, v)
        engine_tick(P64, d64)
        engine_tick(PQ, dq)
        T = float(d64["T_e_ref_nm"])
        err = max(err, abs(qt.value_of(dq, "T_e_ref_nm") - T))
        w += dt * (T - (40.0 + 30.0 * np.sin(k / 200.0)) - 0.05 * w) / float(P64["J_e"])
    span = P64["T_e_max_nm"] - P64["T_e_min_nm"]
    print(f"engine_speed_law closed on a model, 3000 ticks: max |T_e_ref err| {err:.3g} N m = {err / span:.2e} of range")
    assert abs(w - (100.0 + 300.0)) < 5.0  # the loop does track its reference
    # the integrator's increments are rounded every tick (e narrowed to 2^-19 rad/s in ki3_dt e):
    # 0.25 mN m after 3000 ticks, well below the CAN torque request's 0.01 N m
    assert err / span < 1e-5


def test_governed_torque_in_fixed_point_follows_float64():
    errs = []
    u64, uq = np.zeros(1, TCU_U)[0], np.zeros(1, U_DT)[0]
    fu = qt.qfields_of(U_DT)["pedal"][1]
    for w in np.linspace(0.0, 1385.0, 277):
        for pedal in np.linspace(0.0, 1.2, 25):
            _, dq = _both({"w_e_obs_rad_s": w})
            d64 = np.zeros(1, TCU_DW)[0]
            d64["w_e_obs_rad_s"] = qt.value_of(dq, "w_e_obs_rad_s")
            uq["pedal"] = qt.to_q_raw(pedal, fu)
            u64["pedal"] = qt.value_of(uq, "pedal")
            governor_tick(P64, d64, u64)
            governor_tick(PQ, dq, uq)
            errs.append(abs(qt.value_of(dq, "T_c_ref_nm") - d64["T_c_ref_nm"]))
    e = max(errs) / (P64["T_e_max_nm"] - P64["T_e_min_nm"])
    print(f"governed_torque_nm: max |err| / range {e:.2e}")
    assert e < 1e-6


# -- the whole step ----------------------------------------------------------------------------

def fixed_tcu(p64):
    """The fixed-point records of a TCU whose float64 parameters are `p64`."""
    p_dt, dw_dt, u_dt, y_dt = fixed_dtypes(p64)
    return qt.to_fixed(p64, p_dt), dw_dt, u_dt, y_dt


OUTPUTS = ("T_e_ref_nm", "x_c_ref_mm", "T_s_ref_nm", "T_c_ref_nm", "w_e_ref_rad_s", "w_c_ref_rad_s", "T_c_hat_nm")


def replay(name):
    """Open-loop replay of scenario `name`: the inputs the float64 TCU saw in its closed loop,
    quantised to their formats, into the float64 and the fixed-point tcu_step (the same
    source). ({output: max |fixed - float64| / its range}, phases (ticks x 2), overflows)."""
    from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_ticks
    from hil.sim.rig import build_rig
    from hil.sim.scenario import load_scenario

    rig = build_rig(load_scenario(name))
    args, ts = loop_args(rig), rig.tcu
    p64, d64, y64 = ts.tcu_p.copy(), ts.tcu_dw.copy(), ts.tcu_y.copy()
    us = np.zeros(rig.n_ticks, TCU_U)
    for k in range(rig.n_ticks):
        run_ticks(*args, k, 1, DRIVER_PERIOD_TICKS)
        us[k] = ts.tcu_u
    pq, dw_dt, u_dt, y_dt = fixed_tcu(p64)
    dq, yq = qt.to_fixed(d64, dw_dt), qt.to_fixed(y64, y_dt)
    uq, u64 = np.zeros(1, u_dt)[0], np.zeros(1, TCU_U)[0]
    qf = qt.qfields_of(u_dt)
    out = np.zeros((rig.n_ticks, 2, len(OUTPUTS)))
    phase = np.zeros((rig.n_ticks, 2), int)
    for k in range(rig.n_ticks):
        for f in TCU_U.names:
            uq[f] = qt.to_q_raw(us[k][f], qf[f][1]) if f in qf else us[k][f]
            u64[f] = qt.value_of(uq, f)
        tcu_step(p64, d64, u64, y64)
        tcu_step(pq, dq, uq, yq)
        out[k, 0] = [y64[o] for o in OUTPUTS]
        out[k, 1] = [qt.value_of(yq, o) for o in OUTPUTS]
        phase[k] = y64["phase"], yq["phase"]
    span = np.array([FORMATS["y." + o][1] - FORMATS["y." + o][0] for o in OUTPUTS])
    err = np.abs(out[:, 1] - out[:, 0]).max(axis=0) / span
    return dict(zip(OUTPUTS, err)), phase, int(dq["q_overflow"].sum() + yq["q_overflow"].sum())


def test_fixed_point_tcu_step_replays_an_upshift_like_float64():
    """upshift-2-3 replayed open loop: the same phase on every tick, each output within 2e-4 of
    its range (measured: the engine's request 1.1e-4, its lag's lead amplifying the rounding of
    the lag model, controller.engine_lag; every other output below 6e-6), no overflow."""
    err, phase, overflows = replay("upshift-2-3")
    print("upshift-2-3 replay, max |fixed - float64| / range:", {k: float(f"{v:.3g}") for k, v in err.items()})
    assert set(phase[:, 0]) >= {0, 1, 2, 3, 4}  # every phase of a shift ran
    np.testing.assert_array_equal(phase[:, 1], phase[:, 0])
    assert max(err.values()) < 2e-4, err
    assert overflows == 0


def closed_loop(name):
    """Scenario `name` closed loop with the fixed-point TCU against the float64 plant (the rig's
    loop, `amt-hil sim --tcu fixed`), back to back with the float64 TCU
    (hil.formats.backtoback.compare), and the overflow count."""
    from controller.fixedrecords import overflow_counts
    from hil.formats.backtoback import compare
    from hil.sim.cosim import run_rig, simulate
    from hil.sim.rig import build_rig
    from hil.sim.scenario import load_scenario

    sc = load_scenario(name)
    ref = simulate(sc).signals
    rig = build_rig(sc, tcu_variant="fixed")
    got = run_rig(rig).signals
    ts = rig.tcu
    return compare(ref, got), overflow_counts({"dw": ts.tcu_dw, "u": ts.tcu_u, "y": ts.tcu_y})["total"]


def test_fixed_point_tcu_closes_the_loop_like_float64():
    """upshift-2-3 closed loop, the fixed-point tcu_step against the float64 plant, back to back
    with the float64 TCU on issue 9's bounds (hil.formats.backtoback): transitions within one
    tick, duration and energy within 1 %, lock-up slip acceleration within 1 rad/s^2, jerk
    peak within 2 %; and no overflow in any signal."""
    res, overflows = closed_loop("upshift-2-3")
    print("upshift-2-3 closed loop, fixed point against float64:", res)
    assert res["broken"] == [] and res["n_shifts"] == 1 and res["phase_sequence_equal"]
    assert res["transition_ticks_max"] == 0  # measured: every transition on the same tick
    assert overflows == 0


# measured (docs/controller.md 10.3): these missed issue 9's bounds before the clamps carried
# their bounds' formats and the accumulating states their guard bits (a transition 3 and 5
# ticks off, slip acceleration at lock-up 83 and 7.6 rad/s^2 off, duration 2.8 %)
NOW_MET = {"robust-estimate": 0.5, "robust-lag-noise": 0.1}  # slip acceleration bound, rad/s^2 (measured 0.16, 0.028)


@pytest.mark.parametrize("name", sorted(NOW_MET))
def test_fixed_point_tcu_lands_the_lock_up_like_float64(name):
    res, overflows = closed_loop(name)
    print(name, "closed loop, fixed point against float64:", res)
    assert res["broken"] == [] and res["phase_sequence_equal"] and overflows == 0
    # measured: robust-estimate's lock-up on float64's tick, robust-lag-noise's a tick later
    # since the bias fit keeps bounded means (duration 0.057 % apart), on it before
    assert res["transition_ticks_max"] <= 1
    assert res["slip_accel_abs_rad_s2"] < NOW_MET[name]
    # measured energy 7.4e-4 and 1.9e-4 apart (the lag's lead moves the slipping engine's torque)
    assert res["duration_rel"] < 1e-3 and res["energy_rel"] < 1e-3 and res["jerk_rel"] < 1e-4


# -- the compiled code --------------------------------------------------------------------------

FLOAT_IR = re.compile(r"\b(?:double|float|half|fadd|fsub|fmul|fdiv|frem|fcmp|fneg|fpext|fptrunc|fptosi|fptoui|sitofp|uitofp)\b")
DIV_IR = re.compile(r"\b(?:sdiv|udiv|srem|urem)\b")


@probe("""
    import json
    import numpy as np
    from tests.controller.test_controller_qtype import P64, PQ, DW_DT, engine_tick, governor_tick, U_DT, fixed_tcu
    from controller.tcu import TCU_DW, TCU_U, tcu_step
    out = {}
    pq, dw_dt, u_dt, y_dt = fixed_tcu(P64)
    tcu_step(pq, np.zeros(1, dw_dt)[0], np.zeros(1, u_dt)[0], np.zeros(1, y_dt)[0])
    out["step"] = tcu_step.inspect_llvm(tcu_step.signatures[-1])
    for name, p, dw, u in (("float64", P64, np.zeros(1, TCU_DW)[0], np.zeros(1, TCU_U)[0]),
                           ("fixed", PQ, np.zeros(1, DW_DT)[0], np.zeros(1, U_DT)[0])):
        engine_tick(p, dw)
        governor_tick(p, dw, u)
        out[name] = [engine_tick.inspect_llvm(engine_tick.signatures[-1]),
                     governor_tick.inspect_llvm(governor_tick.signatures[-1])]
    print(json.dumps(out))
""")
def test_fixed_point_laws_and_step_compile_to_integer_code_only(fresh_compile):
    ir = json.loads(fresh_compile.stdout.strip().splitlines()[-1])
    for f64, fixed in zip(ir["float64"], ir["fixed"]):
        assert sum(len(v) for v in native_lines(f64, FLOAT_IR).values()) > 10  # the check sees floats
        assert "engine_speed_law" in ir["fixed"][0] and "governed_torque_nm" in ir["fixed"][1]
        assert len(re.findall(r"\b(?:mul|add|sub)(?: nsw| nuw)* i64\b", fixed)) > 10
        bad = native_lines(fixed, FLOAT_IR)
        assert bad == {}, "floating point in the fixed-point law:\n" + "\n".join(f"{k}: {v[:3]}" for k, v in bad.items())
        assert native_lines(fixed, DIV_IR) == {}
    # the whole fixed-point step (every phase's law, the estimator with its bias fit's two
    # quotients, the slip landing's square root, the inverse clutch table): integers only
    step = ir["step"]
    assert all(f in step for f in ("law_closing", "law_synchronization", "estimator_step", "q_div", "q_sqrt"))
    assert len(step.splitlines()) > 5000
    bad = native_lines(step, FLOAT_IR)
    assert bad == {}, "floating point in the fixed-point step:\n" + "\n".join(f"{k}: {v[:3]}" for k, v in bad.items())
    assert native_lines(step, DIV_IR) == {}


# the figures of docs/controller.md 10.3 over the distinct built-in scenarios (the fault-*
# ones run the in-process loop of upshift-2-3: their faults are on the bus):
#   python -m tests.controller.test_controller_qtype
DISTINCT = ("downshift-5-4", "launch", "robust-downshift", "robust-estimate", "robust-kiss", "robust-lag-noise",
            "robust-launch-hill", "upshift-2-3", "upshift-2-3-high-wear", "upshifts")

if __name__ == "__main__":
    for name in DISTINCT:
        err, phase, ovf = replay(name)
        res, ovf2 = closed_loop(name)
        print(f"{name}: open loop: phases equal {np.array_equal(phase[:, 0], phase[:, 1])}, overflows {ovf}, "
              + ", ".join(f"{k} {v:.2e}" for k, v in err.items()))
        print(f"{' ' * len(name)}  closed loop: broken {res['broken']}, transitions off by {res['transition_ticks_max']} ticks, "
              f"energy {res['energy_rel']:.2e}, slip accel {res['slip_accel_abs_rad_s2']:.3g} rad/s^2, "
              f"jerk {res['jerk_rel']:.2e}, overflows {ovf2}", flush=True)

