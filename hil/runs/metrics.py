"""Performance indexes of a run (DESIGN.md section 6, the paper's Table III), from its signals.

Definitions (docs/scenarios.md repeats them for users):

- A shift is found where the phase leaves ENGAGED/NEUTRAL for one of the four shift phases.
  Its request is the latest tick at or before that where the TCU's `target_gear` changed (since
  the previous shift ended), else the phase change itself: `t_request` is that tick's time,
  `from_gear` the engaged gear on the tick before, `to_gear` the target at the end.
- It ends when the phase is back at ENGAGED or NEUTRAL (see `_shifts`): `outcome` "completed"
  on the first tick with phase ENGAGED and the clutch locked (`t_lockup`), or for a shift to
  neutral on the first tick in NEUTRAL; "aborted" when it falls back to NEUTRAL with a gear as
  target (synchronization timeout) or leaves ENGAGED again before locking; "incomplete" when
  the run ends first. Only completed shifts have `t_lockup`, `duration_s` and
  `slip_accel_lockup_rad_s2`; `t_end` is the end tick's time (None if incomplete).
- `energy_J`: clutch dissipation, eq. (17), as the increase of the plant's cumulative `E_clutch`
  from the tick before the start to the end tick (lock-up, or the run's end).
- `slip_accel_lockup_rad_s2`: eq. (16), d(w_e - w_c)/dt just before lock-up: the backward
  difference over `SLIP_WINDOW_S` ending on the last slipping tick before the clutch locked
  for good (the start of the locked stretch that lasts to `t_lockup`). Signed: an upshift,
  where the slip falls to zero from above, gives a negative value.
- `jerk_peak_m_s3`: max |da/dt| over [t_request, t_lockup + JERK_TAIL_S] (to the run's end if
  incomplete), with da/dt the difference quotient of the vehicle acceleration over
  `JERK_WINDOW_S`: a moving average of the 1 ms derivative, which keeps the driveline's
  torsional modes (a few Hz) and drops the tick-to-tick steps of the stick-slip clutch.
- `w_e_min_rad_s`: lowest engine speed from t_request to t_lockup (or the run's end).
- `phase_durations_s`: time spent in each of the four shift phases within the shift.
- `driver_requests`: each change of the driver's `gear_request`, `served` when a shift to that
  gear was requested (by the TCU) and completed before the driver's next request, or that gear
  was already engaged: a shift the TCU refused shows up here.

One implementation: `metrics_kernel` (jitted) finds the shifts and computes every number into
fixed-size records (`SHIFT_DTYPE`, `REQUEST_DTYPE`, `RUN_DTYPE`), so that a campaign computes
them inside its compiled loop, variant after variant, without Python; `compute_metrics` turns
those records into metrics.json's dicts (values rounded to 9 decimals, None where undefined).
"""
from __future__ import annotations

import numpy as np

from blocks.codes import (
    ENGAGED,
    GEAR_NONE,
    N_GEARS,
    NEUTRAL,
    PHASE_NAMES,
    SHIFT_PHASES,
    SLIPPING_CLOSING,
    SLIPPING_OPENING,
    TICK_S,
)
from blocks.jit import njit
from controller.calibrations import DEFAULT_JERK_BOUND_M_S3
from hil.sim.signals import SIGNALS_DTYPE
from plant.floor import shift_floor_s
from plant.params import PLANT

# the default car, for the energy bound (energy_bound_j)
_J_E = PLANT.by_name["J_e"].value
_J_C = PLANT.by_name["J_c"].value
_J_W = PLANT.by_name["J_w"].value
_T_CUT_NM = -PLANT.by_name["T_e_min_nm"].value
_I_TOT = np.array([1.0] + [g * PLANT.by_name["i_d"].value for g in PLANT.by_name["i_g"].value])

SLIP_WINDOW_S = 0.005
JERK_WINDOW_S = 0.010
JERK_TAIL_S = 0.5

SLIP_WINDOW_TICKS = round(SLIP_WINDOW_S / TICK_S)
JERK_WINDOW_TICKS = round(JERK_WINDOW_S / TICK_S)
JERK_TAIL_TICKS = round(JERK_TAIL_S / TICK_S)

