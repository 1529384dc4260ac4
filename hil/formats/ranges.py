"""Range instrumentation of the float64 TCU and the Q formats proposed from it (issue 9), as
MathWorks' Fixed-Point Designer does it: log the min and max of every signal over the runs,
add the design ranges, propose a format per signal with a stated margin.

- `measure(scenarios)`: the closed loop of each scenario is stepped tick by tick (the same
  compiled `run_ticks` as `amt-hil sim`), and after every tick the TCU's inputs, states and
  outputs are logged; `measured` is {name: (min, max)} over all runs, for every field (array
  fields per row where the rows are different quantities: loop_info per loop and part, the
  bias fit's five weighted means), plus intermediates the laws form from them (`INTERMEDIATES`: the
  inverse clutch table's index, the slip and its error, the bias fit's variance product), and
  the derived parameters (`tcu_init`'s constants: gains times the tick, reciprocals, per-gear
  inertias) of each run's parameter set, an array as one quantity.
- `propose(measured)`: per signal a range, the measured one widened by `MARGIN` around zero,
  joined with the design range where there is one (the DBC's range of a CAN signal, the
  parameter table's [lo, hi] of a parameter, a PI integrator's clamp and a clamped state's
  (`STATE_CLAMPS`), the speeds' range for the lock detection's low-passed slip and for the
  loops' telemetry (a P part: a gain's format times the slip's span), the bound of
  each of the bias fit's means by what it averages, `_bias_means`; a derived parameter has
  only its measured range: a parameter set whose derived constant leaves its format is refused
  when the fixed-point records are made, controller.fixedrecords); its Q format has the integer bits that range
  needs and the rest of an int32's 31 bits as fraction. Integer fields stay integers.
- `qformats_source(formats)`: controller/qformats.py, the table the fixed-point code reads (and
  docs/controller.md shows beside the formats the records store,
  `controller.fixedrecords.signal_table`), regenerated with `python -m hil.formats.ranges --write`.

The samples are every built-in scenario and the first `N_CAMPAIGN` variants of the envelope
campaign (all nine bases).
"""
from __future__ import annotations

import math

import numpy as np

from blocks.fixedpoint import GUARD
from controller.fixedrecords import BIAS_SUMS, MARGIN, int_bits
from controller.params import TCU
from controller.tcu import TCU_DW, TCU_U, TCU_Y

N_CAMPAIGN = 18
LOOP_ROWS = ("c3", "slip", "sync")
LOOP_COLS = ("P", "I", "FF", "limit")
# what carries each CAN signal's range onto a record field (hil.can.interface binds the fields)
CAN_FIELDS = {"u": ("PLANT_Speeds", "PLANT_Actuation", "DRIVER"), "y": ("TCU_Command", "TCU_Status")}
# states that are copies of a CAN output (same quantity, same range)
DW_AS_Y = ("T_e_ref_nm", "x_c_ref_mm", "T_s_ref_nm", "x_kiss_est_mm")
INTEGRATORS = ("i3", "i_land_nm", "a_e_dist_rad_s2", "a_c_dist_rad_s2", "a_w_obs_rad_s2")
# the PI integrators that controller.laws clamps, and the limit each is clamped to
INTEGRATOR_CLAMPS = {"i3": "i3_lim", "i_land_nm": "T_c_band_nm"}
FILTERS = ("w_e_obs_rad_s", "w_c_obs_rad_s", "w_w_obs_rad_s", "x_c_lp_mm", "slip_lock_rad_s", "bias_acc")
# states the TCU clamps to +-a parameter (the bias fit's gain part, controller.estimator)
STATE_CLAMPS = {"bias1": "bias_gain_max"}
# the ratio check's wind-up integral, clamped to +-twice its allowance of the gear
# (controller.plausibility), and that allowance, a derived parameter whose format holds twice
# its measured range
RATIO_CLAMP = ("pl_ratio_phi_rad", "phi_ratio_max_rad")
# each loop's proportional gain (controller.laws: loop_info's P part is that gain times the error;
# the clutch torque and synchronizer rows report a correction and nothing: controller.closing,
# controller.synchro)
LOOP_GAINS = {"c3": "kp3"}


