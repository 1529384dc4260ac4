"""The TCU's reference shapes.

- `track`: a value moving toward a goal with a rate limit and a limit on the rate's change per
  tick (its jerk), for the engine speed reference (C1's feedforward J_e dw_ref/dt never steps)
  and the torque ramps (the car sees an S-shaped torque change). The slope heads for
  k_v (goal - value) but never beyond what its jerk limit can still bring to zero at the goal,
  sqrt(2 jerk_step |goal - value|): the S-curve ends on the goal without overshoot.
- `landing_decel`: the slip deceleration that lands a slip at zero with zero rate under a slip
  jerk, the square-root law of a time-optimal stop (the closing's landing, controller.closing).
"""
import math

from blocks.jit import njit
from controller.precision import bound, lit


@njit
def track(prev, slope, goal, k_v, up_step, dn_step, jerk_step):
    """One tick of the tracker: (next, slope in units per tick).

    The slope heads for min(k_v |e|, sqrt(2 jerk_step |e|)) toward the goal (e = goal - prev,
    k_v = dt / tau) within [-dn_step, up_step], and changes by at most jerk_step per tick."""
    e = goal - prev
    zero = lit(e, 0.0)
    mag = abs(e)
    # below 2^22: a jerk step below 2^6 per tick times a distance below 2^15
    stop = math.sqrt(bound(lit(e, 2.0) * jerk_step * mag, 22))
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
def landing_decel(s, s_f, rho_hi, rho_lo):
    """Deceleration (rad/s^2) that still lands slip s (rad/s) at zero with zero rate: the slip
    jerk rho_hi (rad/s^3) above s_f, rho_lo below: sqrt(2 rho_hi (s - s_f) + 2 rho_lo s_f) above,
    sqrt(2 rho_lo s) below; zero for s <= 0."""
    zero = lit(s, 0.0)
    if not s > zero:
        return zero
    two = lit(s, 2.0)
    if s < s_f:
        return math.sqrt(bound(two * rho_lo * s, 26))
    return math.sqrt(bound(two * rho_hi * (s - s_f) + two * rho_lo * s_f, 34))
