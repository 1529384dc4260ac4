"""The plant block: engine, dry clutch with stick-slip, clutch actuator, gearbox with
synchronizer, flexible driveline (eqs. 1-4 of Glielmo et al. 2006), vehicle load and sensors.

One call of `plant_step` advances one tick (blocks.codes.TICK_S, 1 ms): in one exact step where
nothing happens inside the tick (plant parameter integrator 0 with the default models:
plant.exact for a clutch locked in a gear, plant.exact_slip for one not locked), else with
`n_substeps` fixed RK4 substeps. The engine torque follows its command (held over the tick) through a first-order lag,
rising with tau_e_s (air path) and falling with tau_e_cut_s (ignition), integrated exactly: an
exponential evaluated at each RK4 stage, not an RK4 state, so a lag of any length is stable. The discrete configuration (clutch locked or slipping, gear in or neutral) is constant
within a substep; a slip zero crossing is located inside the substep and the remainder is
integrated in the new configuration, so lock-up happens at the right time, not on the grid.

Clutch (Modelica Rotational.Clutch style): slipping, it transmits Tc(x) * sign(slip); it locks
when the slip crosses zero and the torque needed to hold w_e = w_c is within the capacity; it
breaks loose when that torque exceeds the capacity. Lock and slip are physics here, never a
copy of the controller's phase.

Gearbox: commanded gear `gear_cmd`. A gear is pulled out to neutral after t_disengage_s, only
if the shaft is unloaded (else refused and reported); in neutral the synchronizer torque acts
on the clutch shaft toward the commanded gear's speed (its reaction on the vehicle), and the
gear engages when the cone has closed the speed difference: w_c - ig id w_w crosses zero
(located inside the substep) or is below w_sync_tol (else blocked and reported). The halfshaft
keeps its twist (zero in neutral), so the car's torque does not jump at the engagement.

Clutch actuator (plant.actuator): the paper's first-order equivalent, or its electrohydraulic
model (8)-(11) in a PI position loop, integrated in the same RK4 stages.

Sensors (plant.sensors): ideal (the true value), or speeds from toothed wheels measured by tooth
period (edges located inside the substeps from the integrated shaft angles); then noise and the
resolution of the CAN signal.

Energy bookkeeping: the energies delivered by the engine, lost in its drag (friction and
pumping), dissipated in the clutch, in the synchronizer, in the halfshaft damping and by the
load are integrated with the state (same RK4), plus `E_event_J` for what the discrete events
release (the halfshaft spring when a gear comes out; an engine stopped at zero speed), so that
    E_kin(t) - E_kin(0) = E_engine - E_drag - E_clutch - E_sync - E_damp - E_load - E_event
closes to integration accuracy.
"""
import math

import numpy as np

from blocks.codes import TICK_S
from blocks.jit import njit
from blocks.params import state_record
from plant.actuator import E_I, E_P, N_EH, eh_deriv, eh_equilibrium, eh_stops, fo_rate
from plant.clutch import clutch_capacity_nm
from plant.exact import CAP_MARGIN_NM, W_MARGIN_RAD_S, exact_init, fo_exact, holding_nm, propagate, quad_min
from plant.exact_slip import (
    GL_NODE,
    GL_W_MIDDLE,
    GL_W_OUTER,
    N_CB,
    N_ROWS,
    SLIP_MARGIN_RAD_S,
    W_SYNC_MARGIN_RAD_S,
    basis_rate,
    basis_value,
    capacity_basis,
    capacity_region,
    engine_speed,
    exact_slip_init,
    propagate_open,
)
from plant.params import N_GEARS, check_plant_params
from plant.sensors import gaussian, quantise, tooth_edges, tooth_reset, tooth_speed

# continuous state vector (the engine torque is not in it: it is an exact exponential per
# substep; the electrohydraulic actuator's states are dw["e"], the shaft angles dw["ang"])
S_WE, S_WC, S_WW, S_TH, S_XC, S_EENG, S_EDRAG, S_ECL, S_ESYNC, S_EDAMP, S_ELOAD = range(11)
N_S = 11
EH = 1  # plant parameter actuator_model of the electrohydraulic actuator (plant.params.ACTUATOR_MODELS)

# status bits returned by plant_step (and kept in y["status"])
ST_OK = 0
ST_STALLED = 1             # engine below w_e_stall: torque off (latched)
ST_ENGAGE_BLOCKED = 2      # gear commanded in neutral but speeds not synchronised
ST_DISENGAGE_REFUSED = 4   # gear commanded out while the shaft is loaded
ST_BAD_INPUT = 8           # non-finite or invalid command: the last good one is held
ST_GEAR_ENGAGED = 16       # event this tick: a gear went in
ST_CLUTCH_LOCKED = 32      # event this tick: the clutch locked up
ST_CLUTCH_UNLOCKED = 64    # event this tick: the clutch broke loose

PLANT_U = np.dtype([
    ("T_e_ref_nm", np.float64),   # engine torque request, N m
    ("x_c_ref_mm", np.float64),   # bearing position request, mm (0 = open)
    ("T_s_ref_nm", np.float64),   # synchronizer torque magnitude request, N m
    ("gear_cmd", np.int64),       # gear the gearbox should be in, 0..5
])

PLANT_Y = np.dtype([
    # sensors, quantised at their CAN resolution
    ("w_e_meas_rad_s", np.float64), ("w_c_meas_rad_s", np.float64), ("w_w_meas_rad_s", np.float64),
    ("x_c_meas_mm", np.float64), ("T_e_est_nm", np.float64), ("gear_meas", np.int64),
    # truth
    ("w_e_rad_s", np.float64), ("w_c_rad_s", np.float64), ("w_w_rad_s", np.float64),
    ("x_c_mm", np.float64), ("T_e_nm", np.float64), ("T_c_nm", np.float64), ("T_s_nm", np.float64),
    ("T_shaft_nm", np.float64),   # halfshaft torque at the wheels, N m
    ("gear", np.int64), ("locked", np.int64), ("stalled", np.int64),
    ("v_m_s", np.float64), ("a_m_s2", np.float64), ("twist_rad", np.float64),
    ("E_engine_J", np.float64), ("E_clutch_J", np.float64), ("E_sync_J", np.float64),
    ("E_damp_J", np.float64), ("E_load_J", np.float64), ("E_event_J", np.float64), ("E_kin_J", np.float64),
    ("status", np.int64),
    ("T_drag_nm", np.float64),    # engine drag (friction + pumping), N m; the crank gets T_e - T_drag
    ("E_drag_J", np.float64),     # work of the engine drag, J
    ("p_A_pa", np.float64),       # electrohydraulic actuator: chamber pressure, Pa (0 with the first-order model)
    ("i_valve_a", np.float64),    # electrohydraulic actuator: solenoid current, A
])

