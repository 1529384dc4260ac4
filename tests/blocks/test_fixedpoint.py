"""The fixed-point helpers bit for bit against Python integers (exact rationals): rounding
ties, negative numbers, the int32 saturation corners and their overflow counters, the
division-free quotient and square root. Each helper runs jitted and as plain Python
(`.py_func`)."""
from __future__ import annotations

from fractions import Fraction
from math import floor

import numpy as np
import pytest

from blocks import fixedpoint as fx

MODES = ["jit", "python"]


def fn(name, mode):
    f = getattr(fx, name)
    return f if mode == "jit" else f.py_func


def nearest_up(x: Fraction) -> int:
    """Round to nearest, ties toward +inf: the oracle."""
    return floor(x + Fraction(1, 2))


def ref_shift(x: int, s: int) -> int:
    """Right shifts exact; left shifts exact within int32, else one past its bound."""
    if s >= 1:
        return nearest_up(Fraction(x, 1 << s))
    if s == 0:
        return x
    return max(fx.INT32_MIN - 1, min(fx.INT32_MAX + 1, x * (1 << -s)))


RNG = np.random.default_rng(9)


@pytest.mark.parametrize("mode", MODES)
def test_round_shift_is_round_to_nearest_ties_up_on_any_sign(mode):
    rs = fn("round_shift", mode)
    cases = [(3, 1), (-3, 1), (1, 1), (-1, 1), (5, 2), (-5, 2), (6, 2), (-6, 2), (2, 2), (-2, 2),
             (0, 5), (7, 0), (-7, -3), (fx.INT32_MIN * 2**31, 31), (fx.INT32_MAX * fx.INT32_MAX, 40),
             (2**28, -3), (2**28 - 1, -3), (-2**28, -3), (-2**28 - 1, -3), (2**62, -6), (-2**62, -6)]
    cases += [(int(x), int(s)) for x, s in zip(RNG.integers(-2**61, 2**61, 3000), RNG.integers(-1, 48, 3000))]
    for x, s in cases:
        assert rs(x, s) == ref_shift(x, s), (x, s)
    # the ties, spelled out: -1.5 -> -1, -2.5 -> -2, 1.5 -> 2, 2.5 -> 3
    assert [rs(v, 1) for v in (-3, -5, 3, 5)] == [-1, -2, 2, 3]


@pytest.mark.parametrize("mode", MODES)
def test_sat32_clamps_at_the_int32_corners_and_counts_each_clamp(mode):
    sat = fn("sat32", mode)
    ov = np.zeros(3, np.int64)
    got = [sat(x, ov, 1) for x in (fx.INT32_MAX, fx.INT32_MAX + 1, fx.INT32_MIN, fx.INT32_MIN - 1, 2**62, -2**62, 0)]
    assert got == [fx.INT32_MAX, fx.INT32_MAX, fx.INT32_MIN, fx.INT32_MIN, fx.INT32_MAX, fx.INT32_MIN, 0]
    assert ov.tolist() == [0, 4, 0]


@pytest.mark.parametrize("mode", MODES)
def test_q_mul_is_the_exact_product_rounded_once(mode):
    mul = fn("q_mul", mode)
    corners = [fx.INT32_MIN, fx.INT32_MIN + 1, -1, 0, 1, fx.INT32_MAX]
    cases = [(a, b) for a in corners for b in corners]
    cases += [(int(a), int(b)) for a, b in RNG.integers(fx.INT32_MIN, fx.INT32_MAX, (3000, 2), endpoint=True)]
    for i, (a, b) in enumerate(cases):
        fa, fb, fr = (i % 31, (7 * i) % 31, (3 * i) % 25)
        want = ref_shift(a * b, fa + fb - fr)
        assert mul(a, fa, b, fb, fr) == want, (a, fa, b, fb, fr)
    # int32 x int32 never leaves int64: the largest product is 2^62
    assert mul(fx.INT32_MIN, 0, fx.INT32_MIN, 0, 0) == 2**62


def test_to_q_rounds_to_nearest():
    assert [fx.to_q(v, 2) for v in (0.125, -0.125, 0.375, -0.375, 1.0)] == [1, 0, 2, -1, 4]
    assert fx.to_q(12.0, -2) == 3


@pytest.mark.parametrize("mode", MODES)
def test_bit_length_is_pythons(mode):
    bl = fn("bit_length", mode)
    for x in [0, 1, 2, 3, 2**31 - 1, 2**31, 2**62, 2**63 - 1] + [int(v) for v in RNG.integers(0, 2**62, 2000)]:
        assert bl(x) == x.bit_length(), x


