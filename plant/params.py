"""The plant's parameter table: every number of the driveline, clutch, actuator, gearbox,
vehicle and sensors, with unit, allowed range and where it comes from.

`source="paper"` values are Glielmo et al. (2006) Section II (FIAT Stilo 2.4). Everything else
is the project's choice (the paper's Tables I-III and Fig. 2 were lost); docs/plant.md gives the
reasoning. `check_plant_params` validates overrides (numba-free); `plant.plant.make_plant_params`
also fills the derived constants.
"""
from __future__ import annotations

import numpy as np

from blocks.codes import (
    N_GEARS,
    TICK_S,
)
from blocks.params import TICK_FIELD, TICK_FIXED, Param, ParamError, ParamTable

# Clutch actuator models (a scenario's [actuator] model): the code in plant parameter actuator_model
ACTUATOR_MODELS = {"first-order": 0, "electrohydraulic": 1}
ACTUATOR_MODEL_NAMES = {v: k for k, v in ACTUATOR_MODELS.items()}

# Toothed-wheel speed sensors: teeth per revolution at most
MAX_TEETH = 200

# Clutch characteristic per wear state (our choice, Fig. 2 is lost): the kiss point moves out
# and the capacity at full travel drops as the facing wears.
WEAR_CURVES = {
    "a": {"x_kiss_mm": 3.0, "T_c_full_nm": 360.0},  # new
    "b": {"x_kiss_mm": 3.6, "T_c_full_nm": 330.0},  # medium wear
    "c": {"x_kiss_mm": 4.4, "T_c_full_nm": 300.0},  # high wear
}