OUTCOMES = ("completed", "aborted", "incomplete")
COMPLETED, ABORTED, INCOMPLETE = 0, 1, 2
MAX_SHIFTS = 512     # shifts one run can report (a run has at most 256 driver events)
MAX_REQUESTS = 256   # driver requests (hil.sim.scenario: at most 256 events)

F, I = np.float64, np.int64
# one record per shift; NaN where a number is undefined (None in metrics.json)
SHIFT_DTYPE = np.dtype([
    ("start", I), ("end", I),  # tick indices; end -1 if incomplete
    ("outcome", I), ("from_gear", I), ("to_gear", I),
    ("t_request", F), ("t_end", F), ("t_lockup", F), ("duration_s", F), ("energy_J", F),
    ("slip_accel_lockup_rad_s2", F), ("jerk_peak_m_s3", F), ("w_e_min_rad_s", F),
    ("t_slipping_opening", F), ("t_synchronization", F), ("t_go_to_slipping", F), ("t_slipping_closing", F),
    ("w_e_request", F), ("w_lockup", F),  # engine speed at the request, clutch speed at lock-up
    ("pedal_request", F),  # the largest pedal from the request to the shift's end
    # the physical floor (plant.floor) and duration / floor: filled by floor_kernel, NaN without
    # the run's plant parameters; the floor is inf for a launch the pedal cannot make
    ("duration_floor_s", F), ("floor_ratio", F),
])
REQUEST_DTYPE = np.dtype([("tick", I), ("t", F), ("gear", I), ("served", I)])
RUN_DTYPE = np.dtype([
    ("n_ticks", I), ("n_shifts", I), ("n_requests", I), ("all_shifts_completed", I), ("all_requests_served", I),
    ("w_e_min_rad_s", F), ("tcu_status_any", I), ("plant_status_any", I), ("truncated", I),
])
PHASE_FIELDS = ("t_slipping_opening", "t_synchronization", "t_go_to_slipping", "t_slipping_closing")


@njit
def _at_rest(ph):
    return ph == ENGAGED or ph == NEUTRAL


@njit
def _in_shift(ph):
    return SLIPPING_OPENING <= ph <= SLIPPING_CLOSING


@njit
def _shift_numbers(sig, start, end, outcome, row):
    """Fill `row` (SHIFT_DTYPE) for the shift from tick `start` to `end` (-1: the run's end)."""
    n = len(sig)
    completed = outcome == COMPLETED
    last = end if end >= 0 else n - 1
    row["start"] = start
    row["end"] = end
    row["outcome"] = outcome
    row["from_gear"] = sig[start - 1]["gear"]
    row["to_gear"] = sig[last]["target_gear"]
    row["t_request"] = sig[start]["t"]
    row["t_end"] = sig[end]["t"] if end >= 0 else np.nan
    row["t_lockup"] = sig[end]["t"] if completed else np.nan
    row["duration_s"] = sig[end]["t"] - sig[start]["t"] if completed else np.nan
    row["energy_J"] = sig[last]["E_clutch"] - sig[start - 1]["E_clutch"]
    row["w_e_request"] = sig[start]["w_e"]
    row["w_lockup"] = sig[end]["w_c"] if completed else np.nan
    # the most the driver asks during the shift: a launch's pedal rises after its request, and
    # the floor at the largest pedal is the lowest (a bound whatever the driver does meanwhile)
    pedal = sig[start]["pedal"]
    for k in range(start, last + 1):
        if sig[k]["pedal"] > pedal:
            pedal = sig[k]["pedal"]
    row["pedal_request"] = pedal
    row["duration_floor_s"] = np.nan
    row["floor_ratio"] = np.nan

    slip_accel = np.nan
    if completed and sig[end]["target_gear"] != 0:
        lock = end
        while lock > start and sig[lock - 1]["locked"] == 1:
            lock -= 1
        w = SLIP_WINDOW_TICKS
        hi = lock - 1
        if lock > start and hi - w >= 0:
            s_hi = sig[hi]["w_e"] - sig[hi]["w_c"]
            s_lo = sig[hi - w]["w_e"] - sig[hi - w]["w_c"]
            slip_accel = (s_hi - s_lo) / (w * TICK_S)
    row["slip_accel_lockup_rad_s2"] = slip_accel

    tail = JERK_TAIL_TICKS if completed else 0
    jw = JERK_WINDOW_TICKS
    j_lo = start if start > jw else jw
    j_hi = last + tail if last + tail < n - 1 else n - 1
    jerk = np.nan
    if j_hi >= j_lo:
        peak = 0.0
        for k in range(j_lo, j_hi + 1):
            d = abs(sig[k]["a"] - sig[k - jw]["a"])
            if d > peak:
                peak = d
        jerk = peak / (jw * TICK_S)
    row["jerk_peak_m_s3"] = jerk

    w_min = sig[start]["w_e"]
    for k in range(start, last + 1):
        if sig[k]["w_e"] < w_min:
            w_min = sig[k]["w_e"]
    row["w_e_min_rad_s"] = w_min

    counts = np.zeros(4, np.int64)
    hi = end if completed else last + 1
    for k in range(start, hi):
        ph = sig[k]["phase"]
        if _in_shift(ph):
            counts[ph - SLIPPING_OPENING] += 1
    row["t_slipping_opening"] = counts[0] * TICK_S
    row["t_synchronization"] = counts[1] * TICK_S
    row["t_go_to_slipping"] = counts[2] * TICK_S
    row["t_slipping_closing"] = counts[3] * TICK_S