def _columns(prefix, rec_dtype):
    """(name, field, index or None) of every logged column of a record dtype."""
    out = []
    for f in rec_dtype.names:
        sub = rec_dtype.fields[f][0]
        if sub.shape == (3, 4):
            out += [(f"{prefix}.{f}.{LOOP_ROWS[r]}.{LOOP_COLS[c]}", f, (r, c)) for r in range(3) for c in range(4)]
        elif f == "bias_acc":
            out += [(f"{prefix}.{f}.{BIAS_SUMS[i]}", f, (i,)) for i in range(len(BIAS_SUMS))]
        else:
            out.append((f"{prefix}.{f}", f, None))  # a buffer (kiss_buf) as one quantity
    return out


def _col(log, field, idx):
    v = log[field]
    if idx is None:
        return v.reshape(len(v), -1)
    return v[(slice(None), *idx)][:, None]


INTERMEDIATES = {
    "int.T_hat_nm": "the engine's torque as the TCU believes it, T_e_est - bias (opening, closing)",
    "int.inv_tab_index": "the inverse clutch table's index with its fraction, T_c_ref * inv_dT_tab (closing)",
    "int.slip_rad_s": "observed slip w_e - w_c",
    "int.bias_var": "the bias fit's n^2 var(T) = n sum_T2 - sum_T^2 (N m)^2",
    "int.bias_cov": "the bias fit's n sum_Td - sum_T sum_d (N m)^2",
}


def _intermediates(p, u, dw):
    acc = dw["bias_acc"]
    slip = dw["w_e_obs_rad_s"] - dw["w_c_obs_rad_s"]
    return {
        "int.T_hat_nm": u["T_e_est_nm"] - dw["bias_nm"],
        "int.inv_tab_index": np.clip(dw["T_c_ref_nm"] * p["inv_dT_tab"], 0.0, None),
        "int.slip_rad_s": slip,
        "int.bias_var": acc[:, 2] * acc[:, 0] - acc[:, 1] ** 2,
        "int.bias_cov": acc[:, 0] * acc[:, 4] - acc[:, 1] * acc[:, 3],
    }


def run_logged(scenario):
    """(p, u log, dw log, y log) of one closed-loop run of the float64 TCU."""
    from hil.sim.cosim import DRIVER_PERIOD_TICKS, loop_args, run_ticks
    from hil.sim.rig import build_rig

    rig = build_rig(scenario)
    ts, n = rig.tcu, rig.n_ticks
    logs = {k: np.zeros(n, d) for k, d in (("u", TCU_U), ("dw", TCU_DW), ("y", TCU_Y))}
    args = loop_args(rig)
    for k in range(n):
        run_ticks(*args, k, 1, DRIVER_PERIOD_TICKS)
        logs["u"][k] = ts.tcu_u
        logs["dw"][k] = ts.tcu_dw
        logs["y"][k] = ts.tcu_y
    return ts.tcu_p, logs["u"], logs["dw"], logs["y"]


def sample_scenarios():
    """{name: Scenario}: every built-in and the first N_CAMPAIGN envelope variants."""
    from hil.campaigns.design import design_columns, noise_seeds
    from hil.campaigns.spec import load_campaign
    from hil.campaigns.variants import variant_scenario
    from hil.sim.scenario import builtin_names, load_scenario

    out = {n: load_scenario(n) for n in builtin_names()}
    c = load_campaign("envelope")
    cols = design_columns(c)
    seeds = noise_seeds(c.seed, 0, N_CAMPAIGN)
    for i in range(N_CAMPAIGN):
        out[f"envelope-{i}"] = variant_scenario(c, i % len(c.bases), {k: v[i] for k, v in cols.items()}, int(seeds[i]), i)
    return out


