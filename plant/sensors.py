"""Sensor emulation: quantisation at the resolution of the CAN signal and optional noise.

Noise comes from a Park-Miller generator kept in the plant state, so that a run is the same
jitted and in pure Python and from one process to the next (numpy's generator is not shared
between the two). The Gaussian is approximated by the sum of four uniforms (Irwin-Hall), which
is plenty for sensor noise and keeps the step free of transcendental functions.
"""
import math

from blocks.jit import njit

_M = 2147483647  # 2^31 - 1: Park-Miller "minimal standard" generator, exact in int64


@njit
def park_miller_next(x):
    """48271 x mod (2^31 - 1) for 0 < x < 2^31 - 1, without a division: 2^31 = 1 (mod M), so the
    product's high bits fold onto its low ones, and one subtraction finishes (the same value
    as `%`, which compiles to a multiply-shift sequence and made the 16 draws of a noisy tick,
    one chain, cost ~40 ns)."""
    y = 48271 * x
    y = (y & _M) + (y >> 31)
    if y >= _M:
        y -= _M
    return y


@njit
def _uniform(dw):
    """Uniform sample in (0, 1); advances the generator state `dw["rng"]`."""
    dw["rng"] = park_miller_next(dw["rng"])
    return dw["rng"] * (1.0 / _M)


@njit
def gaussian(dw):
    """Approximately standard-normal sample (zero mean, unit variance)."""
    acc = 0.0
    for _ in range(4):
        acc += _uniform(dw)
    # sum of 4 U(0,1): mean 2, variance 4/12
    return (acc - 2.0) * 1.7320508075688772


@njit
def quantise(x, inv_res, res):
    """Round `x` to the nearest multiple of `res` (half away from zero)."""
    q = x * inv_res
    if q >= 0.0:
        return math.floor(q + 0.5) * res
    return -math.floor(-q + 0.5) * res


# -- toothed-wheel speed sensors --------------------------------------------------------------
#
# Sensor j = 0 engine (crank wheel), 1 clutch (input shaft), 2 wheel (tone ring) measures the
# angle of its shaft, the plant state index j (S_WE, S_WC, S_WW are 0, 1, 2). A wheel of N tooth
# positions per revolution, the last `gap` of them missing (the crank wheel's reference gap),
# has n = N - gap edges per revolution, edge k of revolution r at the nominal angle
# 2 pi r + k 2 pi / N plus its pitch error e * (2 pi / N) * u(j, k), u in [-1, 1] a fixed
# pattern (`tooth_error_unit`). At each edge the sensor reports the nominal angle between the
# last two edges (what the ECU knows: 2 pi / N, or 3 pitches across a 60-2 gap) divided by the
# time between them, and holds it until the next edge; with no edge for `tooth_timeout_s` it
# reports 0 and needs two new edges for a reading. The wheel senses the direction (a reversal
# between two edges reads 0: the same edge twice).

MAX_EDGES_PER_SUBSTEP = 64  # bound of the edge loop (2 at 700 rad/s, 200 teeth, 0.1 ms substeps)
TWO_PI = 2.0 * math.pi


@njit
def tooth_error_unit(j, k):
    """The pitch error pattern: a fixed value in [-1, 1] for edge k of sensor j (an integer hash
    in 32 bits: every product stays below 2^63, so jitted and pure Python agree)."""
    x = (k * 40503 + j * 65599 + 12345) & 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x2C1B3C6D) & 0xFFFFFFFF
    x ^= x >> 16
    return x * (2.0 / 4294967295.0) - 1.0


@njit
def edge_angle(p, j, rev, k):
    """True angle (rad) of edge k (0 <= k <= n: k = n is edge 0 of the next revolution) of
    revolution `rev` of sensor j's wheel."""
    if k >= p["tw_n_edges"][j]:
        k -= p["tw_n_edges"][j]
        rev += 1
    pitch = p["tw_pitch"][j]
    return rev * TWO_PI + (k + p["tooth_pitch_error"] * tooth_error_unit(j, k)) * pitch


@njit
def edge_nominal(p, j, rev, k):
    """The angle (rad) the ECU believes edge k of revolution `rev` is at."""
    return rev * TWO_PI + k * p["tw_pitch"][j]


@njit
def crossing_time(th0, th1, w0, w1, target, h):
    """Time (s, 0..h) in a substep of length h at which the shaft angle, th0 -> th1 with speeds
    w0, w1 at the ends, passes `target`: the inverse cubic Hermite interpolant t(theta) (its
    slopes 1/w known at both ends) when the shaft turns one way throughout, else linear."""
    dth = th1 - th0
    if dth == 0.0:
        return 0.0
    s = (target - th0) / dth
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    if w0 * dth > 0.0 and w1 * dth > 0.0:
        m0 = dth / w0
        m1 = dth / w1
        s2 = s * s
        s3 = s2 * s
        t = (s3 - 2.0 * s2 + s) * m0 + (3.0 * s2 - 2.0 * s3) * h + (s3 - s2) * m1
        if t < 0.0:
            return 0.0
        if t > h:
            return h
        return t
    return s * h