P = Param
PLANT = ParamTable(
    "plant",
    [
        P("n_substeps", 10, "-", 1, 200, "fixed RK4 substeps per tick (0.1 ms at 1 kHz: stable in every gear)", dtype=np.int64),
        P("integrator", 0, "-", 0, 1, "0 = a tick in which nothing happens (no lock-up, breakaway, engagement, corner of the clutch curve) is one exact step (the linear driveline's matrix exponential, locked or not; the default models only, else RK4), the rest RK4; 1 = RK4 substeps for every tick", dtype=np.int64),
        # driveline, eqs. (1)-(4)
        P("J_e", 0.2, "kg m^2", 0.01, 2.0, "engine + flywheel inertia", "paper"),
        P("J_c", 0.004, "kg m^2", 1e-4, 0.1, "clutch disk + mainshaft + reflected gearbox inertia (Jc + Jeq)", "paper"),
        P("J_w", 133.0, "kg m^2", 10.0, 2000.0, "vehicle + wheels inertia at the wheels", "paper"),
        P("i_d", 3.94, "-", 1.0, 10.0, "final drive (differential) ratio", "paper"),
        P("i_g", (3.08, 2.23, 1.52, 1.16, 0.91), "-", 0.3, 6.0, "gear ratios, 1st to 5th", "paper", shape=(N_GEARS,)),
        P("beta_tw", 295.0, "N m s/rad", 0.0, 5000.0, "halfshaft damping (wheel side)", "paper"),
        P("k_tw", 6200.0, "N m/rad", 100.0, 1e6, "halfshaft stiffness (wheel side)", "paper"),
        # engine
        P("T_e_min_nm", -20.0, "N m", -200.0, 0.0, "engine torque lower limit (drag, fuel cut)"),
        P("T_e_max_nm", 224.0, "N m", 10.0, 1000.0, "engine torque upper limit (Stilo 2.4 peak torque)"),
        P("tau_e_s", 0.0, "s", 0.0, 0.5, "engine torque lag time constant (0 = ideal actuator, as in the paper): the rise (air path) time constant, and the cut's too unless tau_e_cut_s >= 0"),
        P("tau_e_cut_s", -1.0, "s", -1.0, 0.5, "engine torque cut (ignition path) time constant, a few ms in a real engine; negative = the same as tau_e_s (one symmetric lag, as before); 0 = an ideal cut"),
        P("T_drag_0_nm", 0.0, "N m", 0.0, 100.0, "engine drag torque (friction + pumping) at low speed: T_drag = T_drag_0 + T_drag_1 w_e + T_drag_2 w_e^2 (0 = no drag, as in the paper)"),
        P("T_drag_1_nm_s_rad", 0.0, "N m s/rad", 0.0, 1.0, "engine drag torque growth with speed, linear term"),
        P("T_drag_2_nm_s2_rad2", 0.0, "N m s^2/rad^2", 0.0, 0.01, "engine drag torque growth with speed, quadratic term"),
        P("w_drag_eps_rad_s", 5.0, "rad/s", 0.1, 50.0, "the constant drag T_drag_0 builds up over 0..this engine speed (a regularised sign: a stopped engine stays at rest)"),
        P("w_e_max_rad_s", 680.0, "rad/s", 100.0, 2000.0, "rev limiter: positive torque is cut above this speed"),
        P("w_e_stall_rad_s", 40.0, "rad/s", 0.0, 200.0, "below this the engine stalls (torque off, reported)"),
        P("T_e_est_gain", 1.0, "-", 0.5, 1.5, "engine ECU torque estimate = gain * actual + offset"),
        P("T_e_est_offset_nm", 0.0, "N m", -50.0, 50.0, "engine ECU torque estimate offset"),
        # clutch characteristic Tc(x): 0 below x_kiss, quadratic toe over x_toe, then linear to T_c_full at x_full
        P("x_kiss_mm", 3.6, "mm", 0.5, 8.0, "kiss point: bearing position where the disks touch (wear b)"),
        P("x_toe_mm", 0.6, "mm", 0.05, 3.0, "length of the quadratic toe of the characteristic"),
        P("T_c_full_nm", 330.0, "N m", 50.0, 2000.0, "clutch capacity at full travel x_full_mm (wear b)"),
        P("T_c_gain", 1.0, "-", 0.5, 1.5, "capacity multiplier on the whole characteristic: the friction coefficient's spread with temperature and wear (+-20 % in a real car)"),
        P("x_full_mm", 9.0, "mm", 2.0, 12.0, "full travel: clutch fully closed (actuator upper limit)"),
        # clutch actuator, the paper's first-order closed-loop equivalent
        P("tau_x_s", 0.015, "s", 0.001, 0.2, "bearing position loop time constant (the electrohydraulic model's PI is designed for it too)"),
        P("x_rate_max_mm_s", 200.0, "mm/s", 5.0, 5000.0, "bearing position rate limit (first-order model)"),
        P("actuator_model", 0, "-", 0, 1, "clutch actuator model: 0 = first-order closed loop (the paper's equivalent), 1 = electrohydraulic, eqs. (8)-(11) in a PI position loop (a scenario's [actuator] model)", dtype=np.int64),
        # the electrohydraulic actuator, eqs. (8)-(11) (its Table I is lost: every value is ours)
        P("eh_p_line_pa", 3.5e6, "Pa", 5e5, 2e7, "EH: line (supply) pressure p_L"),
        P("eh_p_tank_pa", 0.0, "Pa", 0.0, 5e5, "EH: tank pressure p_T (gauge)"),
        P("eh_bulk_modulus_pa", 1.5e9, "Pa", 1e8, 2.5e9, "EH: oil bulk modulus E"),
        P("eh_rho_oil_kg_m3", 850.0, "kg/m^3", 700.0, 1000.0, "EH: oil density rho"),
        P("eh_A_piston_m2", 7.07e-4, "m^2", 1e-4, 5e-3, "EH: piston area A_p (30 mm bore)"),
        P("eh_V_min_m3", 3e-5, "m^3", 1e-6, 1e-3, "EH: chamber volume at zero stroke V_t (chamber, hose and valve passages)"),
        P("eh_m_piston_kg", 1.0, "kg", 0.05, 20.0, "EH: piston + clutch moving mass M_p + M_c at the bearing"),
        P("eh_b_piston_n_s_m", 1000.0, "N s/m", 0.0, 1e5, "EH: piston viscous friction b_p"),
        P("eh_F_spring_0_n", 1000.0, "N", 0.0, 2e4, "EH: diaphragm spring force at zero stroke (clutch closed): F = F_0 + k_1 z + k_2 z^2, z = x_full - x_c in mm"),
        P("eh_k_spring_n_mm", 166.7, "N/mm", -2000.0, 2000.0, "EH: diaphragm spring force, linear term k_1"),
        P("eh_k2_spring_n_mm2", -13.9, "N/mm^2", -500.0, 500.0, "EH: diaphragm spring force, quadratic term k_2 (the spring's hump: peak 1500 N at 6 mm)"),
        P("eh_m_spool_kg", 0.03, "kg", 1e-3, 1.0, "EH: valve spool + armature mass M_v"),
        P("eh_b_spool_n_s_m", 42.0, "N s/m", 0.0, 1e4, "EH: spool viscous friction b_v"),
        P("eh_k_spool_n_m", 3e4, "N/m", 100.0, 1e6, "EH: spool spring constant K_v"),
        P("eh_F_spool_preload_n", 15.0, "N", 0.0, 1000.0, "EH: spool spring preload F_k0 (the spool is centred at I = F_k0 / K_f)"),
        P("eh_k_force_n_a", 15.0, "N/A", 0.1, 1000.0, "EH: solenoid force constant, F_m = K_f I"),
        P("eh_y_spool_max_m", 5e-4, "m", 1e-5, 5e-3, "EH: spool travel to its stops, either side"),
        P("eh_underlap_m", 1e-6, "m", 0.0, 1e-4, "EH: underlap d of the spool lands (0 = critical centre)"),
        P("eh_port_width_m", 8e-3, "m", 1e-4, 0.05, "EH: control port width w"),
        P("eh_discharge_coeff", 0.61, "-", 0.3, 1.0, "EH: discharge coefficient phi (sharp-edged orifice)"),
        P("eh_velocity_coeff", 0.98, "-", 0.5, 1.0, "EH: velocity coefficient C_v of the jet"),
        P("eh_jet_angle_rad", 1.2043, "rad", 0.0, 1.5708, "EH: jet angle theta of the Bernoulli force, constant (69 deg, von Mises' value)"),
        P("eh_leak_m3_s_pa", 1e-13, "m^3/(s Pa)", 0.0, 1e-10, "EH: leakage coefficient C_lk, chamber to tank"),
        P("eh_dp_laminar_pa", 1e5, "Pa", 1e3, 1e6, "EH: pressure drop below which the orifice flow turns laminar (sqrt regularised)"),
        P("eh_i_max_a", 2.0, "A", 0.1, 10.0, "EH: solenoid current limit (the PI's output range is 0..this)"),
        P("eh_tau_i_s", 5e-4, "s", 1e-5, 0.02, "EH: inner current loop time constant"),
        P("eh_pi_zero_1_s", 5.0, "1/s", 0.0, 100.0, "EH: the position PI's zero, K_i = K_p * this (K_p designed for tau_x_s)"),
        P("eh_i_zone_mm", 0.05, "mm", 0.0, 10.0, "EH: the PI integrates only while the position error is below this (integral zone)"),
        # gearbox and synchronizer
        P("T_s_max_nm", 20.0, "N m", 0.0, 200.0, "synchronizer torque limit on the clutch shaft"),
        P("w_sync_tol_rad_s", 0.1, "rad/s", 0.05, 50.0, "a gear engages when the synchronizer's cone has brought w_c - ig id w_w to zero, or to below this (the rest closes through the halfshaft's damping: beta_tw x this / (ig id) at the wheels, 6 N m in 1st)"),
        P("t_disengage_s", 0.02, "s", 0.0, 0.5, "shift fork time to pull a gear out to neutral"),
        P("T_disengage_max_nm", 20.0, "N m", 0.1, 1000.0, "a gear cannot be pulled out above this shaft torque (clutch side)"),
        # vehicle and road
        P("m_kg", 1265.0, "kg", 300.0, 40000.0, "vehicle mass: rolling resistance, grade, and the inertia beyond m_ref_kg (Stilo)"),
        P("m_ref_kg", 1265.0, "kg", 300.0, 40000.0, "the mass J_w holds: a vehicle of m_kg has J_w + (m_kg - m_ref_kg) r_w^2 at the wheels"),
        P("r_w_m", 0.316, "m", 0.15, 1.0, "wheel rolling radius (205/55 R16)"),
        P("c_rr", 0.012, "-", 0.0, 0.1, "rolling resistance coefficient"),
        P("cd_a_m2", 0.70, "m^2", 0.0, 20.0, "drag coefficient times frontal area"),
        P("rho_air_kg_m3", 1.2, "kg/m^3", 0.5, 1.5, "air density"),
        P("grade_pct", 0.0, "%", -30.0, 30.0, "road grade, positive uphill"),
        P("v_roll_eps_m_s", 0.05, "m/s", 1e-3, 1.0, "speed over which rolling resistance builds up (regularised sign)"),
        # sensors: resolutions equal the scale of their CAN signals in hil/amt.dbc (a test checks)
        P("res_w_e_rad_s", 0.02, "rad/s", 1e-4, 1.0, "engine speed sensor resolution"),
        P("res_w_c_rad_s", 0.02, "rad/s", 1e-4, 1.0, "clutch speed sensor resolution"),
        P("res_w_w_rad_s", 0.01, "rad/s", 1e-4, 1.0, "wheel speed sensor resolution"),
        P("res_x_c_mm", 0.001, "mm", 1e-5, 0.1, "bearing position sensor resolution"),
        P("res_T_e_nm", 0.01, "N m", 1e-4, 1.0, "engine torque estimate resolution"),
        P("noise_w_rad_s", 0.0, "rad/s", 0.0, 10.0, "speed sensor noise, standard deviation"),
        P("noise_x_mm", 0.0, "mm", 0.0, 0.5, "bearing position sensor noise, standard deviation"),
        P("noise_seed", 1, "-", 1, 2147483646, "seed of the sensor noise generator (Park-Miller)", dtype=np.int64),
        # speed sensors as toothed wheels measured by tooth period (0 teeth = the ideal sensor)
        P("teeth_e", 0, "-", 0, MAX_TEETH, "engine speed sensor: teeth of the crank wheel per revolution, the missing ones counted (0 = ideal: the true speed every tick; 60 for a 60-2 wheel)", dtype=np.int64),
        P("gap_teeth_e", 0, "-", 0, 5, "missing teeth of the crank wheel's reference gap (2 for a 60-2 wheel)", dtype=np.int64),
        P("teeth_c", 0, "-", 0, MAX_TEETH, "clutch (input shaft) speed sensor: teeth per revolution (0 = ideal)", dtype=np.int64),
        P("teeth_w", 0, "-", 0, MAX_TEETH, "wheel speed sensor: teeth of the tone ring per revolution (0 = ideal)", dtype=np.int64),
        P("tooth_pitch_error", 0.004, "-", 0.0, 0.25, "tooth edge position error, as a fraction of the pitch (a fixed pattern per tooth, uniform in +-this)"),
        P("tooth_timeout_s", 0.05, "s", 0.001, 1.0, "a toothed-wheel sensor reports 0 when no edge came for this long"),
    ],
    derived=[
        TICK_FIELD,
        ("h_s", np.float64, ()),
        ("inv_dt", np.float64, ()),  # 1 / dt_s and its square, 1/s and 1/s^2 (the exact ticks' load parabola)
        ("inv_dt2", np.float64, ()),
        ("inv_J_e", np.float64, ()),
        ("inv_J_c", np.float64, ()),
        ("inv_J_ec", np.float64, ()),
        ("J_v", np.float64, ()),  # vehicle inertia at the wheels with the mass m_kg, kg m^2
        ("inv_J_w", np.float64, ()),
        ("i_tot", np.float64, (N_GEARS + 1,)),  # index 0 = neutral (unused)
        ("inv_i_tot", np.float64, (N_GEARS + 1,)),
        ("inv_tau_x", np.float64, ()),
        # engine torque paths: the stage factors (a, d) of plant.plant.torque_stage_decays, per path
        ("inv_tau_rise", np.float64, ()),
        ("dec_rise_half", np.float64, ()),
        ("dec_rise_full", np.float64, ()),
        ("inv_tau_cut", np.float64, ()),
        ("dec_cut_half", np.float64, ()),
        ("dec_cut_full", np.float64, ()),
        ("tau_cut", np.float64, ()),
        ("drag_on", np.int64, ()),
        ("inv_w_drag_eps", np.float64, ()),
        # electrohydraulic actuator
        ("eh_K_orifice", np.float64, ()),   # phi w sqrt(2 / rho), m^2/s per sqrt(Pa) per m of opening... per m
        ("eh_c_flow_force", np.float64, ()),  # phi C_v w cos(theta), N per (m Pa)
        ("eh_dp_lam2", np.float64, ()),
        ("eh_inv_m_spool", np.float64, ()),
        ("eh_inv_m_piston", np.float64, ()),
        ("eh_inv_tau_i", np.float64, ()),
        ("eh_i_null", np.float64, ()),
        ("eh_kp_a_mm", np.float64, ()),   # position PI, designed for tau_x_s
        ("eh_ki_a_mm_s", np.float64, ()),
        # toothed wheels: per sensor (engine, clutch, wheel) edges per revolution and nominal pitch
        ("tw_on", np.int64, ()),
        ("tw_n_edges", np.int64, (3,)),
        ("tw_pitch", np.float64, (3,)),
        ("c_toe", np.float64, ()),  # Nm/mm^2 of the toe
        ("k_lin", np.float64, ()),  # Nm/mm of the linear part
        ("F_roll_n", np.float64, ()),
        ("F_grade_n", np.float64, ()),
        ("c_aero", np.float64, ()),
        ("inv_v_roll_eps", np.float64, ()),
        ("n_disengage", np.int64, ()),
        ("inv_res_w_e", np.float64, ()),
        ("inv_res_w_c", np.float64, ()),
        ("inv_res_w_w", np.float64, ()),
        ("inv_res_x_c", np.float64, ()),
        ("inv_res_T_e", np.float64, ()),
        # the exact locked tick (plant.exact): per gear, step (the tick, half of it), engine path
        ("ex_on", np.int64, ()),
        ("ex_phi", np.float64, (N_GEARS + 1, 2, 3, 3)),
        ("ex_ge", np.float64, (N_GEARS + 1, 2, 3)),
        ("ex_gl", np.float64, (N_GEARS + 1, 2, 3)),
        ("ex_gr", np.float64, (N_GEARS + 1, 2, 3)),
        ("ex_gq", np.float64, (N_GEARS + 1, 2, 3)),
        ("ex_gz", np.float64, (N_GEARS + 1, 2, 2, 3)),
        ("ex_dec", np.float64, (2, 2)),  # exp(-lambda h) per path (rise, cut) and step
        ("ex_x_dec", np.float64, (2,)),  # exp(-h / tau_x) per step
        # the exact unlocked tick (plant.exact_slip): per gear (0 = neutral) and step
        # (steps: the tick, half of it, the outer Gauss-Legendre nodes; rows w_c, w_w, theta
        # and the angles phi_c, phi_w turned in the step)
        ("xs_phi", np.float64, (N_GEARS + 1, 4, 5, 3)),
        ("xs_gc", np.float64, (N_GEARS + 1, 4, 5, 5)),  # clutch-shaft torque basis 1, t, t^2, E1, E2
        ("xs_gw", np.float64, (N_GEARS + 1, 4, 3, 5)),  # car torque basis 1, t, t^2
        ("xs_ie", np.float64, (4, 7)),  # engine: integrals of the basis and the lag paths / J_e
        ("xs_e1_dec", np.float64, (4,)),  # exp(-t / tau_x) at the end of each step
        ("xs_e2_dec", np.float64, (4,)),  # exp(-2 t / tau_x)
    ],
    fixed=TICK_FIXED,
)