@njit
def _find_end(sig, k, request):
    """(end, outcome) of the shift that left rest at tick k, requested at tick `request`; end
    -1 if the run ends first."""
    n = len(sig)
    back = k
    while back < n and not _at_rest(sig[back]["phase"]):
        back += 1
    if back == n:
        return -1, INCOMPLETE
    # back at rest in the gear the TCU was in before the request (it gave up: a synchronization
    # that timed out, the old gear put back in) is no shift done, whatever the clutch does then.
    # The TCU's gear, not the plant's: ENGAGED in its target, or 0 in NEUTRAL (where a pending
    # target is a shift still to make, and the old gear may still be in after a fault)
    before = sig[request - 1]
    rest_gear = before["target_gear"] if before["phase"] == ENGAGED else 0
    returned = sig[back]["target_gear"] == rest_gear
    if sig[back]["phase"] == NEUTRAL:
        return back, (COMPLETED if sig[back]["target_gear"] == 0 and not returned else ABORTED)
    # ENGAGED: completed at the first locked tick of this ENGAGED stretch (the plant may lock a
    # few ticks after the TCU declares lock-up), aborted if it leaves ENGAGED before locking
    j = back
    while j < n and sig[j]["phase"] == ENGAGED:
        if sig[j]["locked"] == 1:
            return j, (ABORTED if returned else COMPLETED)
        j += 1
    if j == n:
        return -1, INCOMPLETE
    return back, ABORTED


@njit
def metrics_kernel(sig, shifts, requests, run):
    """Find the shifts and the driver requests of `sig` (SIGNALS_DTYPE) and compute their
    numbers into `shifts` (SHIFT_DTYPE, up to MAX_SHIFTS), `requests` (REQUEST_DTYPE) and
    `run[0]` (RUN_DTYPE). Allocates only a few words; never raises."""
    n = len(sig)
    ns = 0
    truncated = 0
    after = 1  # a request belongs to a shift only if it came after the previous one ended
    k = 1
    while k < n:
        if k >= after and _at_rest(sig[k - 1]["phase"]) and _in_shift(sig[k]["phase"]):
            # the request: the latest target change at or before k since the previous shift
            request = k
            c = k
            while c >= after:
                if c >= 1 and sig[c]["target_gear"] != sig[c - 1]["target_gear"]:
                    request = c
                    break
                c -= 1
            end, outcome = _find_end(sig, k, request)
            if ns < len(shifts):
                _shift_numbers(sig, request, end, outcome, shifts[ns])
                ns += 1
            else:
                truncated = 1
            if end < 0:
                break
            after = end + 1
            k = after if after > k + 1 else k + 1
            continue
        k += 1

    nr = 0
    for r in range(n):
        g = sig[r]["gear_request"]
        if g == GEAR_NONE or (r > 0 and g == sig[r - 1]["gear_request"]):
            continue
        if nr >= len(requests):
            truncated = 1
            break
        requests[nr]["tick"] = r
        requests[nr]["t"] = sig[r]["t"]
        requests[nr]["gear"] = g
        requests[nr]["served"] = 0
        nr += 1
    for i in range(nr):
        r = requests[i]["tick"]
        nxt = requests[i + 1]["tick"] if i + 1 < nr else n
        g = requests[i]["gear"]
        served = sig[r]["gear"] == g and _at_rest(sig[r]["phase"]) and sig[r]["target_gear"] == g
        for j in range(ns):
            st = shifts[j]["start"]
            if r <= st < nxt and shifts[j]["outcome"] == COMPLETED and sig[shifts[j]["end"]]["target_gear"] == g:
                served = True
        requests[i]["served"] = 1 if served else 0

    out = run[0]
    out["n_ticks"] = n
    out["n_shifts"] = ns
    out["n_requests"] = nr
    done = 1
    for j in range(ns):
        if shifts[j]["outcome"] != COMPLETED:
            done = 0
    out["all_shifts_completed"] = done
    served_all = 1
    for i in range(nr):
        if requests[i]["served"] == 0:
            served_all = 0
    out["all_requests_served"] = served_all
    w_min = np.inf
    tcu_any = 0
    plant_any = 0
    for k in range(n):
        if sig[k]["w_e"] < w_min:
            w_min = sig[k]["w_e"]
        tcu_any |= sig[k]["tcu_status"]
        plant_any |= sig[k]["plant_status"]
    out["w_e_min_rad_s"] = w_min if n > 0 else np.nan
    out["tcu_status_any"] = tcu_any
    out["plant_status_any"] = plant_any
    out["truncated"] = truncated
    return ns


