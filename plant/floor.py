"""The physical floor of a shift: the shortest request-to-lock-up time this plant allows at a
jerk bound, from a stated model that reads the plant's parameters and the shift's start, never
a TCU tuning parameter (docs/plant.md section 9 gives the model, its figures and where it is
optimistic).

The car at the wheels, rigid driveline, the road load T_L(v) of plant.plant.load_torque_nm:

- the driver's torque is pedal x T_e_max (the engine's peak); while the clutch is locked in
  gear i = ig id the car accelerates at r_w (i T_e - T_L) / (J_v + (J_e + J_c) i^2), with the
  clutch open at -r_w T_L / J_v, with it slipping at r_w (i T_c - T_L) / (J_v + J_c i^2);
- a torque on the car changes at most at the rate that gives the jerk bound j through the
  inertia it drives (`torque_rate_nm_s`);
- gearshift: the fade takes the acceleration from driving to coasting at j; the gear comes out
  in t_disengage_s; the synchronizer brings the clutch shaft to the new gear's speed at its
  torque limit T_s_max (J_c dw / T_s_max), the engine meanwhile free, at T_e_min (upshift) or
  T_e_max (downshift: the blip, J_e dw / T_e_max, in parallel);
- upshift, inertia phase, integrated: the clutch torque rises at the slipping car's rate from
  zero while the engine, at T_e_min, is pulled down; then a landing of T_LAND_S in which the
  engine's torque rises to meet the clutch's (their difference falls linearly to zero), so
  that the slip reaches zero with zero slip rate (eq. 16);
- downshift: once synchronized and blipped, the clutch lands onto the matched engine in T_LAND_S;
- launch (from neutral at rest): the clutch torque rises at the slipping car's rate to the
  driver's torque, the car gathers speed under it and the road load, and the clutch locks when
  the clutch shaft reaches W_LOCK_LAUNCH_RAD_S (the engine held there); `inf` when the driver's
  torque cannot move the car up to that speed (grade and mass): the launch is hopeless.
"""
import math

from blocks.jit import njit
from plant.plant import load_torque_nm

T_LAND_S = 0.05             # the landing's length (ours): zero slip with zero slip rate
W_LOCK_LAUNCH_RAD_S = 110.0  # the lowest clutch-shaft speed a launch locks up at and drives on (ours: just above idle)
H_S = 5e-4                  # integration step of the inertia phase and the launch, s (midpoint rule)
T_MAX_S = 30.0              # beyond this a launch counts as hopeless


@njit
def torque_rate_nm_s(pp, i, j_inv, j_m_s3):
    """Torque rate at the gearbox input (N m/s) that changes the car's acceleration at j (m/s^3)
    through total ratio i, the inertia j_inv (kg m^2) at the wheels: dT/dt = j J / (r_w i)."""
    return j_m_s3 * j_inv / (pp["r_w_m"] * i)


@njit
def _upshift_inertia_s(pp, i2, s0, w_w0, j_m_s3):
    """Inertia phase plus landing (s) from slip s0 (rad/s), car at w_w0 (rad/s), new ratio i2:
    the time t1 at which the landing starts, where the slip left at its end crosses zero, by
    regula falsi with the Illinois step in a doubling bracket (the slip left is smooth and
    falls with t1: about 10 short integrations where bisection over 0..5 s took 26)."""
    if s0 <= 0.0:
        return T_LAND_S
    lo = 0.0
    f_lo = _slip_left(pp, i2, s0, w_w0, j_m_s3, lo)
    if f_lo <= 0.0:
        return T_LAND_S
    hi = 0.125  # the bracket, doubled up to 5 s: every integration is as short as it can be
    f_hi = _slip_left(pp, i2, s0, w_w0, j_m_s3, hi)
    while f_hi > 0.0:
        if hi >= 5.0:
            return hi + T_LAND_S
        lo, f_lo = hi, f_hi
        hi = min(2.0 * hi, 5.0)
        f_hi = _slip_left(pp, i2, s0, w_w0, j_m_s3, hi)
    side = 0
    for _ in range(60):
        t1 = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f = _slip_left(pp, i2, s0, w_w0, j_m_s3, t1)
        if f > 0.0:
            lo, f_lo = t1, f
            if side == 1:
                f_hi *= 0.5
            side = 1
        else:
            hi, f_hi = t1, f
            if side == -1:
                f_lo *= 0.5
            side = -1
        if hi - lo < 1e-7 or f == 0.0:
            break
    return hi + T_LAND_S