# RK4's stability interval on the negative real axis: |R(h lambda)| < 1 for h |lambda| below this
RK4_REAL_STABILITY = 2.785293563405282
# ... and the radius of the largest half-disk of the left half plane inside RK4's stability
# region (its boundary comes closest to the origin at about 122.7 deg): a complex pole is
# stable for h |lambda| below this
RK4_LEFT_DISK = 2.615587692028901


def rk4_equivalent_magnitude(lam):
    """|lambda| of complex poles scaled by RK4_REAL_STABILITY / RK4_LEFT_DISK (6.5 %), so that
    one criterion, h |lambda| < RK4_REAL_STABILITY, holds real and complex poles alike (for the
    complex ones on the safe side)."""
    lam = np.asarray(lam)
    mag = np.abs(lam)
    return np.where(np.abs(lam.imag) > 1e-12 * mag, mag * (RK4_REAL_STABILITY / RK4_LEFT_DISK), mag)


def vehicle_inertia(J_w, m_kg, m_ref_kg, r_w_m):
    """Inertia at the wheels (kg m^2) of a vehicle of mass m_kg: J_w holds m_ref_kg."""
    return J_w + (m_kg - m_ref_kg) * r_w_m * r_w_m


def _col(p, name):
    return np.atleast_1d(np.asarray(p[name], dtype=np.float64))