PLANT_DW = np.dtype([
    ("s", np.float64, (N_S,)), ("s_save", np.float64, (N_S,)), ("s_tmp", np.float64, (N_S,)),
    ("k1", np.float64, (N_S,)), ("k2", np.float64, (N_S,)), ("k3", np.float64, (N_S,)), ("k4", np.float64, (N_S,)),
    ("locked", np.int64), ("slip_dir", np.int64), ("gear", np.int64), ("gear_target", np.int64),
    ("sync_dir", np.int64),  # +1 / -1: the way the synchronizer's cone pulls the clutch shaft this substep (0: none)
    ("disengage_ticks", np.int64), ("stalled", np.int64), ("rng", np.int64), ("tick", np.int64),
    ("E_event_J", np.float64),
    # held (validated) commands
    ("T_e_cmd_nm", np.float64), ("x_ref_mm", np.float64), ("T_s_cmd_nm", np.float64), ("gear_cmd", np.int64),
    # engine torque (at the substep start) and this tick's path: 1/tau, decay over h/2 and h
    ("T_e_nm", np.float64), ("T_e_save_nm", np.float64),
    ("T_e_inv_tau", np.float64), ("T_e_dec_half", np.float64), ("T_e_dec_full", np.float64),
    # electrohydraulic actuator states (plant.actuator) and their RK4 stages
    ("e", np.float64, (N_EH,)), ("e_save", np.float64, (N_EH,)), ("e_tmp", np.float64, (N_EH,)),
    ("q1", np.float64, (N_EH,)), ("q2", np.float64, (N_EH,)), ("q3", np.float64, (N_EH,)), ("q4", np.float64, (N_EH,)),
    # toothed wheels (plant.sensors), per sensor engine, clutch, wheel: shaft angle (rad), its
    # value at the substep start and before the last RK4 step, the speed at the substep start,
    # the edge counters, the last edge's time (s) and nominal angle, the reading (rad/s)
    ("ang", np.float64, (3,)), ("ang_save", np.float64, (3,)), ("ang_sub0", np.float64, (3,)),
    ("w_sub0", np.float64, (3,)), ("tw_rev", np.int64, (3,)), ("tw_idx", np.int64, (3,)),
    ("tw_cur", np.float64, (3,)), ("tw_next", np.float64, (3,)), ("tw_t_last", np.float64, (3,)),
    ("tw_nom_last", np.float64, (3,)), ("tw_valid", np.int64, (3,)), ("tw_w", np.float64, (3,)),
    # outputs of the last derivative evaluation, for the step's outputs
    ("aux_T_c_nm", np.float64), ("aux_T_sh_c_nm", np.float64), ("aux_T_sh_w_nm", np.float64),
    ("aux_T_s_nm", np.float64), ("aux_dw_w", np.float64), ("aux_T_drag_nm", np.float64),
    # event counters
    ("n_lockups", np.int64), ("n_engagements", np.int64), ("n_bad_inputs", np.int64),
    ("n_exact_ticks", np.int64),  # ticks done in one exact step (plant.exact, plant.exact_slip)
])


def make_plant_params(overrides: dict | None = None, wear: str | None = None, where: str = ""):
    """A validated plant parameter record (`plant.params.check_plant_params`: ParamError with
    `where` in front) with its derived constants filled in."""
    p = check_plant_params(overrides, wear, where)
    plant_init(p)
    return p


def new_plant_records():
    """Fresh (dw, u, y) records for one plant instance."""
    return state_record(PLANT_DW), state_record(PLANT_U), state_record(PLANT_Y)


@njit
def torque_stage_decays(h, inv_tau):
    """(a, d): the engine torque at the RK4 stages of a substep of length h (s) under a held
    command c is c + (T0 - c) * (1, a, a, d): d = exp(-h / tau) gives the exact torque at the
    substep's end, and a = (6 g - 1 - d) / 4, g = (1 - d) tau / h, makes RK4's quadrature
    h/6 (T0 + 4 T_a + T_d) the exact integral of the exponential over the substep: the
    engine's impulse is exact for any tau (a = exp(-h / (2 tau)) + O((h / tau)^4) for slow lags).
    (0, 0) for no lag (inv_tau = 0): the torque is the command."""
    if inv_tau <= 0.0:
        return 0.0, 0.0
    x = h * inv_tau
    g = -math.expm1(-x) / x
    d = math.exp(-x)
    return (6.0 * g - 1.0 - d) * 0.25, d


@njit
def plant_init(p):
    """Fill the derived constants of parameter record `p` (divisions happen here, once)."""
    p["dt_s"] = TICK_S
    p["h_s"] = TICK_S / p["n_substeps"]
    p["inv_dt"] = 1.0 / TICK_S
    p["inv_dt2"] = p["inv_dt"] * p["inv_dt"]
    p["inv_J_e"] = 1.0 / p["J_e"]
    p["inv_J_c"] = 1.0 / p["J_c"]
    p["inv_J_ec"] = 1.0 / (p["J_e"] + p["J_c"])
    p["J_v"] = p["J_w"] + (p["m_kg"] - p["m_ref_kg"]) * p["r_w_m"] * p["r_w_m"]  # plant.params.vehicle_inertia
    p["inv_J_w"] = 1.0 / p["J_v"]
    p["i_tot"][0] = 0.0
    p["inv_i_tot"][0] = 0.0
    for g in range(N_GEARS):
        p["i_tot"][g + 1] = p["i_g"][g] * p["i_d"]
        p["inv_i_tot"][g + 1] = 1.0 / p["i_tot"][g + 1]
    p["inv_tau_x"] = 1.0 / p["tau_x_s"]
    # engine torque: rise (air path) tau_e_s, cut (ignition) tau_e_cut_s, or tau_e_s if negative
    p["tau_cut"] = p["tau_e_s"] if p["tau_e_cut_s"] < 0.0 else p["tau_e_cut_s"]
    p["inv_tau_rise"] = 1.0 / p["tau_e_s"] if p["tau_e_s"] > 0.0 else 0.0
    p["dec_rise_half"], p["dec_rise_full"] = torque_stage_decays(p["h_s"], p["inv_tau_rise"])
    p["inv_tau_cut"] = 1.0 / p["tau_cut"] if p["tau_cut"] > 0.0 else 0.0
    p["dec_cut_half"], p["dec_cut_full"] = torque_stage_decays(p["h_s"], p["inv_tau_cut"])
    p["drag_on"] = 1 if (p["T_drag_0_nm"] > 0.0 or p["T_drag_1_nm_s_rad"] > 0.0 or p["T_drag_2_nm_s2_rad2"] > 0.0) else 0
    p["inv_w_drag_eps"] = 1.0 / p["w_drag_eps_rad_s"]
    # electrohydraulic actuator (plant.actuator); the PI design is plant.params.eh_design's
    p["eh_K_orifice"] = p["eh_discharge_coeff"] * p["eh_port_width_m"] * math.sqrt(2.0 / p["eh_rho_oil_kg_m3"])
    p["eh_c_flow_force"] = p["eh_discharge_coeff"] * p["eh_velocity_coeff"] * p["eh_port_width_m"] * math.cos(p["eh_jet_angle_rad"])
    p["eh_dp_lam2"] = p["eh_dp_laminar_pa"] * p["eh_dp_laminar_pa"]
    p["eh_inv_m_spool"] = 1.0 / p["eh_m_spool_kg"]
    p["eh_inv_m_piston"] = 1.0 / p["eh_m_piston_kg"]
    p["eh_inv_tau_i"] = 1.0 / p["eh_tau_i_s"]
    p["eh_i_null"] = p["eh_F_spool_preload_n"] / p["eh_k_force_n_a"]
    dp_nom = 0.5 * (p["eh_p_line_pa"] - p["eh_p_tank_pa"])
    kv_eff = p["eh_k_spool_n_m"] + p["eh_c_flow_force"] * dp_nom
    f_nom = dp_nom / math.sqrt(math.sqrt(dp_nom * dp_nom + p["eh_dp_lam2"]))
    gain_mm_s_a = p["eh_k_force_n_a"] / kv_eff * p["eh_K_orifice"] * f_nom / p["eh_A_piston_m2"] * 1e3
    p["eh_kp_a_mm"] = 1.0 / (p["tau_x_s"] * gain_mm_s_a)
    p["eh_ki_a_mm_s"] = p["eh_kp_a_mm"] * p["eh_pi_zero_1_s"]
    # toothed wheels: edges per revolution (0 = ideal sensor) and nominal pitch
    teeth = (p["teeth_e"], p["teeth_c"], p["teeth_w"])
    gaps = (p["gap_teeth_e"], 0, 0)
    p["tw_on"] = 0
    for j in range(3):
        if teeth[j] > 0:
            p["tw_n_edges"][j] = teeth[j] - gaps[j]
            p["tw_pitch"][j] = 2.0 * math.pi / teeth[j]
            p["tw_on"] = 1
        else:
            p["tw_n_edges"][j] = 0
            p["tw_pitch"][j] = 0.0
    p["k_lin"] = p["T_c_gain"] * p["T_c_full_nm"] / (p["x_full_mm"] - p["x_kiss_mm"] - 0.5 * p["x_toe_mm"])
    p["c_toe"] = p["k_lin"] / (2.0 * p["x_toe_mm"])
    alpha = math.atan(p["grade_pct"] * 0.01)
    g = 9.81
    p["F_roll_n"] = p["c_rr"] * p["m_kg"] * g * math.cos(alpha)
    p["F_grade_n"] = p["m_kg"] * g * math.sin(alpha)
    p["c_aero"] = 0.5 * p["rho_air_kg_m3"] * p["cd_a_m2"]
    p["inv_v_roll_eps"] = 1.0 / p["v_roll_eps_m_s"]
    p["n_disengage"] = int(round(p["t_disengage_s"] / p["dt_s"]))
    p["inv_res_w_e"] = 1.0 / p["res_w_e_rad_s"]
    p["inv_res_w_c"] = 1.0 / p["res_w_c_rad_s"]
    p["inv_res_w_w"] = 1.0 / p["res_w_w_rad_s"]
    p["inv_res_x_c"] = 1.0 / p["res_x_c_mm"]
    p["inv_res_T_e"] = 1.0 / p["res_T_e_nm"]
    # the exact locked tick (plant.exact): with the default models only, else RK4 throughout
    p["ex_on"] = 1 if (p["integrator"] == 0 and p["actuator_model"] != EH and p["tw_on"] == 0 and p["drag_on"] == 0) else 0
    exact_init(p, N_GEARS)
    exact_slip_init(p, N_GEARS)


