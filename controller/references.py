"""Reference generators of the shift phases.

- Synchronization: the clutch speed reference goes from its start value to the new gear's
  speed ig id w_w (followed live) in t_sync along a smoothstep (`sync_ramp`): its slope, and
  with it the synchronizer's torque whose reaction the car feels, starts and ends at zero
  (a linear ramp steps the torque on and off: ~12 m/s^3 of jerk in the car).
- Engine speed goal with the clutch open, and the engine's torque ramps: a tracker toward a
  goal with rate and jerk limits (`track`): the engine speed toward the new gear's speed plus a
  positive slip; the torque request toward the driver's at the jerk-sized rate.
- Slipping-closing: the slip's deceleration (`slip_decel`), planned so that it reaches the
  landing rate r_end just as the slip reaches its target, changing at a bounded rate.
"""
import math

from blocks.jit import njit
from controller.precision import bound, lit, within
from controller.saturation import clamp


@njit
def smoothstep(sig):
    """3 s^2 - 2 s^3 on [0, 1], 0 below, 1 above."""
    s = clamp(sig, lit(sig, 0.0), lit(sig, 1.0))
    return s * s * (lit(s, 3.0) - lit(s, 2.0) * s)


@njit
def sync_ramp(w0, w_tgt, k, inv_n, inv_t):
    """(w_c_ref, dw_c_ref/dt) of the synchronization reference at tick k of the phase:
    w0 + (w_tgt - w0) (3 f^2 - 2 f^3), f = k / n; the slope 6 f (1 - f) (w_tgt - w0) / t_sync
    peaks at 1.5 times the linear ramp's."""
    f = bound(lit(inv_n, k) * inv_n, 1)  # the phase's fraction (>= 1: done)
    one = lit(f, 1.0)
    if f >= one:
        return w_tgt, lit(f, 0.0)
    # the reference blends w0 into w_tgt (the smoothstep is within [0, 1]): it is a speed between
    # the two, and the synchronizer's error w_ref - w_c is the next product's factor
    # the slope's shape 6 f (1 - f) peaks at 3/2, so before the 1/t_sync it is below 3/2 times a
    # speed difference (< 2^14 as typed): 2^15, not the 2^20 typing gives the three factors
    return (within(w0 + (w_tgt - w0) * f * f * (lit(f, 3.0) - lit(f, 2.0) * f), w0, w_tgt),
            bound((w_tgt - w0) * lit(f, 6.0) * f * (one - f), 15) * inv_t)


@njit
def track(prev, slope, goal, k_v, up_step, dn_step, jerk_step):
    """One tick of the engine speed tracker: (next, slope in rad/s per tick).

    The slope heads for k_v (goal - prev) (an exponential approach, k_v = dt / tau_track)
    within [-dn_step, up_step] and changes by at most jerk_step per tick, so the C1
    feedforward Je * slope / dt never steps."""
    v = clamp((goal - prev) * k_v, -dn_step, up_step)
    d = v - slope
    if d > jerk_step:
        v = slope + jerk_step
    elif d < -jerk_step:
        v = slope - jerk_step
    return prev + v, v


@njit
def slip_decel(r_prev, s, s_target, rho, r_max, r_end, inv_tail, dt):
    """The slip's deceleration this tick (rad/s^2): it rises at most rho dt per tick, stays
    below r_max, below sqrt(r_end^2 + 2 rho (s - s_target)) (brought down at rho it is r_end
    just when the slip s (rad/s) reaches s_target), and below r_end + (s - s_target) inv_tail
    (1/s): the last of the slip comes in along an exponential tail of time constant
    1/inv_tail, slow enough for the loop to follow it to the lock. Never negative."""
    r = r_max
    if r > r_prev + rho * dt:
        r = r_prev + rho * dt
    zero = lit(r_max, 0.0)
    room = s - s_target
    if room < zero:
        room = zero
    # the root only matters below r <= r_max <= 5000 < 2^13 (parameter table): its argument
    # held below 2^26 changes no decision, and the root comes out Q13.18 (typed, the argument's
    # 35 integer bits would leave the root 13 fraction bits)
    land = math.sqrt(bound(r_end * r_end + lit(rho, 2.0) * rho * room, 26))
    if r > land:
        r = land
    tail = r_end + room * inv_tail
    if r > tail:
        r = tail
    return bound(r if r > zero else zero, 13)  # within [0, r_max], r_max <= 5000 (parameter table)