# -- the electrohydraulic actuator, numba-free (the jitted model is plant.actuator) ---------------

EH_OPERATING_POINTS = (0.1, 0.5, 0.9)  # bearing positions, fractions of x_full_mm, where the loop is linearised


def orifice_f(dp, dp_lam):
    """The orifice's pressure function, sqrt(Pa): sign(dp) sqrt(|dp|) for |dp| >> dp_lam, linear
    (laminar) below: dp / (dp^2 + dp_lam^2)^(1/4). Q = phi w opening sqrt(2 / rho) orifice_f."""
    return dp / np.sqrt(np.sqrt(dp * dp + dp_lam * dp_lam))


def orifice_df(dp, dp_lam):
    """d orifice_f / d dp, 1/sqrt(Pa): largest at dp = 0, 1 / sqrt(dp_lam)."""
    r = dp * dp + dp_lam * dp_lam
    return (0.5 * dp * dp + dp_lam * dp_lam) / (r * np.sqrt(np.sqrt(r)))


def spring_force_n(p, z_mm):
    """Diaphragm spring force on the piston (N) at stroke z_mm = x_full_mm - x_c_mm."""
    return _col(p, "eh_F_spring_0_n") + _col(p, "eh_k_spring_n_mm") * z_mm + _col(p, "eh_k2_spring_n_mm2") * z_mm * z_mm