def measure(scenarios) -> dict:
    """{signal: (min, max)} over every tick of every scenario's run (float64 TCU), and of each
    run's derived parameters (`p.*`)."""
    cols = [("u", c) for c in _columns("u", TCU_U)] + [("dw", c) for c in _columns("dw", TCU_DW)] + \
        [("y", c) for c in _columns("y", TCU_Y)]
    lo, hi = {}, {}

    def fold(name, v):
        v = np.asarray(v, dtype=np.float64)
        a, b = float(np.nanmin(v)), float(np.nanmax(v))
        lo[name] = min(lo.get(name, a), a)
        hi[name] = max(hi.get(name, b), b)

    derived = derived_parameters()
    for sc in scenarios.values():
        p, u, dw, y = run_logged(sc)
        for name in derived:
            fold(f"p.{name}", p[name])
        logs = {"u": u, "dw": dw, "y": y}
        for rec, (name, field, idx) in cols:
            fold(name, _col(logs[rec], field, idx))
        for name, v in _intermediates(p, u, dw).items():
            fold(name, v)
    return {k: (lo[k], hi[k]) for k in lo}


def derived_parameters() -> tuple[str, ...]:
    """The float fields of the TCU's parameter record that `tcu_init` derives (not in the
    parameter table)."""
    return tuple(n for n, t, _ in TCU.derived if np.dtype(t).kind == "f")


def _dbc_ranges() -> dict:
    """{record name: (lo, hi, 'DBC Signal', scale)} of the record fields CAN signals carry."""
    from hil.can.dbc import load_dbc
    from hil.can.interface import INTERFACE

    matrix = load_dbc()
    out = {}
    for rec, names in CAN_FIELDS.items():
        for mname in names:
            msg = matrix.messages[mname].message
            for s in INTERFACE[mname].signals:
                sig = msg.get_signal_by_name(s.name)
                if s.field in TCU_U.names + TCU_Y.names:
                    out[f"{rec}.{s.field}"] = (float(sig.minimum), float(sig.maximum), f"DBC {s.name}", float(sig.scale))
    for f in DW_AS_Y:
        if f"y.{f}" in out:
            lo, hi, src, scale = out[f"y.{f}"]
            out[f"dw.{f}"] = (lo, hi, src, scale)
    return out


def _is_integer(name: str) -> bool:
    rec, _, rest = name.partition(".")
    field = rest.split(".")[0]
    dt = {"u": TCU_U, "dw": TCU_DW, "y": TCU_Y}.get(rec)
    if dt is None:
        return False
    return dt.fields[field][0].base.kind == "i" or rest.endswith(".limit")


def _fmt(lo, hi):
    """(storage, fraction bits) for a range: int32 when its integer bits fit, else int64 (a
    product of the laws past 31 integer bits, held in int64 as products are; none measured)."""
    m = int_bits(max(abs(lo), abs(hi)))
    return ("int32", 31 - m) if m <= 31 else ("int64", 63 - m)