@njit
def _edge_event(dw, j, t_edge, nominal):
    """An edge at time t_edge (s) of nominal angle `nominal` (rad): a new reading if the sensor
    has seen the edge before it."""
    if dw["tw_valid"][j] >= 1:
        dt = t_edge - dw["tw_t_last"][j]
        if dt > 0.0:
            dw["tw_w"][j] = (nominal - dw["tw_nom_last"][j]) / dt
            dw["tw_valid"][j] = 2
    else:
        dw["tw_valid"][j] = 1
    dw["tw_t_last"][j] = t_edge
    dw["tw_nom_last"][j] = nominal


@njit
def _tooth_locate(p, dw, j):
    """Set the edge counters of sensor j from its angle (at reset, or if the edge loop ran out)."""
    th = dw["ang"][j]
    n = p["tw_n_edges"][j]
    rev = int(math.floor(th / TWO_PI))
    k = int(math.floor((th - rev * TWO_PI) / p["tw_pitch"][j]))
    if k >= n:
        k = n - 1
    for _ in range(4):  # the pitch error moves an edge by at most a quarter pitch
        if th < edge_angle(p, j, rev, k):
            k -= 1
            if k < 0:
                k = n - 1
                rev -= 1
        elif th >= edge_angle(p, j, rev, k + 1):
            k += 1
            if k >= n:
                k = 0
                rev += 1
    dw["tw_rev"][j] = rev
    dw["tw_idx"][j] = k
    dw["tw_cur"][j] = edge_angle(p, j, rev, k)
    dw["tw_next"][j] = edge_angle(p, j, rev, k + 1)


@njit
def tooth_reset(p, dw, s):
    """Each wheel half a pitch past its edge 0, reading the shaft's speed s[j] as if it had
    turned at that speed for ever (0, with no edge seen, if it stands)."""
    for j in range(3):
        dw["ang"][j] = 0.0
        dw["tw_valid"][j] = 0
        dw["tw_w"][j] = 0.0
        dw["tw_t_last"][j] = 0.0
        dw["tw_nom_last"][j] = 0.0
        if p["tw_n_edges"][j] == 0:
            continue
        dw["ang"][j] = 0.5 * p["tw_pitch"][j]
        _tooth_locate(p, dw, j)
        w = s[j]
        if w != 0.0:
            if w > 0.0:
                dw["tw_t_last"][j] = (dw["tw_cur"][j] - dw["ang"][j]) / w
                dw["tw_nom_last"][j] = edge_nominal(p, j, dw["tw_rev"][j], dw["tw_idx"][j])
            else:
                dw["tw_t_last"][j] = (dw["tw_next"][j] - dw["ang"][j]) / w
                dw["tw_nom_last"][j] = edge_nominal(p, j, dw["tw_rev"][j], dw["tw_idx"][j] + 1)
            dw["tw_valid"][j] = 2
            dw["tw_w"][j] = w


@njit
def tooth_edges(p, dw, s, t0, h):
    """The edges every wheel passed in the substep [t0, t0 + h] (angles dw["ang_sub0"] ->
    dw["ang"], speeds dw["w_sub0"] -> s[j]), in order, each at its located time."""
    for j in range(3):
        n = p["tw_n_edges"][j]
        if n == 0:
            continue
        th0 = dw["ang_sub0"][j]
        th1 = dw["ang"][j]
        w0 = dw["w_sub0"][j]
        w1 = s[j]
        m = 0
        while th1 >= dw["tw_next"][j] and m < MAX_EDGES_PER_SUBSTEP:
            target = dw["tw_next"][j]
            k = dw["tw_idx"][j] + 1
            rev = dw["tw_rev"][j]
            if k >= n:
                k = 0
                rev += 1
            dw["tw_idx"][j] = k
            dw["tw_rev"][j] = rev
            dw["tw_cur"][j] = target
            dw["tw_next"][j] = edge_angle(p, j, rev, k + 1)
            _edge_event(dw, j, t0 + crossing_time(th0, th1, w0, w1, target, h), edge_nominal(p, j, rev, k))
            m += 1
        while th1 < dw["tw_cur"][j] and m < MAX_EDGES_PER_SUBSTEP:
            target = dw["tw_cur"][j]
            k = dw["tw_idx"][j]
            rev = dw["tw_rev"][j]
            _edge_event(dw, j, t0 + crossing_time(th0, th1, w0, w1, target, h), edge_nominal(p, j, rev, k))
            k -= 1
            if k < 0:
                k = n - 1
                rev -= 1
            dw["tw_idx"][j] = k
            dw["tw_rev"][j] = rev
            dw["tw_next"][j] = target
            dw["tw_cur"][j] = edge_angle(p, j, rev, k)
            m += 1
        if m == MAX_EDGES_PER_SUBSTEP:
            _tooth_locate(p, dw, j)  # lost count: find the place again, and wait for two edges
            dw["tw_valid"][j] = 0
            dw["tw_w"][j] = 0.0


@njit
def tooth_speed(p, dw, j, t_now):
    """Sensor j's reading (rad/s) at time t_now (s): the last tooth's, or 0 after the timeout."""
    if dw["tw_valid"][j] >= 1 and t_now - dw["tw_t_last"][j] > p["tooth_timeout_s"]:
        dw["tw_valid"][j] = 0
        dw["tw_w"][j] = 0.0
    return dw["tw_w"][j]