def eh_design(p) -> dict:
    """The EH position loop's design (what plant.plant.plant_init computes, jitted): the
    velocity gain of valve + cylinder per ampere at the nominal pressure drop (p_L - p_T) / 2
    on one metering edge, G (mm/s per A), and the PI gains for the time constant tau_x_s:
    K_p = 1 / (tau_x G) (A/mm), K_i = K_p * eh_pi_zero_1_s."""
    dp_nom = 0.5 * (_col(p, "eh_p_line_pa") - _col(p, "eh_p_tank_pa"))
    K = _col(p, "eh_discharge_coeff") * _col(p, "eh_port_width_m") * np.sqrt(2.0 / _col(p, "eh_rho_oil_kg_m3"))
    cff = _col(p, "eh_discharge_coeff") * _col(p, "eh_velocity_coeff") * _col(p, "eh_port_width_m") * np.cos(_col(p, "eh_jet_angle_rad"))
    kv_eff = _col(p, "eh_k_spool_n_m") + cff * dp_nom
    G = _col(p, "eh_k_force_n_a") / kv_eff * K * orifice_f(dp_nom, _col(p, "eh_dp_laminar_pa")) / _col(p, "eh_A_piston_m2") * 1e3
    kp = 1.0 / (_col(p, "tau_x_s") * G)
    return {"K_orifice": K, "c_flow_force": cff, "G_mm_s_a": G, "kp_a_mm": kp, "ki_a_mm_s": kp * _col(p, "eh_pi_zero_1_s")}


def eh_equilibrium(p, x_c_mm) -> dict:
    """The EH actuator at rest at bearing position x_c_mm (arrays over the variants): chamber
    pressure (the spring's force over the piston area), spool position (inflow = leakage),
    solenoid current; what plant.actuator.eh_equilibrium computes, jitted."""
    d = _col(p, "eh_underlap_m")
    pL, pT, lam = _col(p, "eh_p_line_pa"), _col(p, "eh_p_tank_pa"), _col(p, "eh_dp_laminar_pa")
    z = _col(p, "x_full_mm") - x_c_mm
    pA = spring_force_n(p, z) / _col(p, "eh_A_piston_m2")
    des = eh_design(p)
    K, cff = des["K_orifice"], des["c_flow_force"]
    fLA, fAT = orifice_f(pL - pA, lam), orifice_f(pA - pT, lam)
    leak = _col(p, "eh_leak_m3_s_pa") * (pA - pT)
    y = (d * (fAT - fLA) + leak / K) / (fLA + fAT)
    y = np.where(y > d, leak / (K * fLA) - d, y)  # beyond the underlap only the supply edge feeds the leak
    ff = cff * y * np.where(y > 0.0, pL - pA, pA - pT)
    i = (ff + _col(p, "eh_k_spool_n_m") * y + _col(p, "eh_F_spool_preload_n")) / _col(p, "eh_k_force_n_a")
    return {"z_mm": z, "p_A_pa": pA, "y_m": y, "i_a": i}