def div_oracle(n: int, d: int) -> int:
    """n / d to nearest, ties toward +inf, one past int32 when beyond it."""
    return max(fx.INT32_MIN - 1, min(fx.INT32_MAX + 1, nearest_up(Fraction(n, d))))


@pytest.mark.parametrize("mode", MODES)
def test_q_div_is_the_exact_quotient_rounded_once_without_a_division(mode):
    div = fn("q_div", mode)
    big = 2**61
    cases = [(0, 1), (1, 1), (-1, 1), (1, 2), (-1, 2), (3, 2), (-3, 2), (5, 2), (-5, 2), (1, 3), (-1, 3),
             (2, 3), (-2, 3), (big, big), (-big, big), (big, 1), (-big, 1), (1, big), (big - 1, big),
             (fx.INT32_MAX, 1), (fx.INT32_MIN, 1), (2 * fx.INT32_MAX + 1, 2), (2 * fx.INT32_MIN - 1, 2),
             (fx.INT32_MAX * 3 + 1, 3), (7 * (2**40) + 2**39, 2**40), (-(7 * (2**40) + 2**39), 2**40)]
    for _ in range(4000):
        d = int(RNG.integers(1, 2 ** int(RNG.integers(1, 62)), endpoint=True))
        n = int(RNG.integers(-big, big, endpoint=True)) >> int(RNG.integers(0, 62))
        cases.append((n, d))
        # exact quotients and ties (q + 1/2) of either sign, at every int32 magnitude
        q = int(RNG.integers(fx.INT32_MIN, fx.INT32_MAX, endpoint=True))
        d2 = 2 * int(RNG.integers(1, 2**28))
        cases += [(q * d2, d2), ((2 * q + 1) * (d2 // 2), d2)]
    for n, d in cases:
        if abs(n) <= big:
            assert div(n, d) == div_oracle(n, d), (n, d)


def test_q_div_and_q_sqrt_compile_to_code_without_a_divide_instruction(tmp_path):
    # compiled afresh in a child process (a cached load carries no IR), callees included
    import json
    import os
    import re
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    code = textwrap.dedent("""
        import json
        import numba
        from blocks import fixedpoint as fx

        @numba.njit  # not blocks.jit's: a function of a -c script has no file to cache into
        def plain(n, d):
            return n // d

        out = {}
        for name, f, args in (("q_div", fx.q_div, (7, 3)), ("q_sqrt", fx.q_sqrt, (40, 4, 2)), ("plain", plain, (7, 2))):
            f(*args)
            out[name] = f.inspect_llvm(f.signatures[0])
        print(json.dumps(out))
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    res = subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[2], env=env,
                         capture_output=True, text=True, timeout=600)
    ir = json.loads(res.stdout)
    divide = re.compile(r"\b(sdiv|udiv|srem|urem|fdiv|frem)\b")
    for name in ("q_div", "q_sqrt"):
        assert len(ir[name]) > 1000 and re.search(r"\bmul\b", ir[name]) and not divide.search(ir[name]), name
    assert "bit_length" in ir["q_div"] and "isqrt_floor" in ir["q_sqrt"]  # the callees are in the text
    assert divide.search(ir["plain"])  # and the scan finds a divide where there is one


@pytest.mark.parametrize("mode", MODES)
def test_q_sqrt_is_the_exact_root_rounded_once(mode):
    from math import isqrt

    sq = fn("q_sqrt", mode)
    isq = fn("isqrt_floor", mode)
    for x in [0, 1, 2, 3, 4, 5, 2**61, 2**62 - 1] + [int(v) >> int(s) for v, s in zip(RNG.integers(0, 2**62, 3000), RNG.integers(0, 62, 3000))]:
        assert isq(x) == isqrt(x), x
    # in formats: x with fx fraction bits, the root with fr; the oracle from exact integers
    for i in range(3000):
        fx_, fr = int(RNG.integers(0, 40)), int(RNG.integers(0, 24))
        x = int(RNG.integers(0, 2**31))
        v = x << (2 * fr - fx_) if 2 * fr >= fx_ else ref_shift(x, fx_ - 2 * fr)
        if v >= 2**62:
            continue
        r = isqrt(v)
        assert sq(x, fx_, fr) == (r + 1 if v - r * r > r else r), (x, fx_, fr)
    # ties cannot happen (sqrt of an integer is never k + 1/2); the rounding boundary, spelled out:
    # v = q^2 + q rounds down, q^2 + q + 1 up
    assert [sq(v, 0, 0) for v in (12, 13, 20, 21)] == [3, 4, 4, 5]
    assert sq(-5, 0, 0) == 0
