"""Back-to-back comparison of two closed-loop runs of one scenario: a TCU variant (float32,
fixed point) against the float64 reference, on the bounds of issue 9 (docs/controller.md
section 10):

- the same phase sequence, each transition within `PHASE_TICKS` ticks of the reference's;
- per shift: duration and clutch energy within `REL_TOL` (1 %), slip acceleration at lock-up
  within `SLIP_ACC_TOL` (1 rad/s^2), jerk peak within `JERK_REL_TOL` (2 %).

`compare(ref, var)` takes two signal tables (hil.sim.signals) and returns a dict of the
worst differences, the transitions beyond the bound by decision (`transitions_beyond`,
"FROM->TO": count) and the list of bounds broken (empty: equivalent).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from blocks.codes import PHASE_NAMES
from hil.runs.metrics import compute_metrics

PHASE_TICKS = 1
REL_TOL = 0.01
SLIP_ACC_TOL = 1.0
JERK_REL_TOL = 0.02


def phase_transitions(sig) -> tuple[np.ndarray, np.ndarray]:
    """(tick of each phase change, phase entered) of a run's `phase` column."""
    ph = np.asarray(sig["phase"])
    k = np.flatnonzero(ph[1:] != ph[:-1]) + 1
    return k, ph[k]


def _rel(a, b):
    return abs(a - b) / abs(a) if a != 0 else abs(b)


def compare(ref, var) -> dict:
    """Differences of run `var` from the reference run `ref` (same scenario)."""
    out = {"broken": []}
    k_ref, p_ref = phase_transitions(ref)
    k_var, p_var = phase_transitions(var)
    same_sequence = len(p_ref) == len(p_var) and bool(np.all(p_ref == p_var))
    out["n_transitions"] = int(len(p_ref))
    out["phase_sequence_equal"] = same_sequence
    if not same_sequence:
        out["broken"].append(f"phase sequence: {len(p_ref)} transitions in the reference, {len(p_var)} here")
        out["transition_ticks_max"] = None
        out["transitions_beyond"] = None
    else:
        gap = np.abs(k_ref - k_var)
        dk = int(gap.max()) if len(k_ref) else 0
        out["transition_ticks_max"] = dk
        # which decisions move: "FROM->TO" of each transition beyond the bound, counted
        came_from = np.r_[np.asarray(ref["phase"])[:1], p_ref[:-1]]
        out["transitions_beyond"] = dict(Counter(f"{PHASE_NAMES[a]}->{PHASE_NAMES[b]}"
                                                 for a, b, g in zip(came_from, p_ref, gap) if g > PHASE_TICKS))
        if dk > PHASE_TICKS:
            out["broken"].append(f"a phase transition {dk} ticks from the reference's (bound {PHASE_TICKS})")
    m_ref, m_var = compute_metrics(ref), compute_metrics(var)
    s_ref, s_var = m_ref["shifts"], m_var["shifts"]
    worst = {"duration_rel": 0.0, "energy_rel": 0.0, "slip_accel_abs_rad_s2": 0.0, "jerk_rel": 0.0}
    if len(s_ref) != len(s_var):
        out["broken"].append(f"{len(s_ref)} shifts in the reference, {len(s_var)} here")
    for i, (a, b) in enumerate(zip(s_ref, s_var)):
        if (a["outcome"], a["from_gear"], a["to_gear"]) != (b["outcome"], b["from_gear"], b["to_gear"]):
            out["broken"].append(f"shift {i}: {a['from_gear']}->{a['to_gear']} {a['outcome']} in the reference, "
                                 f"{b['from_gear']}->{b['to_gear']} {b['outcome']} here")
            continue
        d = {"duration_rel": _rel(a["duration_s"], b["duration_s"]) if a["duration_s"] is not None else 0.0,
             "energy_rel": _rel(a["energy_J"], b["energy_J"]),
             "slip_accel_abs_rad_s2": (abs(a["slip_accel_lockup_rad_s2"] - b["slip_accel_lockup_rad_s2"])
                                       if a["slip_accel_lockup_rad_s2"] is not None else 0.0),
             "jerk_rel": _rel(a["jerk_peak_m_s3"], b["jerk_peak_m_s3"]) if a["jerk_peak_m_s3"] is not None else 0.0}
        for key, v in d.items():
            worst[key] = max(worst[key], float(v))
        for key, bound in (("duration_rel", REL_TOL), ("energy_rel", REL_TOL),
                           ("slip_accel_abs_rad_s2", SLIP_ACC_TOL), ("jerk_rel", JERK_REL_TOL)):
            if d[key] > bound:
                out["broken"].append(f"shift {i} ({a['from_gear']}->{a['to_gear']}): {key} {d[key]:.4g} > {bound:g}")
    out["n_shifts"] = len(s_ref)
    out.update(worst)
    return out


# the TCU's continuous outputs, compared open loop
REPLAY_OUTPUTS = ("T_e_ref_nm", "x_c_ref_mm", "T_s_ref_nm", "w_e_ref_rad_s", "w_c_ref_rad_s", "T_c_hat_nm",
                  "x_kiss_est_mm", "T_c_ref_nm")


def replay_open_loop(scenario, variant: str) -> dict:
    """The float64 TCU's inputs of a closed-loop run of `scenario`, recorded, replayed into the
    `variant` TCU open loop: {output: max |error| / its range} (ranges: controller.qformats,
    y.*) and `phase_ticks`, the ticks whose phase differs."""
    from controller.qformats import FORMATS
    from controller.tcu import tcu_reset, tcu_step
    from controller.variants import make_variant_records
    from hil.formats.ranges import run_logged
    from hil.sim.rig import tcu_overrides_of

    _, us, _, ys = run_logged(scenario)
    p, dw, u, y = make_variant_records(variant, tcu_overrides_of(scenario))
    tcu_reset(p, dw, y, scenario.initial_gear)
    uv = us.astype(u.dtype)
    out = np.zeros(len(us), y.dtype)
    for k in range(len(us)):
        tcu_step(p, dw, uv[k], y)
        out[k] = y
    res = {"phase_ticks": int(np.count_nonzero(out["phase"] != ys["phase"]))}
    for f in REPLAY_OUTPUTS:
        lo, hi = FORMATS[f"y.{f}"][:2]
        res[f] = float(np.max(np.abs(out[f].astype(np.float64) - ys[f])) / (hi - lo))
    return res
