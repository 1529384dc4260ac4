"""The exact discretisation of the unlocked driveline: a slipping (or open) clutch, in a gear or
in neutral, one tick in one step.

With the clutch not locked, the engine is on its own: J_e dw_e/dt = T_e(t) - T_c(t). The
clutch shaft, the car and the halfshaft are linear in s = (w_c, w_w, theta) (in gear g, with
i = i_g i_d and T_sh = k_tw theta + beta_tw (w_c / i - w_w)):

    J_c dw_c/dt = T_c(t) + T_s - T_sh / i,    J_v dw_w/dt = T_sh + T_sw - T_L(t),
    dtheta/dt = w_c / i - w_w

and in neutral the three are plain integrators (no shaft; theta is 0), with the synchronizer's
T_s on the clutch shaft and its reaction T_sw = -i_target T_s on the car, constant over a tick
whose speed difference keeps its sign.

What makes the clutch torque exact: under a held request the bearing follows its first-order
model exactly (plant.exact.fo_exact), x(t) = x_ref - e exp(-t / tau_x), or x(t) = x0 + r t at
the rate limit; the capacity is 0, quadratic (the toe) or linear in x within each region of the
characteristic (plant.clutch). So within one region T_c(t) is exactly a combination of the
basis functions 1, t, t^2, E1 = exp(-t / tau_x) and E2 = exp(-2 t / tau_x) (`capacity_basis`).
The response of s to a unit torque on the clutch shaft (basis 1, t, t^2, E1, E2) or on the car
(1, t, t^2) is a column computed in init from the exponential of an augmented matrix (the
basis function's generator appended to the driveline's); the engine's speed is the integral of
its torques, whose integrals over the tick are precomputed per basis function and engine lag
path. The road load is the parabola through its start, middle and end values with a predictor
pass, as in the locked tick. Then, for every gear (0 = neutral) and step (0 the tick, 1 half of
it):

    s(h) = Phi s(0) + sum_j c_j G_clutch[j] + sum_j l_j G_car[j],
    w_e(h) = w_e(0) + sum_j e_j I_engine[j]

with the coefficients c_j, l_j, e_j of this tick's torques.

A tick is done this way only where nothing happens inside it (else plant_step runs its RK4
substeps, which locate the event as before): the bearing stays in one region of the
characteristic and on one branch of its model (rate limit or exponential), the slip keeps its
sign by SLIP_MARGIN_RAD_S, a synchronizing speed difference its sign and stays W_SYNC_MARGIN
beyond the engagement tolerance, and the engine stays above plant.exact.W_MARGIN_RAD_S, each
checked on the quadratic through the start, middle and end values (plant.exact.quad_min).
"""
import math

import numpy as np

from blocks.jit import njit
from plant.exact import driveline_matrix, expm_into

N_ROWS = 5  # w_c, w_w, theta, and the angles phi_c, phi_w the clutch shaft and the wheels turn in the tick
N_CB = 5  # clutch-shaft basis: 1, t, t^2, E1, E2
N_WB = 3  # car basis: 1, t, t^2
# the steps of the matrices: 0 the tick, 1 half of it, 2 and 3 the outer nodes of the 3-point
# Gauss-Legendre rule over the tick (its middle node is step 1)
N_STEPS = 4
GL_NODE = 0.5 - 0.1 * math.sqrt(15.0)  # the first node, in ticks (the third is 1 - GL_NODE)
GL_W_OUTER = 5.0 / 18.0  # the weights, in ticks
GL_W_MIDDLE = 8.0 / 18.0
# margins of the event checks (on the interpolating quadratic; its error is ~1e-4 rad/s a tick
# for the fastest bearing moves, and the fast halfshaft-damping mode the tick excites is smaller)
SLIP_MARGIN_RAD_S = 0.02
W_SYNC_MARGIN_RAD_S = 0.02


N_CLUTCH_AUG = N_ROWS + 5  # the states and the clutch-shaft basis' generators: 1, t, t^2 (a chain), E1, E2
N_CAR_AUG = N_ROWS + 3  # the states and the car basis' generators: 1, t, t^2