@njit
def _slip_left(pp, i2, s0, w_w0, j_m_s3, t1):
    """Slip (rad/s) left at the end of the landing that starts at t1 (s)."""
    j_slip = pp["J_v"] + pp["J_c"] * i2 * i2
    rate = torque_rate_nm_s(pp, i2, j_slip, j_m_s3)
    t_end = t1 + T_LAND_S
    n = int(t_end / H_S) + 1
    h = t_end / n
    s = s0
    w_w = w_w0
    d1 = rate * t1 - pp["T_e_min_nm"]  # clutch less engine torque when the landing starts
    for k in range(n):
        t = (k + 0.5) * h
        T_c = rate * t
        d = T_c - pp["T_e_min_nm"] if t < t1 else d1 * (1.0 - (t - t1) / T_LAND_S)
        a_w = (i2 * T_c - load_torque_nm(pp, w_w)) / j_slip
        s += h * (-d / pp["J_e"] - i2 * a_w)
        w_w += h * a_w
    return s


@njit
def _launch_s(pp, g, T_d, j_m_s3):
    """Launch from rest in gear g under the driver's torque T_d (N m); inf if hopeless."""
    i = pp["i_tot"][g]
    j_slip = pp["J_v"] + pp["J_c"] * i * i
    rate = torque_rate_nm_s(pp, i, j_slip, j_m_s3)
    w_lock = W_LOCK_LAUNCH_RAD_S / i
    w_w = 0.0
    t = 0.0
    while t < T_MAX_S:
        T_c = min(rate * (t + 0.5 * H_S), T_d)
        a_w = (i * T_c - load_torque_nm(pp, w_w)) / j_slip
        if w_w <= 0.0 and a_w < 0.0:
            a_w = 0.0  # the brakes hold a car the clutch cannot move yet
        w_w += H_S * a_w
        t += H_S
        if w_w >= w_lock:
            return t
    return math.inf


@njit
def shift_floor_s(pp, from_gear, to_gear, w_e_rad_s, pedal, j_m_s3):
    """The floor (s) of a shift from `from_gear` to `to_gear` (0 = neutral) requested with the
    engine at `w_e_rad_s`, the pedal at `pedal` (0..1), judged at the jerk bound `j_m_s3`; NaN
    for a shift to neutral or outside the gears, inf for a hopeless launch. `pp`: a plant
    parameter record with its derived constants (plant.plant.plant_init)."""
    if to_gear < 1 or to_gear > len(pp["i_g"]) or from_gear < 0 or from_gear > len(pp["i_g"]):
        return math.nan
    T_d = min(max(pedal, 0.0), 1.0) * pp["T_e_max_nm"]
    if from_gear == 0:
        return _launch_s(pp, to_gear, T_d, j_m_s3)
    i1 = pp["i_tot"][from_gear]
    i2 = pp["i_tot"][to_gear]
    j_locked = pp["J_v"] + (pp["J_e"] + pp["J_c"]) * i1 * i1
    w_w = w_e_rad_s / i1
    T_l = load_torque_nm(pp, w_w)
    a_drive = pp["r_w_m"] * (i1 * T_d - T_l) / j_locked
    a_free = -pp["r_w_m"] * T_l / pp["J_v"]
    t_fade = abs(a_drive - a_free) / j_m_s3
    w_w += 0.5 * (a_drive + a_free) * t_fade / pp["r_w_m"]
    dw_c = abs(i1 - i2) * w_w
    t_sync = pp["J_c"] * dw_c / pp["T_s_max_nm"] if pp["T_s_max_nm"] > 0.0 else math.inf
    t_open = pp["t_disengage_s"] + t_sync
    if i2 > i1:
        t_blip = pp["J_e"] * dw_c / pp["T_e_max_nm"]
        return t_fade + max(t_open, t_blip) + T_LAND_S
    w_e = max(i1 * w_w + pp["T_e_min_nm"] * pp["inv_J_e"] * t_open, i2 * w_w)
    return t_fade + t_open + _upshift_inertia_s(pp, i2, w_e - i2 * w_w, w_w, j_m_s3)