def propose(measured: dict) -> dict:
    """{signal: (lo, hi, storage, frac_bits, source)}: the range each format must hold, its
    storage (int32; int64 for a product beyond 31 integer bits; "int" for an integer signal
    stored as is, frac 0), its fraction bits, and where the range came from."""
    dbc = _dbc_ranges()
    out = {}
    for name, (a, b) in sorted(measured.items()):
        lo, hi = MARGIN * min(a, 0.0), MARGIN * max(b, 0.0)
        src = f"measured x{MARGIN:g}" if not name.startswith("p.") else f"derived parameter, measured x{MARGIN:g}"
        if name in dbc:
            dlo, dhi, dsrc, _ = dbc[name]
            lo, hi = min(lo, dlo), max(hi, dhi)
            src = f"{dsrc} [{dlo:g}, {dhi:g}] + {src}"
        if _is_integer(name):
            out[name] = (float(math.floor(a)), float(math.ceil(b)), "int", 0, "integer, measured")
            continue
        out[name] = (lo, hi, *_fmt(lo, hi), src)
    # the parameters: the table's own range (the derived ones: measured, above)
    for prm in TCU.params:
        if prm.dtype is np.int64:
            continue
        out[f"p.{prm.name}"] = (float(prm.lo), float(prm.hi), *_fmt(prm.lo, prm.hi), "parameter table")
    # a PI integrator is clamped to +-its limit (controller.pi): that is its design range, and
    # the sample's runs need not reach it (the whole envelope campaign took dw.i5 past twice
    # the 36 runs' maximum); so is a state clamped to +-a parameter
    for state, lim in (INTEGRATOR_CLAMPS | STATE_CLAMPS).items():
        top = out[f"p.{lim}"][1]
        _join(out, f"dw.{state}", -top, top, f"clamp +-p.{lim} [{-top:g}, {top:g}]")
    state, lim = RATIO_CLAMP
    top = out[f"p.{lim}"][1]
    _join(out, f"dw.{state}", -top, top, f"clamp +-2 p.{lim} [{-top:g}, {top:g}]")
    # the lock detection's low-pass of the observed slip w_e_obs_rad_s - w_c_obs_rad_s (controller.phases)
    # stays within the slip's range, which the two speeds' ranges give (the observers' and,
    # wider where they are, the inputs'). It and bias1's clamp were inside the sample's x2 and
    # beyond it in the envelope-fine-sensors campaign's sample (85 saturating stores of
    # slip_lock_rad_s in a launch whose engine flared, bias1 on its clamp of 0.25 in three downshifts)
    s_lo, s_hi = slip_range(out)
    _join(out, "dw.slip_lock_rad_s", s_lo, s_hi, f"a low-pass of the slip w_e - w_c [{s_lo:g}, {s_hi:g}]")
    # the loops' telemetry (loop_info, twelve parts in one format) reports a P part the loop's
    # output need not follow (its saturation is what the limit flag says): a gain times an
    # error, the gain within what its format holds (a parameter set past it is refused), the
    # error within the span of the slip's range, the widest of the three loops' errors. The
    # envelope-fine-sensors campaign with its design's seed 9 took the slip loop's P past the
    # 2048 N m the twelve parts' format then held (2207 N m, a launch)
    for row, gain in LOOP_GAINS.items():
        top = 2.0 ** int_bits(max(abs(v) for v in out[f"p.{gain}"][:2])) * (s_hi - s_lo)
        _join(out, f"y.loop_info.{row}.P", -top, top, f"p.{gain}'s format x the slip's span [{-top:g}, {top:g}]")
    _bias_means(out)
    return out


def _join(out: dict, name: str, lo: float, hi: float, why: str) -> None:
    """Widen signal `name`'s proposed range to hold the design range [lo, hi] (`why` is appended
    to where its range came from) and give it the format that holds the two."""
    m_lo, m_hi, _, _, src = out[name]
    lo, hi = min(m_lo, lo), max(m_hi, hi)
    out[name] = (lo, hi, *_fmt(lo, hi), f"{src} + {why}")


def slip_range(formats: dict) -> tuple[float, float]:
    """(lo, hi) of a slip w_e - w_c (rad/s) from the speeds' ranges in `formats` (propose's or
    controller.qformats.FORMATS): the observers' states and the inputs, the wider of each."""
    we_lo = min(formats["dw.w_e_obs_rad_s"][0], formats["u.w_e_meas_rad_s"][0])
    we_hi = max(formats["dw.w_e_obs_rad_s"][1], formats["u.w_e_meas_rad_s"][1])
    wc_lo = min(formats["dw.w_c_obs_rad_s"][0], formats["u.w_c_meas_rad_s"][0])
    wc_hi = max(formats["dw.w_c_obs_rad_s"][1], formats["u.w_c_meas_rad_s"][1])
    return we_lo - wc_hi, we_hi - wc_lo