def eh_jacobian(p, x_c_mm) -> np.ndarray:
    """(M, 7, 7) Jacobian of the EH actuator in its position loop at rest at x_c_mm, states
    [x_c (mm), current (A), spool (m), spool speed (m/s), chamber pressure (Pa), piston speed
    (m/s), PI integral (A)]: the linearisation of plant.actuator.eh_deriv (a test checks it
    against finite differences of the jitted model)."""
    eq = eh_equilibrium(p, x_c_mm)
    des = eh_design(p)
    y, pA, z = eq["y_m"], eq["p_A_pa"], eq["z_mm"]
    d = _col(p, "eh_underlap_m")
    pL, pT, lam = _col(p, "eh_p_line_pa"), _col(p, "eh_p_tank_pa"), _col(p, "eh_dp_laminar_pa")
    K, cff = des["K_orifice"], des["c_flow_force"]
    E, A = _col(p, "eh_bulk_modulus_pa"), _col(p, "eh_A_piston_m2")
    V = _col(p, "eh_V_min_m3") + A * z * 1e-3
    m_v, m_p, tau_i = _col(p, "eh_m_spool_kg"), _col(p, "eh_m_piston_kg"), _col(p, "eh_tau_i_s")
    open_LA, open_AT = np.maximum(d + y, 0.0), np.maximum(d - y, 0.0)
    dQ_dy = K * (np.where(d + y > 0.0, orifice_f(pL - pA, lam), 0.0) + np.where(d - y > 0.0, orifice_f(pA - pT, lam), 0.0))
    dQ_dp = -K * (open_LA * orifice_df(pL - pA, lam) + open_AT * orifice_df(pA - pT, lam)) - _col(p, "eh_leak_m3_s_pa")
    dFf_dy = cff * np.where(y > 0.0, pL - pA, pA - pT)
    dFf_dp = cff * y * np.where(y > 0.0, -1.0, 1.0)
    J = np.zeros((len(y), 7, 7))
    J[:, 0, 5] = -1e3
    J[:, 1, 0], J[:, 1, 1], J[:, 1, 6] = des["kp_a_mm"] / tau_i, -1.0 / tau_i, 1.0 / tau_i
    J[:, 2, 3] = 1.0
    J[:, 3, 1] = _col(p, "eh_k_force_n_a") / m_v
    J[:, 3, 2] = -(dFf_dy + _col(p, "eh_k_spool_n_m")) / m_v
    J[:, 3, 3] = -_col(p, "eh_b_spool_n_s_m") / m_v
    J[:, 3, 4] = -dFf_dp / m_v
    J[:, 4, 2], J[:, 4, 4], J[:, 4, 5] = E / V * dQ_dy, E / V * dQ_dp, -E * A / V
    J[:, 5, 0] = (_col(p, "eh_k_spring_n_mm") + 2.0 * _col(p, "eh_k2_spring_n_mm2") * z) / m_p
    J[:, 5, 4], J[:, 5, 5] = A / m_p, -_col(p, "eh_b_piston_n_s_m") / m_p
    J[:, 6, 0] = np.where(_col(p, "eh_i_zone_mm") > 0.0, des["ki_a_mm_s"], 0.0)
    return J


def eh_poles(p) -> dict:
    """What the RK4 substeps meet in the EH actuator, arrays over the variants:
    {"closed loop": eigenvalues (M, K, 7) of the loop at rest at EH_OPERATING_POINTS, "bounds":
    {what: |lambda| (M,)} of the fastest states anywhere on their range: the chamber pressure
    at the smallest volume with the valve wide open and no pressure drop (the orifice's largest
    conductance, 1 / sqrt(dp_lam)) coupled to the piston, the spool with the largest flow-force
    stiffness, the current loop}."""
    x_full = _col(p, "x_full_mm")
    lam = np.stack([np.linalg.eigvals(eh_jacobian(p, f * x_full)) for f in EH_OPERATING_POINTS], axis=1)
    des = eh_design(p)
    E, A, V = _col(p, "eh_bulk_modulus_pa"), _col(p, "eh_A_piston_m2"), _col(p, "eh_V_min_m3")
    m_p, m_v = _col(p, "eh_m_piston_kg"), _col(p, "eh_m_spool_kg")
    Kc = des["K_orifice"] * (_col(p, "eh_y_spool_max_m") + _col(p, "eh_underlap_m")) / np.sqrt(_col(p, "eh_dp_laminar_pa")) \
        + _col(p, "eh_leak_m3_s_pa")
    k1, k2 = _col(p, "eh_k_spring_n_mm"), _col(p, "eh_k2_spring_n_mm2")
    k_sp = np.maximum(np.abs(k1), np.abs(k1 + 2.0 * k2 * x_full))  # the spring's stiffness is linear in z
    n = len(x_full)
    B = np.zeros((n, 3, 3))  # [x_c, p_A, v_p]
    B[:, 0, 2] = -1e3
    B[:, 1, 1], B[:, 1, 2] = -E * Kc / V, -E * A / V
    B[:, 2, 0], B[:, 2, 1], B[:, 2, 2] = k_sp / m_p, A / m_p, -_col(p, "eh_b_piston_n_s_m") / m_p
    S = np.zeros((n, 2, 2))  # [y, v_y]
    S[:, 0, 1] = 1.0
    S[:, 1, 0] = -(_col(p, "eh_k_spool_n_m") + des["c_flow_force"] * (_col(p, "eh_p_line_pa") - _col(p, "eh_p_tank_pa"))) / m_v
    S[:, 1, 1] = -_col(p, "eh_b_spool_n_s_m") / m_v
    bounds = {  # |lambda| as RK4 meets it (complex poles scaled: rk4_equivalent_magnitude)
        "electrohydraulic chamber pressure and piston (eh_V_min_m3, eh_dp_laminar_pa)":
            np.max(rk4_equivalent_magnitude(np.linalg.eigvals(B)), axis=-1),
        "electrohydraulic valve spool (eh_k_spool_n_m, eh_m_spool_kg)": np.max(rk4_equivalent_magnitude(np.linalg.eigvals(S)), axis=-1),
        "electrohydraulic current loop (eh_tau_i_s)": 1.0 / _col(p, "eh_tau_i_s"),
        "electrohydraulic position loop": np.max(rk4_equivalent_magnitude(lam), axis=(1, 2)),
    }
    return {"closed loop": lam, "bounds": bounds}