@njit
def _augmented(A, row, inv_J, chain_only, rate, M):
    """The driveline `A` with the generators of a basis appended, feeding state `row` scaled
    by inv_J, into M: the chain z, z+1, z+2 (dz/dt = z+1, d(z+1)/dt = 2 (z+2)), whose torque
    from z+k started at 1 is t^k, then unless `chain_only` E1 = exp(-rate t) and
    E2 = exp(-2 rate t). The response of the states over h to basis function k is column
    N_ROWS + k of exp(M h) (the generators are decoupled: each column excites its own)."""
    m = N_ROWS
    M[:, :] = 0.0
    M[:m, :m] = A
    M[row, m] = inv_J
    M[m, m + 1] = 1.0
    M[m + 1, m + 2] = 2.0
    if not chain_only:
        M[row, m + 3] = inv_J
        M[m + 3, m + 3] = -rate
        M[row, m + 4] = inv_J
        M[m + 4, m + 4] = -2.0 * rate


@njit
def _store(p, g, step, Xc, Xw):
    """Step `step`'s matrices of gear g from exp(M h) of the clutch's and the car's augmented M."""
    for a in range(N_ROWS):
        for j in range(N_CB):
            p["xs_gc"][g, step, j, a] = Xc[a, N_ROWS + j]
        for j in range(N_WB):
            p["xs_gw"][g, step, j, a] = Xw[a, N_ROWS + j]
        for c in range(3):
            p["xs_phi"][g, step, a, c] = Xw[a, c]


@njit
def _square(X, W):
    """X @ X into W."""
    n = X.shape[0]
    for a in range(n):
        for c in range(n):
            acc = 0.0
            for k in range(n):
                acc += X[a, k] * X[k, c]
            W[a, c] = acc


@njit
def step_length_s(p, step):
    """The length of matrix step `step` (N_STEPS), s."""
    h = p["dt_s"]
    if step == 0:
        return h
    if step == 1:
        return 0.5 * h
    if step == 2:
        return GL_NODE * h
    return (1.0 - GL_NODE) * h


@njit
def exact_slip_init(p, n_gears):
    """The matrices of the unlocked tick for every gear (0 = neutral) and step (N_STEPS), the
    engine's integrals and the bearing's decays (init only). Two exponentials per gear and
    step (the clutch's basis, the car's), the tick's as the square of the half tick's (exact:
    exp(M h) = exp(M h / 2)^2)."""
    J_c = p["J_c"]
    J_v = p["J_v"]
    r1 = p["inv_tau_x"]
    A = np.zeros((N_ROWS, N_ROWS))
    Mc = np.zeros((N_CLUTCH_AUG, N_CLUTCH_AUG))  # the augmented matrix, its exponential, scratch
    Xc = np.zeros_like(Mc)
    Wc = np.zeros_like(Mc)
    Mw = np.zeros((N_CAR_AUG, N_CAR_AUG))
    Xw = np.zeros_like(Mw)
    Ww = np.zeros_like(Mw)
    for g in range(n_gears + 1):
        A[:, :] = 0.0
        A[3, 0] = 1.0  # the angles the clutch shaft and the wheels turn
        A[4, 1] = 1.0
        if g > 0:
            driveline_matrix(p, g, J_c, A)
        for step in (1, 2, 3):
            hh = step_length_s(p, step)
            _augmented(A, 0, 1.0 / J_c, False, r1, Mc)
            _augmented(A, 1, 1.0 / J_v, True, 0.0, Mw)
            Mc *= hh
            Mw *= hh
            expm_into(Mc, N_CLUTCH_AUG, Xc)
            expm_into(Mw, N_CAR_AUG, Xw)
            _store(p, g, step, Xc, Xw)
            if step == 1:  # the whole tick: twice the half
                _square(Xc, Wc)
                _square(Xw, Ww)
                _store(p, g, 0, Wc, Ww)
    for step in range(N_STEPS):
        hh = step_length_s(p, step)
        # the engine: integrals over hh of 1, t, t^2, E1, E2 and the lag exp(-lambda t) of
        # either path, divided by J_e
        inv_Je = 1.0 / p["J_e"]
        p["xs_ie"][step, 0] = hh * inv_Je
        p["xs_ie"][step, 1] = 0.5 * hh * hh * inv_Je
        p["xs_ie"][step, 2] = hh * hh * hh / 3.0 * inv_Je
        p["xs_ie"][step, 3] = -math.expm1(-hh * r1) / r1 * inv_Je
        p["xs_ie"][step, 4] = -math.expm1(-2.0 * hh * r1) / (2.0 * r1) * inv_Je
        lam = (p["inv_tau_rise"], p["inv_tau_cut"])
        for path in range(2):
            p["xs_ie"][step, 5 + path] = (-math.expm1(-hh * lam[path]) / lam[path] if lam[path] > 0.0 else hh) * inv_Je
        p["xs_e1_dec"][step] = math.exp(-hh * r1)
        p["xs_e2_dec"][step] = math.exp(-2.0 * hh * r1)


