"""The TCU's parameter table: every tunable of the gearshift controller with unit, range, source.

`source="paper"` values are Glielmo et al. (2006): the model constants of Section II (the TCU's
nominal model of the car, not the plant's truth) and C3's integral gain of Section IV-B (C2 and C4
are retired).
Everything else is the project's choice (Table II of the paper, the per-gear proportional
gains, is lost; our replacement is the bandwidth design of `controller.design`, see
docs/controller.md). Derived constants (per-gear gains, filter coefficients, tick counts, the
inverse clutch map) are filled by `controller.design.tcu_design` so that the 1 kHz step only
multiplies, adds and compares.
"""
from __future__ import annotations

import numpy as np

from blocks.codes import N_GEARS  # noqa: F401
from blocks.params import TICK_FIELD, TICK_FIXED, Param, ParamError, ParamTable

N_INV_TAB = 192   # intervals of the TCU's inverse clutch map (uniform in torque)
KISS_BUF = 16     # ring buffer of kiss-point samples (n_kiss_avg <= KISS_BUF)

# Parameters the TCU no longer has (the paper's C2 loop, the old reference shapes, the slip
# plateau of the closing), one entry a line with what replaced it. Scenario files that set them
# still load; the value has no effect, and `amt-hil check` / `sim` / `run` say so.
RETIRED = {
    'KP4_mm_nm': "C4 (clutch torque trim) gave way to the landing's integral on the engine (KI_land_1_s): the estimate's delay made it chase its own lag",
    'KI4_mm_nms': "C4 (clutch torque trim) gave way to the landing's integral on the engine (KI_land_1_s): the estimate's delay made it chase its own lag",
    'x_trim_max_mm': "C4 (clutch torque trim) gave way to the landing's integral on the engine (KI_land_1_s)",
    'KI2_1_s': 'C2 (clutch speed loop) gave way to the closing\'s torque plan and landing (controller.closing)',
    'b2_1_s': 'C2 (clutch speed loop) gave way to the closing\'s torque plan and landing (controller.closing)',
    'x_trim_rate_mm_s': "C4 (clutch torque trim) gave way to the landing's integral on the engine (KI_land_1_s)",
    't_fade_min_s': 'the opening fades at the jerk-sized rate (j_max_m_s3) through the engine',
    't_fade_max_s': 'the opening fades at the jerk-sized rate (j_max_m_s3) through the engine',
    'w_slip_detect_rad_s': 'the opening no longer watches for slip',
    't_rise_min_s': "the closing's torque rises at the jerk-sized rate (j_max_m_s3)",
    't_rise_max_s': "the closing's torque rises at the jerk-sized rate (j_max_m_s3)",
    'sc_torque_frac': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    'T_c_target_min_nm': "the closing follows the engine's torque (no clutch acceleration target)",
    'a_c_max_rad_s2': "the closing follows the engine's torque (no clutch acceleration target)",
    'tau_land_s': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    'b5_1_s': "the synchronizer's cone follows a torque law (T_s_end_nm and the jerk-sized rate), not a speed loop",
    'KI5_1_s': "the synchronizer's cone follows a torque law (T_s_end_nm and the jerk-sized rate), not a speed loop",
    't_sync_s': "the synchronizer's cone follows a torque law (T_s_end_nm and the jerk-sized rate), not a speed ramp",
    'k_sync_land_nm_s': "the cone's torque comes down at the jerk-sized rate to T_s_end_nm",
    'r_end_rad_s2': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    't_land_tail_s': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    'land_share': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    'r_land_max_rad_s2': 'the closing lands the slip with T_land_rate_nm_s, s_final_rad_s and k_final_1_s',
    's_flare_rad_s': 'the closing goes straight to a landing (no slip plateau to flare from)',
    'T_there_gain': 'the closing goes straight to a landing (no torque handover stage)',
    't_handover_max_s': 'the closing goes straight to a landing (no torque handover stage)',
    's_lead_rad_s': 'the closing has no slip reference to lead',
    'KIs_1_s': "the closing's clutch follows its torque plan; the landing's integral (KI_land_1_s) takes up the errors on the engine",
    's_ref_min_rad_s': 'the closing has no slip reference',
    'w_gts_tol_rad_s': "go-to-slipping ends at the band's near end with w_slip_gts of slip",
    'x_gts_tol_mm': 'the opening pulls the gear once the torque has faded',
    'x_creep_rate_mm_s': "the closing's bearing follows its torque plan from the band's near end (T_rate_nm_s through the clutch's slope): no separate creep",
    'kd_s': "the landing's slip rate is the engine's (references.landing_decel and the landing's integral, KI_land_1_s)",
}