@njit
def load_torque_nm(p, w_w):
    """Road load at the wheels, N m: rolling resistance (regularised sign), drag, grade."""
    v = p["r_w_m"] * w_w
    roll = v * p["inv_v_roll_eps"]
    if roll > 1.0:
        roll = 1.0
    elif roll < -1.0:
        roll = -1.0
    return p["r_w_m"] * (p["F_roll_n"] * roll + p["c_aero"] * v * abs(v) + p["F_grade_n"])


@njit
def engine_drag_nm(p, w_e):
    """Engine drag torque (friction and pumping), N m: T_drag_0 sat(w_e / w_drag_eps) +
    T_drag_1 w_e + T_drag_2 w_e |w_e| (the constant part regularised so a stopped engine rests)."""
    r = w_e * p["inv_w_drag_eps"]
    if r > 1.0:
        r = 1.0
    elif r < -1.0:
        r = -1.0
    return p["T_drag_0_nm"] * r + (p["T_drag_1_nm_s_rad"] + p["T_drag_2_nm_s2_rad2"] * abs(w_e)) * w_e


@njit
def _deriv(p, dw, s, T_e, ds):
    """Time derivative of the state `s` into `ds` in the current configuration, with engine
    torque T_e (N m); all but the actuator's ds[S_XC] (`_act_deriv`)."""
    gear = dw["gear"]
    w_e = s[S_WE]
    w_c = s[S_WC]
    w_w = s[S_WW]
    T_drag = engine_drag_nm(p, w_e) if p["drag_on"] == 1 else 0.0
    T_net = T_e - T_drag

    T_s = 0.0
    T_s_w = 0.0  # synchronizer reaction at the wheels
    if gear > 0:
        inv_i = p["inv_i_tot"][gear]
        rel = w_c * inv_i - w_w
        T_sh_w = p["k_tw"] * s[S_TH] + p["beta_tw"] * rel
        T_sh_c = T_sh_w * inv_i
        ds[S_TH] = rel
        ds[S_EDAMP] = p["beta_tw"] * rel * rel
        ds[S_ESYNC] = 0.0
    else:
        T_sh_w = 0.0
        T_sh_c = 0.0
        ds[S_TH] = 0.0
        ds[S_EDAMP] = 0.0
        tg = dw["gear_target"]
        if tg > 0 and dw["T_s_cmd_nm"] > 0.0:
            i_t = p["i_tot"][tg]
            dv = i_t * w_w - w_c
            # the cone pulls toward the gear's speed, in the direction taken at the substep's
            # start (held, like the clutch's slip_dir): a crossing inside the substep is located
            # and engages the gear (_engage_if_synchronized), it never chatters
            T_s = dw["T_s_cmd_nm"] * dw["sync_dir"]
            T_s_w = -i_t * T_s
            ds[S_ESYNC] = T_s * dv
        else:
            ds[S_ESYNC] = 0.0

    if dw["locked"] == 1:
        acc = (T_net + T_s - T_sh_c) * p["inv_J_ec"]
        ds[S_WE] = acc
        ds[S_WC] = acc
        T_c = T_net - p["J_e"] * acc
        ds[S_ECL] = 0.0
    else:
        T_c = clutch_capacity_nm(p, s[S_XC]) * dw["slip_dir"]
        ds[S_WE] = (T_net - T_c) * p["inv_J_e"]
        ds[S_WC] = (T_c + T_s - T_sh_c) * p["inv_J_c"]
        ds[S_ECL] = T_c * (w_e - w_c)

    T_l = load_torque_nm(p, w_w)
    ds[S_WW] = (T_sh_w + T_s_w - T_l) * p["inv_J_w"]
    ds[S_EENG] = T_e * w_e
    ds[S_EDRAG] = T_drag * w_e
    ds[S_ELOAD] = T_l * w_w

    dw["aux_T_c_nm"] = T_c
    dw["aux_T_sh_c_nm"] = T_sh_c
    dw["aux_T_sh_w_nm"] = T_sh_w
    dw["aux_T_s_nm"] = T_s
    dw["aux_dw_w"] = ds[S_WW]
    dw["aux_T_drag_nm"] = T_drag