def fastest_poles_1_s(p) -> dict:
    """{what: |lambda| in 1/s} of the fast poles the RK4 substeps integrate (complex ones scaled
    by `rk4_equivalent_magnitude`), for a parameter
    record or an array of them (then each value is an array over the variants): the slipping
    clutch shaft J_c on the halfshaft damper per gear (largest in top gear, ~5700 1/s with the
    paper's numbers), and the clutch actuator: the bearing position loop 1/tau_x of the
    first-order model, or the fastest states of the electrohydraulic one (`eh_poles`, ~1.9e4
    1/s with our numbers: the chamber pressure with the valve wide open). The engine torque
    lag is not among them: it is integrated exactly (an exponential over each substep)."""
    eh = np.atleast_1d(np.asarray(p["actuator_model"])) == ACTUATOR_MODELS["electrohydraulic"]
    poles = {"bearing position loop (tau_x_s)": np.where(eh, 0.0, 1.0 / _col(p, "tau_x_s"))}
    if np.any(eh):
        for what, lam in eh_poles(p)["bounds"].items():
            poles[what] = np.where(eh, lam, 0.0)
    J_c, k, b = _col(p, "J_c"), _col(p, "k_tw"), _col(p, "beta_tw")
    J_w = vehicle_inertia(_col(p, "J_w"), _col(p, "m_kg"), _col(p, "m_ref_kg"), _col(p, "r_w_m"))
    i_g = np.atleast_2d(np.asarray(p["i_g"], dtype=np.float64))
    i_d = _col(p, "i_d")
    for g in range(N_GEARS):
        i = i_g[:, g] * i_d
        # slipping: [w_c, w_w, twist]; the clutch torque does not depend on the state
        A = np.zeros((len(i), 3, 3))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = -b / (i * i * J_c), b / (i * J_c), -k / (i * J_c)
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = b / (i * J_w), -b / J_w, k / J_w
        A[:, 2, 0], A[:, 2, 1] = 1.0 / i, -1.0
        poles[f"slipping clutch shaft in gear {g + 1} (beta_tw / (i^2 J_c))"] = np.max(
            rk4_equivalent_magnitude(np.linalg.eigvals(A)), axis=-1)
    return poles


def fastest_pole_1_s(p):
    """(|lambda| in 1/s, what it is) of the fastest pole of one parameter record."""
    poles = {k: float(v[0]) for k, v in fastest_poles_1_s(p).items()}
    name = max(poles, key=poles.get)
    return poles[name], name


def _first(bad) -> int | None:
    idx = np.flatnonzero(np.atleast_1d(bad))
    return int(idx[0]) if idx.size else None


def _at(x, i):
    return float(np.atleast_1d(x)[i])


def plant_cross_checks(p, where: str = "", label=None) -> None:
    """The checks that involve several plant parameters, on a record or an array of records
    (a campaign checks all its variants at once); ParamError names the first failure and, for
    an array, `label(i)` of its variant."""
    def tag(i):
        return f" ({label(i)})" if label is not None else ""

    x_sum = np.atleast_1d(p["x_kiss_mm"] + p["x_toe_mm"])
    i = _first(x_sum >= np.atleast_1d(p["x_full_mm"]))
    if i is not None:
        raise ParamError(f"{where}plant.x_kiss_mm + x_toe_mm = {x_sum[i]:g} mm must be below "
                         f"x_full_mm = {_at(p['x_full_mm'], i):g} mm{tag(i)}")
    _eh_checks(p, where, tag)
    _tooth_checks(p, where, tag)
    poles = fastest_poles_1_s(p)
    names = list(poles)
    stack = np.stack([poles[n] for n in names])
    lam = stack.max(axis=0)
    n_sub = np.atleast_1d(p["n_substeps"])
    i = _first(TICK_S / n_sub * lam >= RK4_REAL_STABILITY)
    if i is not None:
        what, lam_i, h = names[int(np.argmax(stack[:, i]))], lam[i], TICK_S / n_sub[i]
        n_min = int(np.floor(TICK_S * lam_i / RK4_REAL_STABILITY)) + 1
        raise ParamError(
            f"{where}plant.n_substeps = {n_sub[i]} with the {TICK_S:g} s tick: RK4 substeps of {h:g} s are "
            f"unstable for the {what}, {lam_i:.0f} 1/s; substeps must be below {RK4_REAL_STABILITY / lam_i:.3g} s "
            f"(n_substeps >= {n_min}){tag(i)}"
        )