P = Param
I64 = np.int64
TCU = ParamTable(
    "tcu",
    [
        # the TCU's nominal model of the car (Section II; used for feedforward and gain design)
        P("J_e", 0.2, "kg m^2", 0.01, 2.0, "engine inertia of the TCU's model", "paper"),
        P("J_c", 0.004, "kg m^2", 1e-4, 0.1, "clutch-side inertia Jc + Jeq of the TCU's model", "paper"),
        P("J_w", 133.0, "kg m^2", 10.0, 2000.0, "vehicle inertia at the wheels of the TCU's model", "paper"),
        P("i_d", 3.94, "-", 1.0, 10.0, "final drive ratio", "paper"),
        P("i_g", (3.08, 2.23, 1.52, 1.16, 0.91), "-", 0.3, 6.0, "gear ratios 1st..5th", "paper", shape=(N_GEARS,)),
        P("k_tw", 6200.0, "N m/rad", 100.0, 1e6, "halfshaft stiffness of the TCU's model (the locked driveline's first mode)", "paper"),
        P("beta_tw", 295.0, "N m s/rad", 0.0, 5000.0, "halfshaft damping of the TCU's model", "paper"),
        P("T_e_min_nm", -20.0, "N m", -200.0, 0.0, "lowest engine torque the TCU requests"),
        P("T_e_max_nm", 224.0, "N m", 10.0, 1000.0, "highest engine torque the TCU requests (Stilo 2.4 peak)"),
        # driver interpretation and engine speed limits
        P("T_e_pedal0_nm", 0.0, "N m", -50.0, 50.0, "driver torque demand at pedal 0 (pedal map: linear to T_e_max at pedal 1)"),
        P("T_e_rate_nm_s", 2000.0, "N m/s", 50.0, 1e5, "rate limit of the torque request while engaged (drivability filter)"),
        P("w_e_min_rad_s", 80.0, "rad/s", 10.0, 300.0, "no-kill bound (12): the engine speed must stay above this"),
        P("w_e_guard_rad_s", 15.0, "rad/s", 1.0, 100.0, "no-kill guard band above w_e_min where the TCU starts to protect the engine"),
        P("w_e_idle_rad_s", 100.0, "rad/s", 30.0, 300.0, "idle speed the TCU holds in neutral"),
        P("w_e_limit_rad_s", 650.0, "rad/s", 100.0, 2000.0, "engine speed above which the TCU cuts the torque request"),
        P("kp_gov_nm_rad_s", 3.0, "N m/(rad/s)", 0.0, 100.0, "gain of the idle and over-speed governors while engaged"),
        P("w_e_shift_min_rad_s", 110.0, "rad/s", 10.0, 1000.0, "a shift is refused if the new gear's engine speed would be below this"),
        P("w_e_shift_max_rad_s", 620.0, "rad/s", 10.0, 2000.0, "a shift is refused if the new gear's engine speed would be above this"),
        # actuator knowledge
        P("x_full_mm", 9.0, "mm", 2.0, 12.0, "bearing travel: clutch fully closed"),
        P("tau_x_s", 0.015, "s", 0.001, 0.2, "time constant of the bearing position loop (the TCU's model of the actuator)"),
        P("x_rate_max_mm_s", 200.0, "mm/s", 5.0, 5000.0, "fastest bearing reference rate the TCU asks for (actuator limit)"),
        P("T_s_max_nm", 20.0, "N m", 0.0, 200.0, "synchronizer torque request limit"),
        P("T_s_end_nm", 1.0, "N m", 0.0, 20.0, "the synchronizer's cone keeps this torque until the gear is in (the plant's sleeve goes through once the cone has closed the speed difference); the car feels i T_s_end end"),
        P("T_c_ref_max_nm", 450.0, "N m", 10.0, 2000.0, "clutch torque reference limit; above the map's capacity so that the bearing travel, not the torque, is what saturates when the map is optimistic"),
        # the TCU's nominal clutch characteristic: quadratic toe then linear, shifted by the kiss estimate
        P("x_kiss_init_mm", 3.6, "mm", 0.5, 8.0, "initial kiss-point estimate (medium wear belief)"),
        P("x_toe_mm", 0.6, "mm", 0.05, 3.0, "toe length of the TCU's nominal characteristic"),
        P("k_lin_nm_mm", 64.7, "N m/mm", 5.0, 1000.0, "slope of the linear part of the TCU's nominal characteristic"),
        # estimators
        P("tau_est_s", 0.05, "s", 0.002, 0.5, "mean delay of the clutch torque estimate (7): the engine and clutch speed observers' poles at 2 / tau_est_s"),
        P("tau_acc_s", 0.2, "s", 0.005, 2.0, "mean delay of the wheel acceleration estimate: the wheel speed observer's poles at 2 / tau_acc_s"),
        P("tau_bias_s", 0.3, "s", 0.005, 5.0, "memory of the fit of the ECU torque estimate's bias (gain and offset) while the clutch is open"),
        P("tau_e_max_s", 0.2, "s", 0.0, 1.0, "the longest engine torque lag the TCU learns (controller.engine_lag)"),
        P("k_tau_e", 0.03, "s/(N m s)", 0.0, 1.0, "the lag's learning rate: s of lag per N m of the engine's torque behind its model, per second, while the request moves"),
        P("T_lag_rate_nm_s", 300.0, "N m/s", 1.0, 1e5, "the lag is learned while the request moves faster than this"),
        P("T_room_min_nm", 20.0, "N m", 1.0, 500.0, "a lagging engine's landing is sized for at least this headroom below T_e_max"),
        P("T_e_step_max_nm", 6.0, "N m", 0.1, 500.0, "over a phase's first t_bumpless_s the torque request sent to the ECU moves at most this in a tick: a phase whose law starts from another torque reaches it without a step"),
        P("t_bumpless_s", 0.03, "s", 0.0, 1.0, "... for this long after each phase change"),
        P("t_e_lead_s", 0.02, "s", 0.001, 1.0, "in the shift phases the request leads so that the engine follows its plan with this time constant instead of its learned lag"),
        P("bias_spread_nm", 20.0, "N m", 0.1, 500.0, "the bias's gain part is fitted only once the engine's torque has spread this much (standard deviation)"),
        P("bias_gain_max", 0.25, "-", 0.0, 1.0, "largest gain part of the bias the fit believes (|1 - 1/g| of an ECU off by g)"),
        P("x_bias_open_mm", 1.8, "mm", 0.3, 5.0, "the bias is learned only with the bearing this far below the kiss estimate (more than the belief's error)"),
        # loop design (docs/controller.md): C(s) = KP (1 + KI/s)
        P("KI3_1_s", 25.0, "1/s", 0.0, 500.0, "C3 (engine speed -> Te - Tc) integral rate KI", "paper"),
        P("b3_1_s", 60.0, "1/s", 1.0, 500.0, "C3 design bandwidth: KP3 = b3 * J_e"),
        # comfort: clutch torque fades (opening) and rises (closing) at a rate set by a vehicle jerk
        P("r_w_m", 0.316, "m", 0.15, 1.0, "wheel rolling radius (the TCU's tyre size)"),
        P("j_max_m_s3", 16.5, "m/s^3", 1.0, 1000.0, "vehicle jerk the torque fades and rises are sized for (the locked ones less the first mode's overshoot)"),
        # slipping-opening
        P("T_open_margin_nm", 10.0, "N m", 0.0, 300.0, "capacity above the transmitted torque where the slow opening ramp starts"),
        P("x_open_depth_mm", 2.0, "mm", 0.0, 9.0, "how far below the kiss estimate the open clutch is parked"),
        P("x_open_margin_mm", 0.3, "mm", 0.0, 3.0, "synchronization starts with the clutch this far below the kiss estimate"),
        P("T_open_th_nm", 8.0, "N m", 0.5, 100.0, "the gear is pulled and the clutch parked once the engine's torque (its estimate less the learned bias) and its request are this close to T_open_target"),
        P("T_open_target_nm", 0.0, "N m", -50.0, 50.0, "engine torque the opening fades to (net zero through the clutch)"),
        P("t_T_smooth_s", 0.03, "s", 0.001, 0.5, "torque ramps start and end within this time (the slope changes by at most its rate / t_T_smooth per second)"),
        P("t_open_max_s", 0.6, "s", 0.05, 5.0, "slipping-opening bound: then the clutch is parked and the gear pulled whatever the torque says"),
        P("t_fork_s", 0.02, "s", 0.0, 0.5, "the shift fork's time to pull a gear out (the TCU's model of the gearbox): the gear is commanded out this long before the clutch is expected to carry nothing"),
        P("t_pull_max_s", 0.3, "s", 0.02, 5.0, "after that bound, the gear must be out within this, else the shift is aborted back into the old gear"),
        # synchronization
        P("t_sync_max_s", 0.8, "s", 0.05, 10.0, "synchronization bound: then the shift goes back to the old gear (or to neutral if that fails too)"),
        P("w_slip_sync_rad_s", 25.0, "rad/s", 0.0, 100.0, "engine speed goal above the new gear's clutch speed (positive slip)"),
        P("a_e_up_rad_s2", 1000.0, "rad/s^2", 10.0, 1e4, "engine speed reference rate, rising"),
        P("j_e_ref_rad_s3", 20000.0, "rad/s^3", 100.0, 1e7, "engine speed reference jerk limit (C1 feedforward changes by J_e times this)"),
        P("tau_track_s", 0.03, "s", 0.002, 1.0, "engine speed reference: time constant of the approach to its goal"),
        P("a_e_dn_rad_s2", 90.0, "rad/s^2", 1.0, 1e4, "engine speed reference rate, falling with the clutch open (|T_e_min|/J_e is 100)"),
        # go-to-slipping
        P("x_gts_margin_mm", 0.2, "mm", 0.0, 2.0, "go-to-slipping stops this far before the kiss estimate"),
        P("w_slip_gts_rad_s", 15.0, "rad/s", 0.0, 100.0, "the bearing approaches the kiss point only with at least this slip"),
        P("x_kiss_unc_mm", 0.5, "mm", 0.0, 4.0, "how far the kiss belief may be off before anything is learned: the bearing moves fast to this far below it, then rises with the torque plan"),
        P("x_kiss_unc_max_mm", 2.0, "mm", 0.0, 4.0, "the widest band: after a kiss point found outside the band (the synchronization's approach touched the disks, or a sample that far off)"),
        P("x_kiss_unc_min_mm", 0.3, "mm", 0.0, 4.0, "the band shrinks to this while the learned kiss point keeps being confirmed"),
        P("t_kiss_lag_s", 0.0, "s", 0.0, 0.5, "lag between the bearing and the felt torque (actuator + estimate): the found kiss point is corrected by rate * this"),
        P("t_gts_max_s", 0.5, "s", 0.01, 5.0, "go-to-slipping timeout: continue into slipping-closing"),
        # slipping-closing references
        P("x_lead_gain", 1.0, "-", 0.0, 2.0, "lead on the closing's bearing reference, as a share of tau_x (1 cancels a first-order actuator's lag)"),
        P("T_hump_nm", 40.0, "N m", 0.0, 300.0, "in slipping-closing the car's torque may rise this far above the driver's: the engine's inertia, given to the car while the clutch pulls the engine down"),
        P("T_land_rate_nm_s", 2500.0, "N m/s", 100.0, 1e5, "the landing: the clutch's torque less the engine's comes down at this rate as the slip lands (the engine's torque rising, which the car does not feel while the clutch slips)"),
        P("s_final_rad_s", 0.5, "rad/s", 0.05, 50.0, "... down to this, then ..."),
        P("k_final_1_s", 40.0, "1/s", 1.0, 1000.0, "... an exponential approach at this rate ..."),
        P("s_end_rad_s", -0.1, "rad/s", -5.0, -0.001, "... to this slip, just below zero: the slip crosses zero (the plant locks) at k_final |s_end| (4 rad/s^2), whatever small torque errors remain"),
        P("T_c_band_nm", 50.0, "N m", 0.0, 200.0, "the landing's integral takes up at most this of engine torque beyond the TCU's belief (the ECU estimate's bias, the clutch characteristic's error)"),
        P("t_offload_s", 0.1, "s", 0.005, 10.0, "the landing's integral moves into the bearing's map (this shift's kiss point) with this time constant"),
        P("KI_land_1_s", 10.0, "1/s", 0.0, 1000.0, "the landing's integral rate on the slip rate's error (J_e KI_land of engine torque per rad/s^2 per s)"),
        P("T_there_nm", 5.0, "N m", 0.1, 100.0, "the last of the slip lands once the engine's torque (its estimate less the bias) is this close to its request ..."),
        P("a_there_rad_s2", 20.0, "rad/s^2", 0.1, 1000.0, "... or the slip's observed rate has stayed within this of zero ..."),
        P("n_there", 10, "ticks", 1, 1000, "... for this many ticks in a row (an engine that lags its request, or a biased estimate)", dtype=I64),
        P("s_hold_rad_s", 3.0, "rad/s", 0.0, 100.0, "the slip lands on this, not on zero, while the car's torque plan still changes (its rate reaches the clutch shaft through the halfshaft's damping) or the engine has not caught up with its request"),
        P("s_unfelt_rad_s", 30.0, "rad/s", 0.0, 500.0, "until the disks are felt the engine lands the slip no lower than this (a downshift's small slip is held for the clutch's first torque)"),
        P("a_hold_release_rad_s2", 50.0, "rad/s^2", 1.0, 10000.0, "the hold comes off (or back on) at this rate of slip"),
        P("w_rollback_rad_s", 1.0, "rad/s", 0.0, 50.0, "launch: the car rolls back (the hill torque rises) once the clutch shaft turns backward faster than this (the observer's noise at rest stays within it)"),
        P("b_s_1_s", 30.0, "1/s", 0.5, 200.0, "launch: the clutch holds the engine at w_e_launch with J_e b_s of torque per rad/s of slip beyond it"),
        P("t_sc_max_s", 1.5, "s", 0.05, 10.0, "slipping-closing bound in a shift: the clutch is then closed (no-kill permitting)"),
        P("t_launch_max_s", 3.5, "s", 0.1, 20.0, "slipping-closing bound in a launch: past it, a car that would not reach w_lock_min within as long again at its present acceleration (grade, pedal) is let go and the TCU goes to neutral; at twice it, any launch"),
        P("w_lock_min_rad_s", 110.0, "rad/s", 20.0, 500.0, "least engine speed at lock-up (launch)"),
        P("w_e_launch_rad_s", 140.0, "rad/s", 30.0, 600.0, "engine speed held for a launch"),
        P("pedal_launch_min", 0.02, "1", 0.0, 1.0, "a launch waits at the kiss point until the pedal exceeds this"),
        P("launch_gear_max", 2, "-", 1, 5, "highest gear the TCU launches in", dtype=I64),
        P("w_lock_tol_rad_s", 0.5, "rad/s", 0.02, 20.0, "lock-up detection: the observed |w_e - w_c| below this ..."),
        P("tau_lock_s", 0.008, "s", 0.001, 0.5, "... low-passed with this time constant (the speed sensors' noise) ..."),
        P("n_lock_ticks", 8, "ticks", 1, 1000, "... for this many ticks in a row", dtype=I64),
        P("x_lock_rate_mm_s", 8.0, "mm/s", 0.5, 5000.0, "bearing rate right after lock-up (clamps the last of the slip gently) ..."),
        P("t_lock_soft_s", 0.15, "s", 0.0, 2.0, "... for this long, then x_close_rate_mm_s"),
        P("x_close_rate_mm_s", 60.0, "mm/s", 1.0, 5000.0, "bearing ramp to full travel after lock-up (or forced)"),
        # kiss-point learning (Section IV-F)
        P("T_kiss_detect_nm", 10.0, "N m", 1.0, 100.0, "estimated clutch torque that marks the start of transmission"),
        P("n_kiss_detect", 3, "ticks", 1, 100, "ticks in a row above T_kiss_detect", dtype=I64),
        P("n_kiss_avg", 4, "shifts", 1, KISS_BUF, "kiss samples averaged (the most recent shifts)", dtype=I64),
        P("x_kiss_step_max_mm", 0.5, "mm", 0.0, 5.0, "largest change of the kiss estimate per shift"),
        P("x_kiss_min_mm", 1.0, "mm", 0.0, 9.0, "lowest kiss estimate"),
        P("x_kiss_max_mm", 7.0, "mm", 0.0, 9.0, "highest kiss estimate"),
        # SAFE fallback
        P("n_fault_debounce", 10, "ticks", 1, 1000, "invalid input ticks in a row before SAFE (outputs held meanwhile; 10 ms rides out the 3-6 frames in a row a 10 % lossy bus loses a few times a run)", dtype=I64),
        P("n_recover", 50, "ticks", 1, 100000, "valid input ticks in a row before leaving SAFE", dtype=I64),
        P("T_safe_max_nm", 60.0, "N m", 0.0, 1000.0, "limp-home torque request limit in SAFE while in gear"),
        P("T_safe_open_nm", 0.0, "N m", -50.0, 50.0, "torque request in SAFE with the clutch open (the ECU's idle governor takes over)"),
        P("t_safe_open_s", 0.1, "s", 0.0, 5.0, "in SAFE, the gear is pulled out this long after the clutch is told to open"),
        # plausibility of valid frames (controller.plausibility): what E2E cannot prove
        P("w_e_rate_max_rad_s2", 15000.0, "rad/s^2", 100.0, 1e6, "engine speed change between two samples above this rate is implausible (an engine reaches ~1500; sensor noise ~5 rad/s a tick)"),
        P("w_c_rate_max_rad_s2", 15000.0, "rad/s^2", 100.0, 1e6, "clutch speed change between two samples above this rate is implausible"),
        P("w_w_rate_max_rad_s2", 10000.0, "rad/s^2", 100.0, 1e6, "wheel speed change between two samples above this rate is implausible (a car reaches ~40)"),
        P("x_c_rate_max_mm_s", 1000.0, "mm/s", 10.0, 1e5, "bearing position change between two samples above this rate is implausible (the actuator moves at most ~200)"),
        P("w_ratio_tol_rad_s", 40.0, "rad/s", 1.0, 1000.0, "in gear: |w_c - i_g i_d w_w| allowed beyond w_ratio_tol_rel (driveline wind-up and sensor noise)"),
        P("w_ratio_tol_rel", 0.05, "-", 0.0, 1.0, "in gear: allowed |w_c - i_g i_d w_w| as a fraction of i_g i_d |w_w|"),
        P("n_ratio_debounce", 50, "ticks", 1, 10000, "ticks in a row beyond the ratio tolerance before the ratio detector fires", dtype=I64),
        P("T_ratio_wind_nm", 350.0, "N m", 0.0, 5000.0, "clutch-side torque change whose halfshaft wind-up the ratio check allows: beyond its tolerance the clutch shaft may turn up to i^2 T_ratio_wind / k_tw ahead of or behind the wheels before it fires (ours: the envelope's hill launches unwind up to about 290 N m in 1st)"),
        P("w_lock_check_rad_s", 30.0, "rad/s", 1.0, 1000.0, "engaged with the clutch closed: |w_e - w_c| above this is implausible"),
        P("x_lock_margin_mm", 0.5, "mm", 0.0, 5.0, "the clutch counts as closed for the lock check with the bearing within this of x_full"),
        P("n_lock_debounce", 20, "ticks", 1, 10000, "ticks in a row beyond w_lock_check before the lock detector fires", dtype=I64),
        P("n_frozen", 20, "ticks", 2, 1000, "a clutch speed reading unchanged (to the bit) this many ticks in a row is frozen if also ...", dtype=I64),
        P("w_frozen_rad_s", 1.5, "rad/s", 0.1, 100.0, "... in gear: i_g i_d times the wheel speed reading moved this much since it last changed, or ..."),
        P("T_frozen_nm", 5.0, "N m", 0.1, 200.0, "... synchronizing: the cone's torque request was at least this on each of those ticks (the shaft moves by more than a reading's step a tick)"),
    ],
    derived=[
        TICK_FIELD,
        ("inv_dt", np.float64, ()),
        ("i_tot", np.float64, (N_GEARS + 1,)),      # ig*id per gear, index 0 = neutral
        ("T_rate_nm_s", np.float64, (N_GEARS + 1,)),       # clutch torque rate that gives j_max, clutch slipping
        ("T_slope_step", np.float64, (N_GEARS + 1,)),      # its slope's change per tick per tick (t_T_smooth)
        ("T_fade_rate_nm_s", np.float64, (N_GEARS + 1,)),  # engine torque rate that gives j_max, clutch locked, the first mode's overshoot included
        ("T_fade_slope_step", np.float64, (N_GEARS + 1,)),
        ("kc_accel", np.float64, (N_GEARS + 1,)),          # clutch-shaft acceleration per N m of slipping clutch, i^2 / (J_w + J_c i^2)
        ("phi_ratio_max_rad", np.float64, (N_GEARS + 1,)), # the ratio check's wind-up allowance per gear, clutch side: i^2 T_ratio_wind / k_tw
        ("x_creep_step_mm", np.float64, (N_GEARS + 1,)),   # the bearing's rise per tick as the plan's torque rises: T_rate / k_lin dt
        ("n_open_max", np.int64, ()),
        ("n_T_smooth", np.int64, ()),
        ("n_launch_max", np.int64, ()),
        ("n_pull_max", np.int64, ()),
        ("x_lock_step_mm", np.float64, ()),
        ("n_lock_soft", np.int64, ()),
        ("kp3", np.float64, ()),
        ("ki3_dt", np.float64, ()),
        ("ki_land_dt", np.float64, ()),             # J_e KI_land dt
        ("k_offload_dt", np.float64, ()),           # dt / t_offload
        ("s_hold_step", np.float64, ()),            # a_hold_release dt
        ("i3_lim", np.float64, ()),                 # integrator limit, same unit as the output
        ("inv_J_e", np.float64, ()),
        ("inv_J_c", np.float64, ()),
        ("rho_land_rad_s3", np.float64, ()),        # T_land_rate / J_e
        ("t_approach_s", np.float64, ()),           # the synchronization's lead for the bearing's approach
        ("a_lock", np.float64, ()),
        ("b_lock", np.float64, ()),
        ("est_a", np.float64, ()),                  # zoh low-pass with the estimate's delay (tau_est)
        ("est_b", np.float64, ()),
        ("obs_e_g1", np.float64, ()),               # observer gains (controller.estimator)
        ("obs_e_g2", np.float64, ()),
        ("obs_c_g1", np.float64, ()),
        ("obs_c_g2", np.float64, ()),
        ("obs_w_g1", np.float64, ()),
        ("obs_w_g2", np.float64, ()),
        ("bias_forget", np.float64, ()),
        ("k_tau_e_dt", np.float64, ()),             # k_tau_e dt
        ("inv_t_e_lead", np.float64, ()),
        ("T_lag_step_nm", np.float64, ()),          # T_lag_rate dt
        ("n_bumpless", np.int64, ()),            # 1 - dt / tau_bias
        ("bias_spread_nm2", np.float64, ()),
        ("x_step_mm", np.float64, ()),              # per-tick bearing steps
        ("x_close_step_mm", np.float64, ()),
        ("T_e_step_nm", np.float64, ()),
        ("w_e_up_step", np.float64, ()),            # per-tick engine reference steps, rad/s
        ("w_e_dn_step", np.float64, ()),
        ("w_e_jerk_step", np.float64, ()),          # rad/s per tick per tick
        ("k_track", np.float64, ()),
        ("k_T_smooth", np.float64, ()),         # torque ramps: approach rate 10 dt / t_T_smooth
        ("n_sync_max", np.int64, ()),
        ("n_gts_max", np.int64, ()),
        ("n_sc_max", np.int64, ()),
        ("n_safe_open", np.int64, ()),
        ("inv_guard", np.float64, ()),
        ("c_toe_nm_mm2", np.float64, ()),
        ("T_toe_nm", np.float64, ()),
        ("inv_k_lin", np.float64, ()),
        ("inv_dT_tab", np.float64, ()),
        ("inv_tab_mm", np.float64, (N_INV_TAB + 1,)),  # x - x_kiss at T = i * dT
        ("x_off_detect_mm", np.float64, ()),
        ("inv_count", np.float64, (KISS_BUF + 1,)),   # 1/n for averaging n samples
    ],
    fixed=TICK_FIXED,
    retired=RETIRED,
)


