"""The exact discretisation of the locked driveline in a gear: one tick in one step.

With the clutch locked in gear g the driveline is linear in its state s = (w, w_w, theta)
(w = w_e = w_c): with i = i_g i_d, J_ec = J_e + J_c and T_sh = k_tw theta + beta_tw (w / i - w_w),

    J_ec dw/dt = T_e(t) - T_sh / i,    J_v dw_w/dt = T_sh - T_L(t),    dtheta/dt = w / i - w_w

The engine torque under its held command is T_e(t) = c + z0 exp(-lambda t) (plant.plant: the
lag of this tick's path, lambda = 0 for an ideal engine), and the road load is taken as the
parabola T_L(t) = T_L(0) + a1 t + a2 t^2 through its values at the start, middle and end of
the tick as a predictor pass with the load held gives them (a ramp was seen off by 5e-5 N m
in mid-tick, 3e-10 rad/s a tick, in the torsional transient after a lock-up: the wheel speed
curves inside the tick; the parabola leaves ~1e-7 N m). The state at the end of the tick is
then exactly

    s(h) = Phi s(0) + G_e c + G_L T_L(0) + G_r a1 + G_q a2 + G_z z0

with Phi = exp(A h) and the G columns from the exponential of one augmented matrix (the inputs'
generators: constants, the ramp, the exponential), computed per gear, path and step length in
`exact_init` (called by plant_init) by scaling and squaring a Taylor series. The state at
h / 2 comes the same way (its own matrices, whose square is the tick's). Energies:
E_damp = int beta_tw (w / i - w_w)^2 and E_load = int T_L w_w (the ramp the dynamics used) by
Simpson's rule over the exact trajectory (start, middle, end: smooth integrands, ~1e-12 of
them), and the engine's work from the state change, E_engine = dE_kin + dE_damp + dE_load,
which is exact for the exact trajectory (the work of an engine lag far shorter than the tick
is no smooth integrand: Simpson's rule on it was seen off by 4 J at tau = 16 us). The books
close to rounding. The bearing follows its first-order model
exactly (`fo_exact`: rate-limited ramp, then the exponential).

Events: a locked clutch can only break loose or be dragged below zero engine speed inside a
tick (pull-out and the engine's limits happen at the tick's start). The exact tick
(plant.plant._locked_tick_exact, with `propagate`, `fo_exact`, `holding_nm`, `quad_min` from
here) checks the holding torque against the capacity, and the engine speed, on the quadratics
through their start, middle and end values with a margin, the bearing within one region of the
clutch curve; near either event it changes nothing and returns False, and plant_step
integrates the tick with its RK4 substeps, which locate the event as before.

Used when plant parameter `integrator` is 0 (the default) with the default models: the
first-order actuator, ideal speed sensors and no engine drag (`ex_on`); the electrohydraulic
actuator, toothed wheels or the drag fall back to RK4 for every tick. The unlocked ticks
(slipping, neutral, synchronizing) have their own exact step, plant.exact_slip.
"""
import math

import numpy as np

from blocks.jit import njit
from plant.clutch import clutch_capacity_nm

N_AUG = 12  # augmented: w, w_w, theta; T_e const, T_L(0), load slope a1 and a1 t, lag terms (rise, cut), a2, a2 t, a2 t^2
TAYLOR_TERMS = 18
W_MARGIN_RAD_S = 1.0  # the engine speed the exact tick keeps away from (RK4 clamps it at 0)
# ... and the holding torque from the capacity, on the quadratic through the start, middle and
# end values within one region of the clutch curve (smooth there: its error is ~1e-6 N m)
CAP_MARGIN_NM = 0.05


@njit
def expm_into(M, n, out):
    """exp(M[:n, :n]) into out[:n, :n]: scaling and squaring of a Taylor series (init only)."""
    norm = 0.0
    for i in range(n):
        r = 0.0
        for j in range(n):
            r += abs(M[i, j])
        norm = max(norm, r)
    sq = 0
    while norm > 0.5:
        norm *= 0.5
        sq += 1
    scale = 0.5 ** sq
    A = np.zeros((n, n))
    T = np.zeros((n, n))
    W = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            A[i, j] = M[i, j] * scale
        T[i, i] = 1.0
        out[i, i] = 1.0
        for j in range(n):
            if j != i:
                out[i, j] = 0.0
    for k in range(1, TAYLOR_TERMS + 1):
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for m in range(n):
                    acc += T[i, m] * A[m, j]
                W[i, j] = acc / k
        for i in range(n):
            for j in range(n):
                T[i, j] = W[i, j]
                out[i, j] += W[i, j]
    for _ in range(sq):
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for m in range(n):
                    acc += out[i, m] * out[m, j]
                W[i, j] = acc
        for i in range(n):
            for j in range(n):
                out[i, j] = W[i, j]


@njit
def driveline_matrix(p, g, J_shaft, M):
    """The rows of (w, w_w, theta) of the driveline in gear g into M[:3, :3], w the speed of the
    clutch side of the halfshaft, whose inertia is J_shaft (J_e + J_c locked, J_c slipping):
    J_shaft dw/dt = -T_sh / i, J_v dw_w/dt = T_sh, dtheta/dt = w / i - w_w, T_sh = k_tw theta +
    beta_tw (w / i - w_w) (init only)."""
    i = p["i_tot"][g]
    b = p["beta_tw"]
    k = p["k_tw"]
    J_v = p["J_v"]
    M[0, 0] = -b / (i * i * J_shaft)
    M[0, 1] = b / (i * J_shaft)
    M[0, 2] = -k / (i * J_shaft)
    M[1, 0] = b / (i * J_v)
    M[1, 1] = -b / J_v
    M[1, 2] = k / J_v
    M[2, 0] = 1.0 / i
    M[2, 1] = -1.0