@njit
def floor_kernel(pp, jerk_bound_m_s3, shifts, n_shifts):
    """Each shift's physical floor (plant.floor.shift_floor_s) from its gears, engine speed and
    largest pedal of the shift, in the run's plant `pp`, judged at `jerk_bound_m_s3`, and its
    duration over it (completed shifts with a finite floor)."""
    for k in range(n_shifts):
        row = shifts[k]
        fl = shift_floor_s(pp, row["from_gear"], row["to_gear"], row["w_e_request"], row["pedal_request"],
                           jerk_bound_m_s3)
        row["duration_floor_s"] = fl
        ok = np.isfinite(fl) and fl > 0.0 and row["outcome"] == COMPLETED
        row["floor_ratio"] = row["duration_s"] / fl if ok else np.nan


def new_metrics_buffers():
    """(shifts, requests, run) records for metrics_kernel."""
    return np.zeros(MAX_SHIFTS, SHIFT_DTYPE), np.zeros(MAX_REQUESTS, REQUEST_DTYPE), np.zeros(1, RUN_DTYPE)


def compute_metrics(signals: np.ndarray, plant_p=None, jerk_bound_m_s3: float = DEFAULT_JERK_BOUND_M_S3) -> dict:
    """The run's metrics as a JSON-ready dict: `shifts` (one dict per shift), `w_e_min_rad_s`,
    `all_shifts_completed`, and `timing` with `sim_wall_s` and `realtime_factor` left None for
    the caller, who measured the stepping loop. With the run's plant parameter record
    `plant_p`, each shift has its physical floor at `jerk_bound_m_s3` (`duration_floor_s`,
    `floor_ratio`; None without)."""
    if signals.dtype != SIGNALS_DTYPE:
        raise ValueError(f"signals must have SIGNALS_DTYPE, got {signals.dtype}")
    shifts, requests, run = new_metrics_buffers()
    ns = metrics_kernel(signals, shifts, requests, run)
    if plant_p is not None:
        floor_kernel(plant_p, float(jerk_bound_m_s3), shifts, ns)
    r = run[0]
    n = int(r["n_ticks"])
    return {
        "duration_s": _f(n * TICK_S),
        "n_ticks": n,
        "n_shifts": int(ns),
        "all_shifts_completed": bool(r["all_shifts_completed"]),
        "all_requests_served": bool(r["all_requests_served"]),
        "w_e_min_rad_s": _opt(r["w_e_min_rad_s"]),
        "tcu_status_any": int(r["tcu_status_any"]),
        "plant_status_any": int(r["plant_status_any"]),
        "shifts": [shift_dict(s) for s in shifts[:ns]],
        "driver_requests": [{"t": _f(q["t"]), "gear": int(q["gear"]), "served": bool(q["served"])}
                            for q in requests[: int(r["n_requests"])]],
        "timing": {"sim_wall_s": None, "realtime_factor": None},
    }