def tcu_cross_checks(p, where: str = "", label=None) -> None:
    """The checks that involve several TCU parameters, on a record or an array of records (a
    campaign checks all its variants at once); ParamError names the first failure and, for an
    array, `label(i)` of its variant."""
    def col(name):
        return np.atleast_1d(np.asarray(p[name], dtype=np.float64))

    def first(bad):
        idx = np.flatnonzero(bad)
        return int(idx[0]) if idx.size else None

    def tag(i):
        return f" ({label(i)})" if label is not None else ""

    prefix = f"{where}tcu."
    lo, hi = col("x_kiss_min_mm"), col("x_kiss_max_mm")
    i = first(lo > hi)
    if i is not None:
        raise ParamError(f"{prefix}x_kiss_min_mm = {lo[i]:g} mm is above x_kiss_max_mm = {hi[i]:g} mm{tag(i)}")
    reach, full = col("x_kiss_init_mm") + col("x_toe_mm"), col("x_full_mm")
    i = first(reach >= full)
    if i is not None:
        raise ParamError(f"{prefix}x_kiss_init_mm + x_toe_mm = {reach[i]:g} mm must be below x_full_mm = {full[i]:g} mm{tag(i)}")
    i = first(col("w_e_shift_min_rad_s") >= col("w_e_shift_max_rad_s"))
    if i is not None:
        raise ParamError(f"{prefix}w_e_shift_min_rad_s must be below w_e_shift_max_rad_s{tag(i)}")
    depth, learn = col("x_open_depth_mm"), col("x_bias_open_mm")
    i = first(depth < learn)
    if i is not None:
        raise ParamError(f"{prefix}x_open_depth_mm = {depth[i]:g} mm must be at least x_bias_open_mm = {learn[i]:g} mm "
                         f"(the engine torque bias is learned with the clutch parked open: docs/controller.md 3.1){tag(i)}")
    i = first(col("w_e_min_rad_s") + col("w_e_guard_rad_s") >= col("w_e_shift_min_rad_s"))
    if i is not None:
        raise ParamError(f"{prefix}w_e_min_rad_s + w_e_guard_rad_s must be below w_e_shift_min_rad_s "
                         f"(a shift would land inside the no-kill guard){tag(i)}")


def check_tcu_params(overrides: dict | None = None, where: str = ""):
    """A validated TCU parameter record without its derived constants (numba-free: what
    `amt-hil check` runs); `controller.tcu.make_tcu_params` adds them. Raises ParamError."""
    p = TCU.record(overrides, where=where)
    tcu_cross_checks(p, where)
    return p