def _eh_checks(p, where, tag) -> None:
    """The electrohydraulic actuator's cross-checks, for the variants that use it: the spring's
    force within what the line pressure can hold, the rest current within the PI's range, and a
    stable position loop (every pole of its linearisation left of the imaginary axis)."""
    eh = np.atleast_1d(np.asarray(p["actuator_model"])) == ACTUATOR_MODELS["electrohydraulic"]
    if not np.any(eh):
        return
    x_full, A = _col(p, "x_full_mm"), _col(p, "eh_A_piston_m2")
    pL, pT = _col(p, "eh_p_line_pa"), _col(p, "eh_p_tank_pa")
    k1, k2 = _col(p, "eh_k_spring_n_mm"), _col(p, "eh_k2_spring_n_mm2")
    z_vertex = np.where(k2 != 0.0, -k1 / np.where(k2 != 0.0, 2.0 * k2, 1.0), 0.0)
    zs = np.stack([np.zeros_like(x_full), x_full, np.clip(z_vertex, 0.0, x_full)])
    pA = spring_force_n(p, zs) / A
    hi, lo = pA.max(axis=0), pA.min(axis=0)
    i = _first(eh & (hi >= pL))
    if i is not None:
        z = zs[int(np.argmax(pA[:, i])), i]
        raise ParamError(f"{where}plant.eh_F_spring_0_n, eh_k_spring_n_mm, eh_k2_spring_n_mm2: the diaphragm spring needs "
                         f"{hi[i] / 1e5:.3g} bar on the piston at a stroke of {z:.3g} mm, not below the line pressure "
                         f"eh_p_line_pa = {pL[i] / 1e5:.4g} bar{tag(i)}")
    i = _first(eh & (lo <= pT))
    if i is not None:
        raise ParamError(f"{where}plant.eh_F_spring_0_n, eh_k_spring_n_mm, eh_k2_spring_n_mm2: the diaphragm spring's force "
                         f"over the piston falls to {lo[i] / 1e5:.4g} bar, not above the tank pressure eh_p_tank_pa = "
                         f"{pT[i] / 1e5:.4g} bar (it must push the piston back over the whole stroke){tag(i)}")
    for f in EH_OPERATING_POINTS:
        cur = eh_equilibrium(p, f * x_full)["i_a"]
        i = _first(eh & ((cur <= 0.0) | (cur >= _col(p, "eh_i_max_a"))))
        if i is not None:
            raise ParamError(f"{where}plant.eh_i_max_a = {_at(p['eh_i_max_a'], i):g} A: the valve needs {cur[i]:.4g} A to hold "
                             f"the bearing at rest at {f * x_full[i]:g} mm, outside the current range 0..eh_i_max_a "
                             f"(eh_F_spool_preload_n / eh_k_force_n_a centres the spool){tag(i)}")
    lam = eh_poles(p)["closed loop"]
    re = lam.real.max(axis=2)  # (M, K)
    i = _first(eh & (re.max(axis=1) >= 0.0))
    if i is not None:
        k = int(np.argmax(re[i]))
        worst = lam[i, k][np.argmax(lam[i, k].real)]
        raise ParamError(f"{where}plant.actuator electrohydraulic: its position loop is unstable at x_c = "
                         f"{EH_OPERATING_POINTS[k] * x_full[i]:g} mm (a pole at {worst.real:+.4g}{worst.imag:+.4g}j 1/s): "
                         f"K_p = {eh_design(p)['kp_a_mm'][i]:.4g} A/mm is designed for tau_x_s = {_at(p['tau_x_s'], i):g} s, "
                         f"too fast for the valve; make tau_x_s larger or the valve faster (eh_tau_i_s, eh_k_spool_n_m){tag(i)}")


def _tooth_checks(p, where, tag) -> None:
    """A crank wheel's gap must leave it at least two edges."""
    teeth, gap = np.atleast_1d(p["teeth_e"]), np.atleast_1d(p["gap_teeth_e"])
    i = _first((teeth > 0) & (teeth - gap < 2))
    if i is not None:
        raise ParamError(f"{where}plant.gap_teeth_e = {int(gap[i])} leaves the crank wheel of teeth_e = {int(teeth[i])} "
                         f"with fewer than 2 teeth{tag(i)}")


def check_plant_params(overrides: dict | None = None, wear: str | None = None, where: str = ""):
    """A validated plant parameter record without its derived constants (numba-free: what
    `amt-hil check` runs); `plant.plant.make_plant_params` adds them.

    `wear` ("a", "b", "c") selects the clutch characteristic of WEAR_CURVES; explicit
    `overrides` (parameter name -> value) win over it. Raises ParamError (one line).
    """
    values = {}
    if wear is not None:
        if wear not in WEAR_CURVES:
            raise ParamError(f"{where}clutch.wear = {wear!r}: expected one of {', '.join(WEAR_CURVES)}")
        values.update(WEAR_CURVES[wear])
    values.update(overrides or {})
    p = PLANT.record(values, where=where)
    plant_cross_checks(p, where)
    return p