def _bias_means(out: dict) -> None:
    """The bias fit's five sums (controller.estimator._learn_bias) are weighted means, each
    within what it averages whatever tau_bias_s: the count 1 - f^k within [0, 1]; the means of
    T_e_est and of its square within u.T_e_est_nm's range (the DBC's and the sample's); the
    means of d = T_c_hat + bias and of T d within the ranges those two states' formats give
    their sum and product. Joined with the measured ranges, as the integrators' clamps are: a
    mean measured at the sample's tau_bias_s (0.3 s) would hold no other (a short memory
    tracks each sample: a downshift's blip with tau_bias_s = 0.005 s saturated it), and sums
    with forgetting grew to tau_bias_s / dt samples' worth."""
    t_lo, t_hi = out["u.T_e_est_nm"][:2]
    d_lo = out["dw.T_c_hat_nm"][0] + out["dw.bias_nm"][0]
    d_hi = out["dw.T_c_hat_nm"][1] + out["dw.bias_nm"][1]
    corners = [a * b for a in (t_lo, t_hi) for b in (d_lo, d_hi)]
    bounds = {"n": (0.0, 1.0, "1"),
              "sum_T": (t_lo, t_hi, "u.T_e_est_nm"),
              "sum_T2": (0.0, max(t_lo * t_lo, t_hi * t_hi), "u.T_e_est_nm^2"),
              "sum_d": (d_lo, d_hi, "d = dw.T_c_hat_nm + dw.bias_nm"),
              "sum_Td": (min(corners), max(corners), "u.T_e_est_nm d")}
    for name, (b_lo, b_hi, what) in bounds.items():
        _join(out, f"dw.bias_acc.{name}", b_lo, b_hi, f"bound: a weighted mean of {what} [{b_lo:.6g}, {b_hi:.6g}]")
    # the fit's offset b0 = mean(d) - b1 mean(T), its gain on its clamp at most: the sample's
    # shifts hardly learn (their bearing stays within about 1.1 mm of the kiss point, inside
    # x_bias_open_mm), so a measured range would hold only a neutral's or a launch's fit
    # (envelope-fine-sensors: 46 saturating stores in a 2->1 downshift)
    g = out["p.bias_gain_max"][1] * max(abs(t_lo), abs(t_hi))
    _join(out, "dw.bias0_nm", d_lo - g, d_hi + g, f"bound: mean(d) -+ p.bias_gain_max max|T_e_est| [{d_lo - g:.6g}, {d_hi + g:.6g}]")
    # the bias itself, b0 + b1 T = mean(d) + b1 (T - mean(T)), for the same reason (a launch's
    # fit with a drag the sample lacks saturated a bias sized on the sample: envelope, fixed)
    g = out["p.bias_gain_max"][1] * (t_hi - t_lo)
    _join(out, "dw.bias_nm", d_lo - g, d_hi + g, f"bound: mean(d) -+ p.bias_gain_max (max - min)(T_e_est) [{d_lo - g:.6g}, {d_hi + g:.6g}]")


def qformats_source(formats: dict) -> str:
    rows = "\n".join(f"    {k!r}: ({lo!r}, {hi!r}, {st!r}, {f}, {src!r})," for k, (lo, hi, st, f, src) in formats.items())
    return f'''"""Q formats of the fixed-point TCU: per signal (u. inputs, dw. states, y. outputs, int.
intermediates of the laws, p. parameters) the range it must hold, its storage (int32; int64 for
a product beyond 31 integer bits; int: an integer signal stored as is), its fraction bits, and
where the range came from.

Generated by `python -m hil.formats.ranges --write` from the range instrumentation of the float64
TCU over every built-in scenario and {N_CAMPAIGN} envelope variants, widened by {MARGIN:g}, joined with
the DBC's signal ranges and the parameter table's; do not edit by hand.
tests/formats/test_ranges.py re-measures and checks this table; docs/controller.md shows it
beside the formats the records store (controller.fixedrecords.signal_table).
"""

GUARD = {GUARD}  # extra fraction bits of the integrator and filter states (blocks.fixedpoint)
INTEGRATORS = {INTEGRATORS!r}
FILTERS = {FILTERS!r}

FORMATS = {{
{rows}
}}


def q_name(storage: str, frac: int) -> str:
    """Q notation (sign bit not counted): Qm.f in an int32 or an int64; int for integers."""
    if storage == "int":
        return "int32 (integer)"
    bits = 31 if storage == "int32" else 63
    return f"Q{{bits - frac}}.{{frac}}" + (" int64" if storage == "int64" else "")
'''


if __name__ == "__main__":
    import json
    import sys
    from pathlib import Path

    cache = next((a.split("=", 1)[1] for a in sys.argv if a.startswith("--measured=")), None)
    if cache and Path(cache).is_file():
        measured = {k: tuple(v) for k, v in json.loads(Path(cache).read_text()).items()}
    else:
        measured = measure(sample_scenarios())
        if cache:
            Path(cache).write_text(json.dumps(measured))
    formats = propose(measured)
    text = qformats_source(formats)
    if "--write" in sys.argv:
        Path(__file__).resolve().parents[2].joinpath("controller", "qformats.py").write_text(text)
    else:
        print(text)