@njit
def exact_init(p, n_gears):
    """The matrices of every gear, step (0 the tick, 1 half of it) and engine path (0 rise,
    1 cut): one exponential per gear of the augmented matrix over half a tick, squared for the
    tick (both paths' lag terms are states of it)."""
    M = np.zeros((N_AUG, N_AUG))
    E = np.zeros((N_AUG, N_AUG))
    F = np.zeros((N_AUG, N_AUG))
    J_ec = p["J_e"] + p["J_c"]
    J_v = p["J_v"]
    k = p["k_tw"]
    b = p["beta_tw"]
    half = 0.5 * p["dt_s"]
    lam = (p["inv_tau_rise"], p["inv_tau_cut"])
    for step in range(2):
        hh = p["dt_s"] if step == 0 else half
        for path in range(2):
            p["ex_dec"][path, step] = math.exp(-lam[path] * hh)
        p["ex_x_dec"][step] = math.exp(-hh * p["inv_tau_x"])
    for g in range(1, n_gears + 1):
        i = p["i_tot"][g]
        for a in range(N_AUG):
            for c in range(N_AUG):
                M[a, c] = 0.0
        driveline_matrix(p, g, J_ec, M)
        M[0, 3] = 1.0 / J_ec   # the engine's held command
        M[1, 4] = -1.0 / J_v   # the road load at the start
        M[1, 6] = -1.0 / J_v   # ... and its ramp's integral q, dq/dt = r
        M[6, 5] = 1.0
        M[0, 7] = 1.0 / J_ec   # the lag term z0 exp(-lambda t) of the rise path
        M[7, 7] = -lam[0]
        M[0, 8] = 1.0 / J_ec   # ... and of the cut path
        M[8, 8] = -lam[1]
        M[10, 9] = 1.0         # the load's quadratic term a2 t^2: y1 = a2 t, y2 = a2 t^2
        M[11, 10] = 2.0
        M[1, 11] = -1.0 / J_v
        for a in range(N_AUG):
            for c in range(N_AUG):
                M[a, c] *= half
        expm_into(M, N_AUG, E)  # over half a tick
        for a in range(N_AUG):
            for c in range(N_AUG):
                acc = 0.0
                for m in range(N_AUG):
                    acc += E[a, m] * E[m, c]
                F[a, c] = acc  # over the tick
        for step in range(2):
            X = F if step == 0 else E
            for a in range(3):
                for c in range(3):
                    p["ex_phi"][g, step, a, c] = X[a, c]
                p["ex_ge"][g, step, a] = X[a, 3]
                p["ex_gl"][g, step, a] = X[a, 4]
                p["ex_gr"][g, step, a] = X[a, 5]
                p["ex_gz"][g, step, 0, a] = X[a, 7]
                p["ex_gz"][g, step, 1, a] = X[a, 8]
                p["ex_gq"][g, step, a] = X[a, 9]


@njit
def fo_exact(p, x, x_ref, hh, dec):
    """The first-order bearing model over hh seconds, exactly: at the rate limit until the
    error is x_rate_max tau_x, the exponential after (dec = exp(-hh / tau_x))."""
    e = x_ref - x
    band = p["x_rate_max_mm_s"] * p["tau_x_s"]
    if abs(e) <= band:
        return x_ref - e * dec
    r = p["x_rate_max_mm_s"] if e > 0.0 else -p["x_rate_max_mm_s"]
    t1 = (abs(e) - band) / p["x_rate_max_mm_s"]
    if t1 >= hh:
        return x + r * hh
    return x_ref - (band if e > 0.0 else -band) * math.exp(-(hh - t1) * p["inv_tau_x"])


@njit
def propagate(p, g, step, path, w, ww, th, c, tl0, a1, a2, z0, out):
    """(w, w_w, theta) after the tick (step 0) or half of it (step 1) in gear g from (w, ww,
    th), the engine at c + z0 exp(-lambda t) on `path`, the load at tl0 + a1 t + a2 t^2."""
    phi = p["ex_phi"][g, step]
    ge = p["ex_ge"][g, step]
    gl = p["ex_gl"][g, step]
    gr = p["ex_gr"][g, step]
    gq = p["ex_gq"][g, step]
    gz = p["ex_gz"][g, step, path]
    for a in range(3):
        out[a] = (phi[a, 0] * w + phi[a, 1] * ww + phi[a, 2] * th + ge[a] * c + gl[a] * tl0 + gr[a] * a1
                  + gq[a] * a2 + gz[a] * z0)


@njit
def quad_min(v0, vm, v1):
    """The minimum over the tick of the quadratic through the start, middle and end values."""
    c = 2.0 * (v0 - 2.0 * vm + v1)
    b = v1 - v0 - c
    lo = min(v0, v1)
    if c > 0.0:
        u = -b / (2.0 * c)
        if 0.0 < u < 1.0:
            return min(lo, v0 + b * u + c * u * u)
    return lo


@njit
def holding_nm(p, inv_i, w, ww, th, T_e):
    """The torque (N m) the locked clutch transmits to hold w_e = w_c (inv_i: 1 / the gear's
    total ratio)."""
    T_sh_c = (p["k_tw"] * th + p["beta_tw"] * (w * inv_i - ww)) * inv_i
    return (T_e * p["J_c"] + p["J_e"] * T_sh_c) * p["inv_J_ec"]
