"""The TCU's reference shapes.

- `track`: a value moving toward a goal with a rate limit and a limit on the rate's change per
  tick (its jerk), for the engine speed reference (C1's feedforward J_e dw_ref/dt never steps)
  and the torque ramps (the car sees an S-shaped torque change). The slope heads for
  k_v (goal - value) but never beyond what its jerk limit can still bring to zero at the goal
  (the discrete stopping distance): the S-curve ends on the goal without overshoot.
- `landing_decel`: the slip deceleration on its way to the lock: the square-root law of a
  time-optimal stop under a slip jerk, then an exponential approach to just below zero (the
  closing's landing, controller.closing).
"""
import math

from blocks.jit import njit
from controller.precision import bound, lit


@njit
def track(prev, slope, goal, k_v, up_step, dn_step, jerk_step):
    """One tick of the tracker: (next, slope in units per tick).

    The slope heads for min(k_v |e|, (sqrt(j^2 + 8 j |e|) - j) / 2) toward the goal (e = goal -
    prev, k_v = dt / tau, j = jerk_step: the discrete stopping distance) within [-dn_step,
    up_step], and changes by at most jerk_step per tick."""
    e = goal - prev
    zero = lit(e, 0.0)
    mag = abs(e)
    # the fastest slope the jerk step still brings to zero on the goal, tick by tick: a slope v
    # then covers v (v + j) / (2 j) more; below 2^22: a jerk step below 2^6 per tick times a
    # distance below 2^15
    stop = lit(e, 0.5) * (math.sqrt(bound(jerk_step * jerk_step + lit(e, 8.0) * jerk_step * mag, 22)) - jerk_step)
    v = k_v * mag
    if v > stop:
        v = stop
    if e < zero:
        v = -v
    if v > up_step:
        v = up_step
    elif v < -dn_step:
        v = -dn_step
    d = v - slope
    if d > jerk_step:
        v = slope + jerk_step
    elif d < -jerk_step:
        v = slope - jerk_step
    return prev + v, v


@njit
def landing_decel(s, s_f, rho, k_f, s_end):
    """Deceleration (rad/s^2) of a slip s (rad/s) on its way to the lock: above s_f the
    square-root law of a time-optimal stop under the slip jerk rho (rad/s^3), which would bring
    it to zero with zero rate; below s_f an exponential approach at k_f (1/s) to s_end slightly
    below zero, so that the slip crosses zero at k_f |s_end| whatever small errors the torques
    it comes from have (the plant locks where it crosses). Continuous at s_f: above it
    sqrt(2 rho (s - s_f) + r_f^2), r_f = k_f (s_f - s_end). Zero at and below s_end."""
    zero = lit(s, 0.0)
    r_f = k_f * (s_f - s_end)
    if s < s_f:
        r = k_f * (s - s_end)
        return r if r > zero else zero
    # below 2^34: a jerk below 2^19 (parameter table) times a slip below 2^14, plus r_f^2
    return math.sqrt(bound(lit(s, 2.0) * rho * (s - s_f) + r_f * r_f, 34))