@njit
def _rk4(p, dw, h, dec_half, dec_full):
    """One classical RK4 step of length h (s) in the current configuration. The engine torque
    at the stages is the exact solution of its lag under the held command (`torque_stage_decays`
    of this tick's path: exact at the end, exact impulse over the step). Two bodies, one per
    actuator model, so that the first-order model's loops stay as tight as they were."""
    cmd = dw["T_e_cmd_nm"]
    T0 = dw["T_e_nm"]
    dw["T_e_save_nm"] = T0
    T_half = cmd + (T0 - cmd) * dec_half
    T_full = cmd + (T0 - cmd) * dec_full
    if p["actuator_model"] == EH:
        _rk4_eh(p, dw, h, T0, T_half, T_full)
    else:
        _rk4_fo(p, dw, h, T0, T_half, T_full)
    dw["T_e_nm"] = T_full
    if p["tw_on"] == 1:
        # the shaft angles, RK4 of dtheta/dt = w: h w0 + h^2 / 6 (k1 + k2 + k3) of that speed
        ang = dw["ang"]
        a0 = dw["ang_save"]
        s0 = dw["s_save"]
        k1 = dw["k1"]
        k2 = dw["k2"]
        k3 = dw["k3"]
        c2 = h * h * (1.0 / 6.0)
        for j in range(3):  # S_WE, S_WC, S_WW are 0, 1, 2
            a0[j] = ang[j]
            ang[j] = a0[j] + h * s0[j] + c2 * (k1[j] + k2[j] + k3[j])