def scenario_metrics(scenario, signals: np.ndarray) -> dict:
    """`compute_metrics` of a run of `scenario`, each shift with its physical floor in the
    scenario's plant at its shift program's jerk bound."""
    from hil.sim.rig import jerk_bound_of, plant_params_of

    return compute_metrics(signals, plant_params_of(scenario), jerk_bound_of(scenario))


def energy_bound_j(from_gear, to_gear, w_e_request, w_lockup, duration_s):
    """Lower bound (J) on the clutch's dissipation, eq. (17), of a shift of that duration, and
    the ratio of the energy to it (numpy: scalars or arrays; NaN where undefined).

    - upshift: the engine must come down from w_e_request to w_lockup. By itself, cutting its
      torque to T_e_min (the default car's -20 N m), it sheds at most |T_e_min| T / Je in the
      shift's time T; the rest of the speed difference has to go through the clutch, and
      bringing an inertia Je to a far larger one's speed through friction dissipates at least
      1/2 Je dw^2 (the two-inertia lock-up loss with the car's inertia much larger).
    - launch: the clutch brings the car's inertia at the clutch J_v = J_c + J_w / (ig id)^2
      from rest to w_lockup with the engine at least that fast: at least 1/2 J_v w_lockup^2
      (the energy a slipping clutch dissipates equals what it gives the car, at best).
    - downshift, to neutral: the engine can reach the new speed by itself: the bound is 0 and
      the ratio is undefined (NaN).
    Constants of the default car (plant.params), so the bound is the same for every run."""
    f, t = np.asarray(from_gear), np.asarray(to_gear)
    w0, w1, T = (np.asarray(x, np.float64) for x in (w_e_request, w_lockup, duration_s))
    shed = _T_CUT_NM * T / _J_E
    up = 0.5 * _J_E * np.maximum(0.0, w0 - w1 - shed) ** 2
    i = np.where((t >= 1) & (t <= N_GEARS), _I_TOT[np.clip(t, 0, N_GEARS)], 1.0)
    launch = 0.5 * (_J_C + _J_W / (i * i)) * w1 * w1
    e_min = np.where((f == 0) & (t > 0), launch, np.where((f > 0) & (t > f), up, np.nan))
    return e_min


def energy_ratio(energy_J, e_min):
    """energy / its lower bound; NaN where the bound is 0 or undefined."""
    e = np.asarray(energy_J, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(e_min) > 1e-9, e / e_min, np.nan)


def shift_dict(s) -> dict:
    """One SHIFT_DTYPE record as metrics.json writes a shift."""
    e_min = energy_bound_j(s["from_gear"], s["to_gear"], s["w_e_request"], s["w_lockup"], s["duration_s"])
    ratio = energy_ratio(s["energy_J"], e_min)
    return {
        "from_gear": int(s["from_gear"]),
        "to_gear": int(s["to_gear"]),
        "completed": bool(s["outcome"] == COMPLETED),
        "outcome": OUTCOMES[int(s["outcome"])],
        "t_request": _f(s["t_request"]),
        "t_end": _opt(s["t_end"]),
        "t_lockup": _opt(s["t_lockup"]),
        "duration_s": _opt(s["duration_s"]),
        "energy_J": _f(s["energy_J"]),
        "slip_accel_lockup_rad_s2": _opt(s["slip_accel_lockup_rad_s2"]),
        "jerk_peak_m_s3": _opt(s["jerk_peak_m_s3"]),
        "w_e_min_rad_s": _f(s["w_e_min_rad_s"]),
        "phase_durations_s": {PHASE_NAMES[p].lower(): _f(s[f]) for p, f in zip(SHIFT_PHASES, PHASE_FIELDS)},
        "energy_min_J": _opt(float(e_min)),
        "energy_ratio": _opt(float(ratio)),
        "duration_floor_s": _opt(s["duration_floor_s"]),
        "floor_ratio": _opt(s["floor_ratio"]),
        "floor_hopeless": bool(np.isinf(s["duration_floor_s"])),
    }


def _opt(x):
    return None if not np.isfinite(x) else _f(x)


def _f(x) -> float:
    """A plain float rounded to what the signals resolve (JSON without numpy scalars)."""
    return float(round(float(x), 9))
