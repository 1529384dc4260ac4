"""Reference generators of the shift phases.

- Slipping-opening: the engine speed reference is held at its value when the phase starts.
- Synchronization: the clutch speed reference ramps linearly from its start value to the new
  gear's speed ig id w_w (followed live) in t_sync.
- Engine speed goal with the clutch open: a rate-limited tracker toward the new gear's speed
  plus a small positive slip (or the launch speed), at rates the engine can follow.
- Slipping-closing (the no-lurch references): the slip reference is the cubic
      s_ref(tau) = s0 (1 - 3 tau^2 + 2 tau^3),  tau = t / T,
  so s_ref(T) = 0 and ds_ref/dt(T) = 0: with the slip tracked, the slip acceleration at
  lock-up, the left side of (16), goes to zero. The clutch speed reference accelerates from the
  measured a0 to the acceleration the car will have after lock-up with the driver's torque,
      a_tgt = (T_lock + Jv a0) / (Je + Jv)    (engaged model, road load TL = -Jv a0),
  through a smoothstep of length t_rise, so the clutch torque rises smoothly to
  Jv (a_tgt - a0), which is what the clutch carries after lock-up: no torque step either.
  T is the shortest time in [t_sc_min, t_sc_max] for which the engine's torque authority
  T_lock - T_e_min, derated by sc_torque_frac, covers Je * peak|ds/dt| = 1.5 Je s0 / T, and,
  for a launch, long enough for the car to reach w_lock_min.
"""
from blocks.jit import njit
from controller.saturation import clamp


@njit
def smoothstep(sig):
    """3 s^2 - 2 s^3 on [0, 1], 0 below, 1 above."""
    s = clamp(sig, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@njit
def slip_profile(s0, tau, inv_T):
    """(s_ref, ds_ref/dt) of the cubic no-lurch slip profile; tau is clamped to [0, 1]."""
    t = clamp(tau, 0.0, 1.0)
    s = s0 * (1.0 - t * t * (3.0 - 2.0 * t))
    ds = s0 * 6.0 * t * (t - 1.0) * inv_T
    return s, ds


@njit
def sync_ramp(w0, w_tgt, k, inv_n, inv_t):
    """(w_c_ref, dw_c_ref/dt) of the linear synchronization ramp at tick k of the phase."""
    f = k * inv_n
    if f >= 1.0:
        return w_tgt, 0.0
    return w0 + (w_tgt - w0) * f, (w_tgt - w0) * inv_t


@njit
def track(prev, goal, up_step, dn_step):
    """One tick of the rate-limited engine speed tracker: (next, slope per tick)."""
    d = goal - prev
    if d > up_step:
        d = up_step
    elif d < -dn_step:
        d = -dn_step
    return prev + d, d


@njit
def plan_slipping_closing(p, dw, g, w_e, w_c, a_w, T_lock):
    """Fix the slipping-closing references for gear g from the state at the phase start.

    Runs once per shift: the few divisions by measured quantities are guarded (denominators
    bounded away from zero) and nowhere in the per-tick path."""
    jv = p["jv"][g]
    s0 = w_e - w_c
    if s0 < 0.0:
        s0 = 0.0
    a0 = clamp(p["i_tot"][g] * a_w, -p["a_c_max_rad_s2"], p["a_c_max_rad_s2"])
    T_lock = clamp(T_lock, p["T_e_min_nm"], p["T_e_max_nm"])
    a_tgt = clamp((T_lock + jv * a0) * p["inv_jev"][g], -p["a_c_max_rad_s2"], p["a_c_max_rad_s2"])
    if jv * (a_tgt - a0) < p["T_c_target_min_nm"]:
        a_tgt = a0 + p["T_c_target_min_nm"] * p["inv_jv"][g]
    # engine torque at lock-up, and what is left of the authority for pulling the slip down
    T_end = jv * (a_tgt - a0) + p["J_e"] * a_tgt
    authority = T_end - p["T_e_min_nm"]
    if authority < 1.0:
        authority = 1.0
    T = p["k_t_sc"] * s0 / authority
    if w_c < p["w_lock_min_rad_s"]:
        a_pos = a_tgt if a_tgt > 1.0 else 1.0
        T_launch = (p["w_lock_min_rad_s"] - w_c) / a_pos + 0.5 * p["t_rise_s"]
        if T_launch > T:
            T = T_launch
    n = int(T * p["inv_dt"] + 0.5)
    n = n if n > p["n_sc_min"] else p["n_sc_min"]
    n = n if n < p["n_sc_max"] else p["n_sc_max"]
    n_rise = p["n_rise"] if 2 * p["n_rise"] <= n else n // 2
    if n_rise < 1:
        n_rise = 1
    dw["sc_s0"] = s0
    dw["sc_a0"] = a0
    dw["sc_a_tgt"] = a_tgt
    dw["sc_n"] = n
    dw["sc_inv_n"] = 1.0 / n
    dw["sc_inv_T"] = p["inv_dt"] / n
    dw["sc_inv_n_rise"] = 1.0 / n_rise
    dw["w_c_ref_rad_s"] = w_c
