"""The plant's parameter table: every out-of-range value is refused with a message naming the
parameter and its range; the paper's values are the ones the table says come from the paper."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from blocks.codes import TICK_S
from blocks.params import ParamError
from plant.params import PLANT, WEAR_CURVES
from plant.plant import make_plant_params

PARAMS = PLANT.params


def _outside(par, side):
    """A value just outside the range of `par` on `side` ('lo' or 'hi'), of the right shape."""
    lo, hi = par.lo, par.hi
    span = hi - lo
    bad = lo - max(0.1 * span, 1.0) if side == "lo" else hi + max(0.1 * span, 1.0)
    if par.dtype is np.int64:
        bad = math.floor(bad) if side == "lo" else math.ceil(bad)
    if par.shape:
        arr = list(par.value)
        arr[len(arr) // 2] = bad  # one bad element is enough
        return tuple(arr)
    return bad


@pytest.mark.parametrize("side", ["lo", "hi"])
@pytest.mark.parametrize("par", PARAMS, ids=[p.name for p in PARAMS])
def test_out_of_range_parameter_is_refused_with_its_name_and_range(par, side):
    value = _outside(par, side)
    with pytest.raises(ParamError) as info:
        make_plant_params(overrides={par.name: value}, where="car.toml: ")
    msg = str(info.value)
    assert msg.startswith(f"car.toml: plant.{par.name} = ")
    assert f"[{par.lo:g}, {par.hi:g}]" in msg
    assert par.unit in msg
    assert "\n" not in msg


def _rk4_h_lambda(values):
    """h |lambda_max| of the RK4 substeps for parameter `values` (the test's own linear model:
    slipping clutch shaft on the halfshaft in every gear, the first-order bearing loop; the
    engine lag is integrated exactly, not by RK4, so it is no pole of theirs)."""
    v = {**PLANT.defaults(), **values}
    lam = [1.0 / v["tau_x_s"]] if v["actuator_model"] == 0 else []
    J_c, J_w, k, b = v["J_c"], v["J_w"], v["k_tw"], v["beta_tw"]
    for ig in v["i_g"]:
        i = ig * v["i_d"]
        A = [[-b / (i * i * J_c), b / (i * J_c), -k / (i * J_c)], [b / (i * J_w), -b / J_w, k / J_w], [1 / i, -1, 0]]
        lam.append(np.max(np.abs(np.linalg.eigvals(np.array(A)))))
    return TICK_S / v["n_substeps"] * max(lam)


RK4_LIMIT = 2.785293563405282  # RK4: |R(z)| < 1 on the negative real axis for |z| below this


@pytest.mark.parametrize("par", PARAMS, ids=[p.name for p in PARAMS])
def test_range_limits_themselves_are_accepted_unless_a_cross_check_refuses_them(par):
    for bound in (par.lo, par.hi):
        value = tuple([bound] * par.shape[0]) if par.shape else bound
        values = {par.name: value}
        x = {n: values.get(n, PLANT.by_name[n].value) for n in ("x_kiss_mm", "x_toe_mm", "x_full_mm")}
        if x["x_kiss_mm"] + x["x_toe_mm"] >= x["x_full_mm"]:
            # a legal value that breaks the curve's geometry: refused by the cross-check, by name
            with pytest.raises(ValueError, match="x_full_mm"):
                make_plant_params(overrides=values)
        elif _rk4_h_lambda(values) >= RK4_LIMIT:
            # a legal value that makes the fixed RK4 substeps unstable: refused, naming them
            with pytest.raises(ValueError, match=r"plant\.n_substeps = .* unstable .*\(n_substeps >= \d+\)"):
                make_plant_params(overrides=values)
        else:
            p = make_plant_params(overrides=values)
            np.testing.assert_array_equal(p[par.name], value)


def test_substeps_too_long_for_the_fastest_pole_are_refused_with_the_needed_count():
    # slipping in 5th: beta_tw / (i^2 J_c) ~ 5700 1/s, so 1 ms needs n_substeps > 2.06
    assert _rk4_h_lambda({"n_substeps": 2}) > RK4_LIMIT > _rk4_h_lambda({"n_substeps": 3})
    with pytest.raises(ValueError) as info:
        make_plant_params(overrides={"n_substeps": 2}, where="my.toml: ")
    msg = str(info.value)
    assert msg.startswith("my.toml: plant.n_substeps = 2") and "gear 5" in msg and msg.endswith("(n_substeps >= 3)")
    make_plant_params(overrides={"n_substeps": 3})
    # the engine lag is no RK4 pole (its exponential is exact): the smallest lags a campaign
    # draws from [0, 0.1] s are accepted with the default substeps, and by either path
    for tau in (1e-6, 1.6e-5, 1e-5):
        make_plant_params(overrides={"tau_e_s": tau})
        make_plant_params(overrides={"tau_e_s": 0.1, "tau_e_cut_s": tau})


def test_non_finite_wrong_shape_unknown_and_non_integer_values_are_refused():
    with pytest.raises(ParamError, match=r"plant\.J_w = nan is not finite"):
        make_plant_params(overrides={"J_w": float("nan")})
    with pytest.raises(ParamError, match=r"plant\.i_g: expected shape \(5,\), got \(4,\)"):
        make_plant_params(overrides={"i_g": (3.0, 2.0, 1.5, 1.0)})
    with pytest.raises(ParamError, match=r"unknown parameter 'J_engine'"):
        make_plant_params(overrides={"J_engine": 0.2})
    with pytest.raises(ParamError, match=r"plant\.n_substeps = 2.5 must be an integer"):
        make_plant_params(overrides={"n_substeps": 2.5})
    with pytest.raises(ValueError, match=r"clutch\.wear = 'd': expected one of a, b, c"):
        make_plant_params(wear="d")


def test_kiss_point_plus_toe_beyond_full_travel_is_refused_naming_both():
    with pytest.raises(ValueError) as info:
        make_plant_params(overrides={"x_kiss_mm": 7.0, "x_toe_mm": 2.5})
    msg = str(info.value)
    assert "x_kiss_mm + x_toe_mm = 9.5 mm" in msg and "x_full_mm = 9 mm" in msg


def test_paper_values_are_labelled_paper_and_the_rest_ours():
    paper = {p.name: p.value for p in PARAMS if p.source == "paper"}
    # Glielmo et al. 2006, Section II-A (FIAT Stilo 2.4)
    assert paper == {
        "J_e": 0.2, "J_c": 0.004, "J_w": 133.0, "i_d": 3.94,
        "i_g": (3.08, 2.23, 1.52, 1.16, 0.91), "beta_tw": 295.0, "k_tw": 6200.0,
    }
    assert all(p.source == "ours" for p in PARAMS if p.name not in paper)


def test_wear_curves_select_kiss_point_and_capacity_and_overrides_win():
    for wear, curve in WEAR_CURVES.items():
        p = make_plant_params(wear=wear)
        assert p["x_kiss_mm"] == curve["x_kiss_mm"] and p["T_c_full_nm"] == curve["T_c_full_nm"]
    p = make_plant_params(wear="c", overrides={"x_kiss_mm": 4.0})
    assert p["x_kiss_mm"] == 4.0 and p["T_c_full_nm"] == WEAR_CURVES["c"]["T_c_full_nm"]


def test_derived_constants_are_filled_from_the_parameters():
    p = make_plant_params(overrides={"grade_pct": 10.0, "n_substeps": 8})
    assert p["h_s"] == p["dt_s"] / 8
    np.testing.assert_allclose(p["i_tot"][1:], np.asarray(p["i_g"]) * p["i_d"], rtol=1e-15)
    alpha = math.atan(0.10)
    assert math.isclose(p["F_grade_n"], p["m_kg"] * 9.81 * math.sin(alpha), rel_tol=1e-15)
    assert p["n_disengage"] == round(p["t_disengage_s"] / p["dt_s"])


def test_the_parameter_table_in_docs_plant_md_is_the_generated_one():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "plant.md").read_text()
    assert PLANT.markdown() in doc


def test_complex_poles_are_held_to_the_largest_left_half_disk_inside_rk4s_region():
    from plant.params import RK4_LEFT_DISK, RK4_REAL_STABILITY, rk4_equivalent_magnitude

    def R(z):
        return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)

    # every point of the left half-disk of radius RK4_LEFT_DISK is stable (|R| <= 1) ...
    r = np.linspace(0.0, RK4_LEFT_DISK, 600)[:, None]
    phi = np.linspace(np.pi / 2, 3 * np.pi / 2, 2001)[None, :]
    assert R(r * np.exp(1j * phi)).max() <= 1.0 + 1e-12
    # ... and a slightly larger one is not: the boundary touches it near 122.7 degrees
    z = RK4_LEFT_DISK * 1.001 * np.exp(1j * np.radians(122.742))
    assert R(z) > 1.0
    assert math.isclose(R(RK4_LEFT_DISK * np.exp(1j * np.radians(122.742))), 1.0, abs_tol=1e-6)
    # real poles keep their magnitude, complex ones are scaled to the real-axis criterion
    lam = np.array([-100.0, -3.0 + 4.0j])
    np.testing.assert_allclose(rk4_equivalent_magnitude(lam), [100.0, 5.0 * RK4_REAL_STABILITY / RK4_LEFT_DISK])


def test_a_scalar_is_checked_as_the_array_path_checks_it_message_for_message():
    """Param.check takes numbers in plain floats (the common case, without numpy's reductions):
    every outcome, accepted or the one-line reason, equals the general path's, at the bounds,
    just past them, non-finite, non-integer and with numpy scalars and bools."""
    from blocks.params import Param

    class AsArray:  # the same value, but not a number: check takes its numpy path
        def __init__(self, v):
            self.v = v

        def __array__(self, dtype=None, copy=None):
            return np.asarray(self.v, dtype=dtype)

        def __repr__(self):
            return repr(self.v)

    def outcome(prm, value):
        try:
            prm.check(value, "t.")
        except ParamError as e:
            return str(e)
        return None

    for prm in (Param("a", 1.0, "s", 0.5, 2.0, "a float"), Param("n", 3, "ticks", 1, 10, "a count", dtype=np.int64),
                Param("z", 0.0, "-", -1.0, 0.0, "a nonpositive one")):
        for v in (prm.lo, prm.hi, prm.lo - 1e-12, prm.hi + 1e-12, math.nextafter(prm.hi, math.inf), 0.0, -0.0, 1,
                  3, 2.5, 10, 11, True, False, math.nan, math.inf, -math.inf, np.float64(1.5), np.float32(0.75),
                  np.int64(4), np.int32(-1), 1e300):
            assert outcome(prm, v) == outcome(prm, AsArray(v)), (prm.name, v)
    assert outcome(Param("n", 3, "ticks", 1, 10, "a count", dtype=np.int64), 2.5) == "t.n = 2.5 must be an integer"