@njit
def capacity_region(p, x):
    """0 open (at or below the kiss point), 1 the toe, 2 the linear part, 3 beyond full
    travel (plant.clutch.clutch_capacity_nm's branches)."""
    d = x - p["x_kiss_mm"]
    if d <= 0.0:
        return 0
    if x > p["x_full_mm"]:
        return 3
    if d < p["x_toe_mm"]:
        return 1
    return 2


@njit
def capacity_basis(p, region, ramp, x0, x_ref, r, cb):
    """The capacity over the tick as cb . (1, t, t^2, E1, E2) (N m; t in s): in `region`
    (`capacity_region`), the bearing at x(t) = x0 + r t (ramp) or x_ref - (x_ref - x0) E1."""
    for j in range(N_CB):
        cb[j] = 0.0
    if region == 0:
        return
    if region == 3:
        cb[0] = p["k_lin"] * (p["x_full_mm"] - p["x_kiss_mm"] - 0.5 * p["x_toe_mm"])
        return
    e = x_ref - x0
    if region == 2:
        k = p["k_lin"]
        off = p["x_kiss_mm"] + 0.5 * p["x_toe_mm"]
        if ramp:
            cb[0] = k * (x0 - off)
            cb[1] = k * r
        else:
            cb[0] = k * (x_ref - off)
            cb[3] = -k * e
        return
    c = p["c_toe"]
    if ramp:
        d0 = x0 - p["x_kiss_mm"]
        cb[0] = c * d0 * d0
        cb[1] = 2.0 * c * d0 * r
        cb[2] = c * r * r
    else:
        D = x_ref - p["x_kiss_mm"]
        cb[0] = c * D * D
        cb[3] = -2.0 * c * D * e
        cb[4] = c * e * e


@njit
def basis_value(p, cb, step, t):
    """cb . (1, t, t^2, E1, E2) at the end t (s) of matrix step `step`."""
    return cb[0] + t * (cb[1] + t * cb[2]) + cb[3] * p["xs_e1_dec"][step] + cb[4] * p["xs_e2_dec"][step]


@njit
def basis_rate(p, cb, step, t):
    """d/dt of cb . (1, t, t^2, E1, E2) at the end t (s) of matrix step `step`."""
    return cb[1] + 2.0 * t * cb[2] - p["inv_tau_x"] * (cb[3] * p["xs_e1_dec"][step] + 2.0 * cb[4] * p["xs_e2_dec"][step])


@njit
def engine_speed(p, step, we0, cmd, z0, path, cb):
    """The engine speed (rad/s) at the end of matrix step `step` from we0, under its torque
    cmd + z0 exp(-lambda t) on `path` less the clutch's cb . (1, t, t^2, E1, E2)."""
    ie = p["xs_ie"][step]
    return (we0 + ie[0] * (cmd - cb[0]) - ie[1] * cb[1] - ie[2] * cb[2] - ie[3] * cb[3] - ie[4] * cb[4]
            + ie[5 + path] * z0)


@njit
def propagate_open(p, g, step, lo, hi, wc, ww, th, cc, l0, l1, l2, out):
    """Rows lo .. hi - 1 of (w_c, w_w, theta, phi_c, phi_w) after matrix step `step` in gear g
    (0 neutral) from (wc, ww, th, 0, 0), with the clutch-shaft torque cc . (1, t, t^2, E1, E2)
    and the car's l0 + l1 t + l2 t^2 (N m), into out[lo:hi]."""
    phi = p["xs_phi"][g, step]
    gc = p["xs_gc"][g, step]
    gw = p["xs_gw"][g, step]
    for a in range(lo, hi):
        v = phi[a, 0] * wc + phi[a, 1] * ww + phi[a, 2] * th + gw[0, a] * l0 + gw[1, a] * l1 + gw[2, a] * l2
        for j in range(N_CB):
            v += gc[j, a] * cc[j]
        out[a] = v