@njit
def _rk4_fo(p, dw, h, T0, T_half, T_full):
    """RK4 with the first-order actuator (engine torques at the stages given)."""
    s = dw["s"]
    s0 = dw["s_save"]
    t = dw["s_tmp"]
    k1 = dw["k1"]
    k2 = dw["k2"]
    k3 = dw["k3"]
    k4 = dw["k4"]
    x_ref = dw["x_ref_mm"]
    for i in range(N_S):
        s0[i] = s[i]
    _deriv(p, dw, s0, T0, k1)
    k1[S_XC] = fo_rate(p, x_ref, s0[S_XC])
    for i in range(N_S):
        t[i] = s0[i] + 0.5 * h * k1[i]
    _deriv(p, dw, t, T_half, k2)
    k2[S_XC] = fo_rate(p, x_ref, t[S_XC])
    for i in range(N_S):
        t[i] = s0[i] + 0.5 * h * k2[i]
    _deriv(p, dw, t, T_half, k3)
    k3[S_XC] = fo_rate(p, x_ref, t[S_XC])
    for i in range(N_S):
        t[i] = s0[i] + h * k3[i]
    _deriv(p, dw, t, T_full, k4)
    k4[S_XC] = fo_rate(p, x_ref, t[S_XC])
    c = h * (1.0 / 6.0)
    for i in range(N_S):
        s[i] = s0[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit
def _rk4_eh(p, dw, h, T0, T_half, T_full):
    """RK4 with the electrohydraulic actuator: its states dw["e"] in the same stages, then its
    end stops."""
    s = dw["s"]
    s0 = dw["s_save"]
    t = dw["s_tmp"]
    k1 = dw["k1"]
    k2 = dw["k2"]
    k3 = dw["k3"]
    k4 = dw["k4"]
    e = dw["e"]
    e0 = dw["e_save"]
    et = dw["e_tmp"]
    q1 = dw["q1"]
    q2 = dw["q2"]
    q3 = dw["q3"]
    q4 = dw["q4"]
    x_ref = dw["x_ref_mm"]
    for i in range(N_S):
        s0[i] = s[i]
    for i in range(N_EH):
        e0[i] = e[i]
    _deriv(p, dw, s0, T0, k1)
    k1[S_XC] = eh_deriv(p, x_ref, s0[S_XC], e0, q1)
    for i in range(N_S):
        t[i] = s0[i] + 0.5 * h * k1[i]
    for i in range(N_EH):
        et[i] = e0[i] + 0.5 * h * q1[i]
    _deriv(p, dw, t, T_half, k2)
    k2[S_XC] = eh_deriv(p, x_ref, t[S_XC], et, q2)
    for i in range(N_S):
        t[i] = s0[i] + 0.5 * h * k2[i]
    for i in range(N_EH):
        et[i] = e0[i] + 0.5 * h * q2[i]
    _deriv(p, dw, t, T_half, k3)
    k3[S_XC] = eh_deriv(p, x_ref, t[S_XC], et, q3)
    for i in range(N_S):
        t[i] = s0[i] + h * k3[i]
    for i in range(N_EH):
        et[i] = e0[i] + h * q3[i]
    _deriv(p, dw, t, T_full, k4)
    k4[S_XC] = eh_deriv(p, x_ref, t[S_XC], et, q4)
    c = h * (1.0 / 6.0)
    for i in range(N_S):
        s[i] = s0[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for i in range(N_EH):
        e[i] = e0[i] + c * (q1[i] + 2.0 * q2[i] + 2.0 * q3[i] + q4[i])
    eh_stops(p, s, S_XC, e)


@njit
def _rk4_part(p, dw, h):
    """RK4 over a part h (s) of a substep (after a located lock-up)."""
    a, d = torque_stage_decays(h, dw["T_e_inv_tau"])
    _rk4(p, dw, h, a, d)


@njit
def _restore_substep_start(p, dw):
    """Back to the state saved by the last _rk4 (the substep's start)."""
    s = dw["s"]
    s0 = dw["s_save"]
    for i in range(N_S):
        s[i] = s0[i]
    dw["T_e_nm"] = dw["T_e_save_nm"]
    if p["actuator_model"] == EH:
        for i in range(N_EH):
            dw["e"][i] = dw["e_save"][i]
    if p["tw_on"] == 1:
        for j in range(3):
            dw["ang"][j] = dw["ang_save"][j]


@njit
def _holding_torque_nm(p, dw):
    """Clutch torque needed to keep w_e = w_c in the present state (evaluated as if locked)."""
    was = dw["locked"]
    dw["locked"] = 1
    _deriv(p, dw, dw["s"], dw["T_e_nm"], dw["k1"])
    dw["locked"] = was
    return dw["aux_T_c_nm"]


@njit
def _try_lock(p, dw):
    """At zero slip: lock if the holding torque is within the capacity, else slip the other way.
    Returns 1 if the clutch locked."""
    T_hold = _holding_torque_nm(p, dw)
    if abs(T_hold) <= clutch_capacity_nm(p, dw["s"][S_XC]):
        dw["locked"] = 1
        dw["n_lockups"] += 1
        return 1
    dw["locked"] = 0
    dw["slip_dir"] = 1 if T_hold > 0.0 else -1
    return 0


@njit
def _sync_mismatch(p, dw, s):
    """Speed the synchronizer still has to close, rad/s: w_c - i_t w_w toward the commanded
    gear in neutral (0 otherwise)."""
    tg = dw["gear_target"]
    if dw["gear"] != 0 or tg <= 0:
        return 0.0
    return s[S_WC] - p["i_tot"][tg] * s[S_WW]


@njit
def _engage(p, dw):
    """The dog teeth mesh: the gear is in. The halfshaft is unloaded in neutral (its twist is 0
    since the pull-out) and keeps that twist: the car's torque is continuous across the
    engagement once the cone has closed the speed difference."""
    dw["gear"] = dw["gear_target"]
    dw["gear_target"] = 0
    dw["n_engagements"] += 1


@njit
def _engage_if_synchronized(p, dw, h, dv0, lock_located):
    """After a substep of length h (s) in neutral toward a gear: the sleeve goes through when the
    cone has brought the speed difference dv = w_c - i_t w_w to zero, i.e. dv crossed zero
    inside the substep (located like a lock-up: integrated up to the crossing, the residual
    removed conserving momentum, the rest of the substep in gear), or when |dv| is below
    w_sync_tol (the chamfers index through; that rest closes through the halfshaft's damping,
    an impulse of J dv, its energy in E_damp). Returns status bits."""
    s = dw["s"]
    dv1 = _sync_mismatch(p, dw, s)
    theta = 1.0
    if abs(dv1) < p["w_sync_tol_rad_s"]:
        _engage(p, dw)
        return ST_GEAR_ENGAGED
    if dv0 * dv1 >= 0.0:
        return 0
    if not lock_located:
        theta = dv0 / (dv0 - dv1)
        _restore_substep_start(p, dw)
        if theta > 0.0:
            _rk4_part(p, dw, theta * h)
    # the cone's last bit of slip: clutch-shaft side and car meet at their common speed
    i_t = p["i_tot"][dw["gear_target"]]
    j_c = p["J_c"] + (p["J_e"] if dw["locked"] == 1 else 0.0)
    j_w = p["J_v"] / (i_t * i_t)
    w = (j_c * s[S_WC] + j_w * i_t * s[S_WW]) / (j_c + j_w)
    d_c = s[S_WC] - w
    d_w = i_t * s[S_WW] - w
    dw["E_event_J"] += 0.5 * (j_c * d_c * d_c + j_w * d_w * d_w)
    s[S_WC] = w
    if dw["locked"] == 1:
        s[S_WE] = w
    s[S_WW] = w / i_t
    _engage(p, dw)
    if not lock_located and theta < 1.0:
        _rk4_part(p, dw, (1.0 - theta) * h)
    return ST_GEAR_ENGAGED


@njit
def _substep(p, dw, h):
    """Advance h seconds, handling clutch breakaway, lock-up and gear engagement. Returns status bits."""
    status = 0
    s = dw["s"]
    dv0 = _sync_mismatch(p, dw, s)
    dw["sync_dir"] = -1 if dv0 > 0.0 else (1 if dv0 < 0.0 else 0)
    if dw["locked"] == 1:
        T_hold = _holding_torque_nm(p, dw)
        if abs(T_hold) > clutch_capacity_nm(p, s[S_XC]):
            dw["locked"] = 0
            dw["slip_dir"] = 1 if T_hold > 0.0 else -1
            status |= ST_CLUTCH_UNLOCKED
    _rk4(p, dw, h, dw["T_e_dec_half"], dw["T_e_dec_full"])
    if dw["locked"] == 0:
        s0 = dw["s_save"]
        slip0 = s0[S_WE] - s0[S_WC]
        slip1 = s[S_WE] - s[S_WC]
        if slip1 * dw["slip_dir"] <= 0.0:
            # locate the zero crossing (linear in slip), integrate up to it, then decide
            theta = 0.0
            if slip0 != slip1:
                theta = slip0 / (slip0 - slip1)
                if theta < 0.0:
                    theta = 0.0
                elif theta > 1.0:
                    theta = 1.0
            _restore_substep_start(p, dw)
            if theta > 0.0:
                _rk4_part(p, dw, theta * h)
            # momentum-conserving snap of the (tiny) residual slip; its energy is clutch loss
            w = (p["J_e"] * s[S_WE] + p["J_c"] * s[S_WC]) * p["inv_J_ec"]
            d_e = s[S_WE] - w
            d_c = s[S_WC] - w
            s[S_ECL] += 0.5 * (p["J_e"] * d_e * d_e + p["J_c"] * d_c * d_c)
            s[S_WE] = w
            s[S_WC] = w
            if _try_lock(p, dw) == 1:
                status |= ST_CLUTCH_LOCKED
            if theta < 1.0:
                _rk4_part(p, dw, (1.0 - theta) * h)
    if dw["gear"] == 0 and dw["gear_target"] > 0:
        status |= _engage_if_synchronized(p, dw, h, dv0, (status & ST_CLUTCH_LOCKED) != 0)
    # an engine cannot turn backwards
    if s[S_WE] < 0.0:
        if dw["locked"] == 1:
            # the stopped engine holds the clutch shaft too; the clutch stays locked (the next
            # substep's breakaway check lets it slip if the shaft torque exceeds the capacity)
            dw["E_event_J"] += 0.5 * (p["J_e"] * s[S_WE] * s[S_WE] + p["J_c"] * s[S_WC] * s[S_WC])
            s[S_WC] = 0.0
        else:
            dw["E_event_J"] += 0.5 * p["J_e"] * s[S_WE] * s[S_WE]
        s[S_WE] = 0.0
    return status


@njit
def _accept_commands(p, dw, u):
    """Validate and hold the commands (zero-order hold); saturate to the physical limits."""
    bad = 0
    T = u["T_e_ref_nm"]
    if math.isfinite(T):
        if T > p["T_e_max_nm"]:
            T = p["T_e_max_nm"]
        elif T < p["T_e_min_nm"]:
            T = p["T_e_min_nm"]
        dw["T_e_cmd_nm"] = T
    else:
        bad = 1
    x = u["x_c_ref_mm"]
    if math.isfinite(x):
        if x > p["x_full_mm"]:
            x = p["x_full_mm"]
        elif x < 0.0:
            x = 0.0
        dw["x_ref_mm"] = x
    else:
        bad = 1
    ts = u["T_s_ref_nm"]
    if math.isfinite(ts):
        if ts > p["T_s_max_nm"]:
            ts = p["T_s_max_nm"]
        elif ts < 0.0:
            ts = 0.0
        dw["T_s_cmd_nm"] = ts
    else:
        bad = 1
    g = u["gear_cmd"]
    if 0 <= g <= N_GEARS:
        dw["gear_cmd"] = g
    else:
        bad = 1
    if bad:
        dw["n_bad_inputs"] += 1
        return ST_BAD_INPUT
    return 0


@njit
def _gearbox_tick(p, dw):
    """Shift fork logic at the start of a tick. Returns status bits."""
    status = 0
    g_cmd = dw["gear_cmd"]
    if dw["gear"] > 0 and g_cmd != dw["gear"]:
        if dw["disengage_ticks"] < p["n_disengage"]:
            dw["disengage_ticks"] += 1
        if dw["disengage_ticks"] >= p["n_disengage"]:
            _deriv(p, dw, dw["s"], dw["T_e_nm"], dw["k1"])
            if abs(dw["aux_T_sh_c_nm"]) < p["T_disengage_max_nm"]:
                th = dw["s"][S_TH]
                dw["E_event_J"] += 0.5 * p["k_tw"] * th * th
                dw["s"][S_TH] = 0.0
                dw["gear"] = 0
                dw["disengage_ticks"] = 0
            else:
                status |= ST_DISENGAGE_REFUSED
    else:
        dw["disengage_ticks"] = 0
    dw["gear_target"] = g_cmd if dw["gear"] == 0 else 0
    if dw["gear"] == 0 and g_cmd > 0:
        s = dw["s"]
        if abs(s[S_WC] - p["i_tot"][g_cmd] * s[S_WW]) < p["w_sync_tol_rad_s"]:
            # speeds already match: the gear goes in before any synchronizer torque acts
            _engage(p, dw)
            status |= ST_GEAR_ENGAGED
        elif dw["T_s_cmd_nm"] <= 0.0:
            status |= ST_ENGAGE_BLOCKED
    return status


@njit
def _engine_tick(p, dw):
    """Engine torque command after the ECU's limits (stall latch, rev limiter), and this tick's
    path toward it: a cut (command below the torque) follows the ignition's lag, a rise the air
    path's; a path with no lag jumps to the command (Te = Te_ref, the paper's ideal engine)."""
    s = dw["s"]
    if dw["stalled"] == 0 and s[S_WE] < p["w_e_stall_rad_s"]:
        dw["stalled"] = 1
    if dw["stalled"] == 1:
        dw["T_e_cmd_nm"] = 0.0
    elif s[S_WE] > p["w_e_max_rad_s"] and dw["T_e_cmd_nm"] > 0.0:
        dw["T_e_cmd_nm"] = 0.0
    cmd = dw["T_e_cmd_nm"]
    if cmd < dw["T_e_nm"]:
        lagged = p["tau_cut"] > 0.0
        dw["T_e_inv_tau"] = p["inv_tau_cut"]
        dw["T_e_dec_half"] = p["dec_cut_half"]
        dw["T_e_dec_full"] = p["dec_cut_full"]
    else:
        lagged = p["tau_e_s"] > 0.0
        dw["T_e_inv_tau"] = p["inv_tau_rise"]
        dw["T_e_dec_half"] = p["dec_rise_half"]
        dw["T_e_dec_full"] = p["dec_rise_full"]
    if not lagged:
        dw["T_e_nm"] = cmd
    return ST_STALLED if dw["stalled"] == 1 else 0


@njit
def kinetic_energy_j(p, dw):
    """Kinetic energy of the three inertias plus the halfshaft's elastic energy, J."""
    s = dw["s"]
    e = 0.5 * (p["J_e"] * s[S_WE] * s[S_WE] + p["J_c"] * s[S_WC] * s[S_WC] + p["J_v"] * s[S_WW] * s[S_WW])
    return e + 0.5 * p["k_tw"] * s[S_TH] * s[S_TH]


@njit
def _outputs(p, dw, y, status):
    s = dw["s"]
    T_e = dw["T_e_nm"]
    _deriv(p, dw, s, T_e, dw["k1"])  # forces and accelerations at the end of the tick
    nw = p["noise_w_rad_s"]
    nx = p["noise_x_mm"]
    e_w = nw * gaussian(dw) if nw > 0.0 else 0.0
    e_c = nw * gaussian(dw) if nw > 0.0 else 0.0
    e_v = nw * gaussian(dw) if nw > 0.0 else 0.0
    e_x = nx * gaussian(dw) if nx > 0.0 else 0.0
    w_e = s[S_WE]
    w_c = s[S_WC]
    w_w = s[S_WW]
    if p["tw_on"] == 1:
        t_now = dw["tick"] * p["dt_s"]
        if p["tw_n_edges"][0] > 0:
            w_e = tooth_speed(p, dw, 0, t_now)
        if p["tw_n_edges"][1] > 0:
            w_c = tooth_speed(p, dw, 1, t_now)
        if p["tw_n_edges"][2] > 0:
            w_w = tooth_speed(p, dw, 2, t_now)
    y["w_e_meas_rad_s"] = quantise(w_e + e_w, p["inv_res_w_e"], p["res_w_e_rad_s"])
    y["w_c_meas_rad_s"] = quantise(w_c + e_c, p["inv_res_w_c"], p["res_w_c_rad_s"])
    y["w_w_meas_rad_s"] = quantise(w_w + e_v, p["inv_res_w_w"], p["res_w_w_rad_s"])
    y["x_c_meas_mm"] = quantise(s[S_XC] + e_x, p["inv_res_x_c"], p["res_x_c_mm"])
    y["T_e_est_nm"] = quantise(p["T_e_est_gain"] * T_e + p["T_e_est_offset_nm"], p["inv_res_T_e"], p["res_T_e_nm"])
    y["gear_meas"] = dw["gear"]
    y["w_e_rad_s"] = s[S_WE]
    y["w_c_rad_s"] = s[S_WC]
    y["w_w_rad_s"] = s[S_WW]
    y["x_c_mm"] = s[S_XC]
    y["T_e_nm"] = T_e
    y["T_c_nm"] = dw["aux_T_c_nm"]
    y["T_s_nm"] = dw["aux_T_s_nm"]
    y["T_shaft_nm"] = dw["aux_T_sh_w_nm"]
    y["gear"] = dw["gear"]
    y["locked"] = dw["locked"]
    y["stalled"] = dw["stalled"]
    y["v_m_s"] = p["r_w_m"] * s[S_WW]
    y["a_m_s2"] = p["r_w_m"] * dw["aux_dw_w"]
    y["twist_rad"] = s[S_TH]
    y["E_engine_J"] = s[S_EENG]
    y["E_clutch_J"] = s[S_ECL]
    y["E_sync_J"] = s[S_ESYNC]
    y["E_damp_J"] = s[S_EDAMP]
    y["E_load_J"] = s[S_ELOAD]
    y["E_event_J"] = dw["E_event_J"]
    y["E_kin_J"] = kinetic_energy_j(p, dw)
    y["status"] = status
    y["T_drag_nm"] = dw["aux_T_drag_nm"]
    y["E_drag_J"] = s[S_EDRAG]
    y["p_A_pa"] = dw["e"][E_P]
    y["i_valve_a"] = dw["e"][E_I]


@njit
def plant_reset(p, dw, y, gear, w_e_rad_s, w_c_rad_s, w_w_rad_s, x_c_mm, T_e_nm):
    """Put the plant in a steady initial state and fill `y` with its outputs.

    gear: 0..5; speeds in rad/s; x_c_mm bearing position; T_e_nm engine torque (also the held
    command). The clutch starts locked if the speeds are equal and it can carry the torque. In a
    gear, the halfshaft starts with the twist of the rigid driveline accelerating under T_e and
    the road load, so the run starts without a jolt.
    Returns status bits.
    """
    for i in range(N_S):
        dw["s"][i] = 0.0
    s = dw["s"]
    s[S_WE] = w_e_rad_s
    s[S_WC] = w_c_rad_s
    s[S_WW] = w_w_rad_s
    s[S_XC] = x_c_mm
    dw["T_e_nm"] = T_e_nm
    dw["T_e_save_nm"] = T_e_nm
    for i in range(N_EH):
        dw["e"][i] = 0.0
    if p["actuator_model"] == EH:
        eh_equilibrium(p, x_c_mm, dw["e"])  # at rest at x_c, holding it
    tooth_reset(p, dw, s)
    dw["gear"] = gear
    dw["gear_cmd"] = gear
    dw["gear_target"] = 0
    dw["sync_dir"] = 0
    dw["T_e_cmd_nm"] = T_e_nm
    dw["x_ref_mm"] = x_c_mm
    dw["T_s_cmd_nm"] = 0.0
    dw["disengage_ticks"] = 0
    dw["stalled"] = 0
    dw["tick"] = 0
    dw["E_event_J"] = 0.0
    dw["n_lockups"] = 0
    dw["n_engagements"] = 0
    dw["n_exact_ticks"] = 0
    dw["n_bad_inputs"] = 0
    dw["rng"] = p["noise_seed"]
    if gear > 0:
        # quasi-static twist: the shaft torque of the rigid driveline accelerating under T_e
        # and the road load, so that a run starts without a jolt
        i = p["i_tot"][gear]
        T_l = load_torque_nm(p, w_w_rad_s)
        T_net = T_e_nm - engine_drag_nm(p, w_e_rad_s)
        a_w = (T_net * i - T_l) / (p["J_v"] + (p["J_e"] + p["J_c"]) * i * i)
        s[S_TH] = (T_l + p["J_v"] * a_w) / p["k_tw"]
    dw["slip_dir"] = 1 if w_e_rad_s >= w_c_rad_s else -1
    dw["locked"] = 0
    if w_e_rad_s == w_c_rad_s:
        _try_lock(p, dw)
    status = _engine_tick(p, dw)
    _outputs(p, dw, y, status)
    return status


@njit
def _locked_tick_exact(p, dw):
    """The whole tick of a clutch locked in a gear in one exact step (plant.exact); False,
    with nothing changed, near a breakaway or a stopping engine (RK4 does that tick)."""
    s = dw["s"]
    g = dw["gear"]
    inv_i = p["inv_i_tot"][g]
    h = p["dt_s"]
    w0 = s[S_WE]
    ww0 = s[S_WW]
    th0 = s[S_TH]
    cmd = dw["T_e_cmd_nm"]
    z0 = dw["T_e_nm"] - cmd
    path = 1 if (dw["T_e_inv_tau"] == p["inv_tau_cut"] and p["inv_tau_cut"] != p["inv_tau_rise"]) else 0
    tl0 = load_torque_nm(p, ww0)
    end = dw["k2"]  # scratch: the RK4 stage records are free between substeps
    mid = dw["k3"]
    # predictor with the load held, then the load's parabola through start, middle and end
    propagate(p, g, 0, path, w0, ww0, th0, cmd, tl0, 0.0, 0.0, z0, end)
    propagate(p, g, 1, path, w0, ww0, th0, cmd, tl0, 0.0, 0.0, z0, mid)
    tlm = load_torque_nm(p, mid[1])
    tl1 = load_torque_nm(p, end[1])
    a1 = (4.0 * tlm - tl1 - 3.0 * tl0) * p["inv_dt"]
    a2 = 2.0 * (tl1 - 2.0 * tlm + tl0) * p["inv_dt2"]
    propagate(p, g, 0, path, w0, ww0, th0, cmd, tl0, a1, a2, z0, end)
    propagate(p, g, 1, path, w0, ww0, th0, cmd, tl0, a1, a2, z0, mid)
    x_ref = dw["x_ref_mm"]
    x0 = s[S_XC]
    xm = fo_exact(p, x0, x_ref, 0.5 * h, p["ex_x_dec"][1])
    x1 = fo_exact(p, xm, x_ref, 0.5 * h, p["ex_x_dec"][1])
    T0 = cmd + z0
    Tm = cmd + z0 * p["ex_dec"][path, 1]  # the engine torque (the holding torque's checks)
    T1 = cmd + z0 * p["ex_dec"][path, 0]
    if min(w0, mid[0], end[0]) < W_MARGIN_RAD_S or capacity_region(p, x0) != capacity_region(p, x1):
        return False
    H0 = holding_nm(p, inv_i, w0, ww0, th0, T0)
    Hm = holding_nm(p, inv_i, mid[0], mid[1], mid[2], Tm)
    H1 = holding_nm(p, inv_i, end[0], end[1], end[2], T1)
    c0 = clutch_capacity_nm(p, x0)
    cm = clutch_capacity_nm(p, xm)
    c1 = clutch_capacity_nm(p, x1)
    if quad_min(c0 - H0, cm - Hm, c1 - H1) < CAP_MARGIN_NM or quad_min(c0 + H0, cm + Hm, c1 + H1) < CAP_MARGIN_NM:
        return False
    # damping and load by Simpson's rule over the exact trajectory (the load as the dynamics
    # took it); the engine's work from the state change (plant.exact)
    c6 = h * (1.0 / 6.0)
    rel0 = w0 * inv_i - ww0
    relm = mid[0] * inv_i - mid[1]
    rel1 = end[0] * inv_i - end[1]
    d_damp = c6 * p["beta_tw"] * (rel0 * rel0 + 4.0 * relm * relm + rel1 * rel1)
    d_load = c6 * (tl0 * ww0 + 4.0 * (tl0 + 0.5 * h * a1 + 0.25 * h * h * a2) * mid[1] + (tl0 + h * a1 + h * h * a2) * end[1])
    d_kin = 0.5 * ((p["J_e"] + p["J_c"]) * (end[0] - w0) * (end[0] + w0) + p["J_v"] * (end[1] - ww0) * (end[1] + ww0)
                   + p["k_tw"] * (end[2] - th0) * (end[2] + th0))
    s[S_EENG] += d_kin + d_damp + d_load
    s[S_EDAMP] += d_damp
    s[S_ELOAD] += d_load
    s[S_WE] = end[0]
    s[S_WC] = end[0]
    s[S_WW] = end[1]
    s[S_TH] = end[2]
    s[S_XC] = x1
    dw["T_e_nm"] = T1
    return True


@njit
def _unlocked_tick_exact(p, dw):
    """The whole tick of an unlocked clutch (slipping or open, in a gear or in neutral) in one
    exact step (plant.exact_slip); False, with nothing changed, where something happens inside
    the tick (RK4 does that tick)."""
    s = dw["s"]
    g = dw["gear"]
    h = p["dt_s"]
    # the bearing on one branch of its model and in one region of the characteristic
    x0 = s[S_XC]
    x_ref = dw["x_ref_mm"]
    e = x_ref - x0
    band = p["x_rate_max_mm_s"] * p["tau_x_s"]
    ramp = abs(e) > band
    r = 0.0
    if ramp:
        if abs(e) - band < p["x_rate_max_mm_s"] * h:
            return False  # the rate limit ends inside the tick
        r = p["x_rate_max_mm_s"] if e > 0.0 else -p["x_rate_max_mm_s"]
    x1 = fo_exact(p, x0, x_ref, h, p["ex_x_dec"][0])
    region = capacity_region(p, x0)
    if capacity_region(p, x1) != region:
        return False
    cb = dw["k4"]  # scratch: the RK4 stage records are free between substeps
    cc = dw["s_tmp"]  # the clutch shaft's torque: the clutch's (cb) and the synchronizer's
    end = dw["k1"]
    mid = dw["k2"]
    node = dw["k3"]  # phi_c at the outer Gauss-Legendre nodes (rows 3)
    capacity_basis(p, region, ramp, x0, x_ref, r, cb)
    sd = 1.0 if dw["slip_dir"] > 0 else -1.0
    for j in range(N_CB):
        cb[j] *= sd  # the clutch torque on the clutch shaft
    # the synchronizer, toward the target gear, with the sign of the speed difference
    tg = dw["gear_target"]
    syncing = g == 0 and tg > 0
    T_s = 0.0
    i_t = 0.0
    dv0 = 0.0
    if syncing:
        i_t = p["i_tot"][tg]
        dv0 = i_t * s[S_WW] - s[S_WC]
        dw["sync_dir"] = 1 if dv0 > 0.0 else (-1 if dv0 < 0.0 else 0)  # the outputs' _deriv
        if dw["T_s_cmd_nm"] > 0.0:
            if dv0 > 0.0:
                T_s = dw["T_s_cmd_nm"]
            elif dv0 < 0.0:
                T_s = -dw["T_s_cmd_nm"]
    T_sw = -i_t * T_s
    # the engine: its own integrator, T_e(t) = cmd + z0 exp(-lambda t) less the clutch
    cmd = dw["T_e_cmd_nm"]
    z0 = dw["T_e_nm"] - cmd
    path = 1 if (dw["T_e_inv_tau"] == p["inv_tau_cut"] and p["inv_tau_cut"] != p["inv_tau_rise"]) else 0
    we0 = s[S_WE]
    wc0 = s[S_WC]
    ww0 = s[S_WW]
    th0 = s[S_TH]
    wem = engine_speed(p, 1, we0, cmd, z0, path, cb)
    we1 = engine_speed(p, 0, we0, cmd, z0, path, cb)
    if min(we0, wem, we1) < W_MARGIN_RAD_S:
        return False
    # the clutch shaft, the car and the halfshaft: predictor with the load held, then the
    # load's parabola through its start, middle and end values
    for j in range(N_CB):
        cc[j] = cb[j]
    cc[0] += T_s
    l0 = T_sw - load_torque_nm(p, ww0)
    propagate_open(p, g, 0, 0, 2, wc0, ww0, th0, cc, l0, 0.0, 0.0, end)
    propagate_open(p, g, 1, 0, 2, wc0, ww0, th0, cc, l0, 0.0, 0.0, mid)
    tl0 = T_sw - l0
    tlm = load_torque_nm(p, mid[1])
    tl1 = load_torque_nm(p, end[1])
    a1 = (4.0 * tlm - tl1 - 3.0 * tl0) * p["inv_dt"]
    a2 = 2.0 * (tl1 - 2.0 * tlm + tl0) * p["inv_dt2"]
    propagate_open(p, g, 0, 0, N_ROWS, wc0, ww0, th0, cc, l0, -a1, -a2, end)
    propagate_open(p, g, 1, 0, N_ROWS, wc0, ww0, th0, cc, l0, -a1, -a2, mid)
    # nothing may happen inside the tick: no lock-up (the slip keeps its sign), no engagement
    sl0 = we0 - wc0
    slm = wem - mid[0]
    sl1 = we1 - end[0]
    if quad_min(sd * sl0, sd * slm, sd * sl1) < SLIP_MARGIN_RAD_S:
        return False
    if syncing:
        sv = 1.0 if dv0 > 0.0 else -1.0
        dvm = i_t * mid[1] - mid[0]
        dv1 = i_t * end[1] - end[0]
        if quad_min(sv * dv0, sv * dvm, sv * dv1) < p["w_sync_tol_rad_s"] + W_SYNC_MARGIN_RAD_S:
            return False
    # the energies (plant.exact_slip): the clutch's work on the engine and on its shaft by the
    # 3-point Gauss-Legendre rule (exact for the degree-5 products of a bearing ramp through the
    # toe), the latter by parts over the angle phi_c the shaft turns (exact), since the shaft's
    # speed carries the halfshaft damping's fast mode; the synchronizer's from the angles; the
    # load's by Simpson's rule (a smooth integrand); the damping's from the shaft side's energy
    # change; the engine's work from the whole state change
    propagate_open(p, g, 2, 3, 4, wc0, ww0, th0, cc, l0, -a1, -a2, node)
    ph_a = node[3]
    propagate_open(p, g, 3, 3, 4, wc0, ww0, th0, cc, l0, -a1, -a2, node)
    ph_b = node[3]
    ta = GL_NODE * h
    tb = h - ta
    hm = 0.5 * h
    we_a = engine_speed(p, 2, we0, cmd, z0, path, cb)
    we_b = engine_speed(p, 3, we0, cmd, z0, path, cb)
    I_e = h * (GL_W_OUTER * (basis_value(p, cb, 2, ta) * we_a + basis_value(p, cb, 3, tb) * we_b)
               + GL_W_MIDDLE * basis_value(p, cb, 1, hm) * wem)
    phc1 = end[3]
    I_c = basis_value(p, cb, 0, h) * phc1 - h * (
        GL_W_OUTER * (basis_rate(p, cb, 2, ta) * ph_a + basis_rate(p, cb, 3, tb) * ph_b)
        + GL_W_MIDDLE * basis_rate(p, cb, 1, hm) * mid[3])
    d_cl = I_e - I_c
    d_sync = T_s * (i_t * end[4] - phc1)
    c6 = h * (1.0 / 6.0)
    d_load = c6 * (tl0 * ww0 + 4.0 * (tl0 + hm * a1 + hm * hm * a2) * mid[1] + (tl0 + h * a1 + h * h * a2) * end[1])
    dE_e = 0.5 * p["J_e"] * (we1 - we0) * (we1 + we0)
    dE_sub = 0.5 * (p["J_c"] * (end[0] - wc0) * (end[0] + wc0) + p["J_v"] * (end[1] - ww0) * (end[1] + ww0)
                    + p["k_tw"] * (end[2] - th0) * (end[2] + th0))
    d_damp = 0.0
    if g > 0:
        d_damp = I_c - d_load - dE_sub
    s[S_EENG] += dE_e + dE_sub + d_cl + d_sync + d_damp + d_load
    s[S_ECL] += d_cl
    s[S_ESYNC] += d_sync
    s[S_EDAMP] += d_damp
    s[S_ELOAD] += d_load
    s[S_WE] = we1
    s[S_WC] = end[0]
    s[S_WW] = end[1]
    s[S_TH] = end[2]
    s[S_XC] = x1
    dw["T_e_nm"] = cmd + z0 * p["ex_dec"][path, 0]
    return True


@njit
def _exact_tick(p, dw):
    """The whole tick in one exact step where the models allow it (`ex_on`) and nothing
    happens inside it; False, with nothing changed, otherwise (RK4 substeps do the tick)."""
    if p["ex_on"] == 0:
        return False
    if dw["locked"] == 1:
        done = dw["gear"] > 0 and _locked_tick_exact(p, dw)
    else:
        done = _unlocked_tick_exact(p, dw)
    if done:
        dw["n_exact_ticks"] += 1
    return done


@njit
def plant_step(p, dw, u, y):
    """Advance one tick under commands `u` (held for the whole tick); fill outputs `y`.
    Returns status bits (ST_*)."""
    status = _accept_commands(p, dw, u)
    status |= _gearbox_tick(p, dw)
    status |= _engine_tick(p, dw)
    h = p["h_s"]
    if p["tw_on"] == 1:
        s = dw["s"]
        t0 = dw["tick"] * p["dt_s"]
        for k in range(p["n_substeps"]):
            for j in range(3):
                dw["ang_sub0"][j] = dw["ang"][j]
                dw["w_sub0"][j] = s[j]
            status |= _substep(p, dw, h)
            tooth_edges(p, dw, s, t0 + k * h, h)
    elif not _exact_tick(p, dw):
        for _ in range(p["n_substeps"]):
            status |= _substep(p, dw, h)
    dw["tick"] += 1
    _outputs(p, dw, y, status)
    return status
