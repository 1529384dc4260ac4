"""TCU calibrations: named parameter sets a scenario selects (`calibration = "comfort"`).

A calibration is a set of overrides of the TCU's parameter table (controller.params), applied
before the scenario's own `[tcu]` overrides. `standard` is the table's defaults. `comfort`
trades time for smoothness: a lower jerk the torque changes are sized for, a gentler slip
landing with more of the clutch's rate kept in reserve, a slower creep onto the kiss point, and a softer end of the synchronizer's torque.
The numbers are ours (docs/controller.md section 8 gives their measured effect).
"""
from __future__ import annotations

CALIBRATIONS: dict[str, dict] = {
    "standard": {},
    "comfort": {
        "j_max_m_s3": 7.0,
        "r_land_max_rad_s2": 250.0,
        "land_share": 0.4,
        "x_creep_rate_mm_s": 8.0,
        "t_T_smooth_s": 0.06,
        "k_sync_land_nm_s": 0.25,
        # the full torque (224 N m) fades at 7 m/s^3 in 1st gear in 0.92 s: the opening's bound
        # must leave that time, or it cuts the fade short with a step
        "t_open_max_s": 1.2,
    },
}
DEFAULT_CALIBRATION = "standard"
# the vehicle jerk each shift program is judged against (m/s^3): 17.6 (Chinese practice, DESIGN.md
# section 10) for the standard program, 10 (German practice) for comfort, 25 for sport (ours);
# the physical floor of a shift (plant.floor) is computed at it
JERK_BOUND_M_S3: dict[str, float] = {"standard": 17.6, "comfort": 10.0, "sport": 25.0}
DEFAULT_JERK_BOUND_M_S3 = JERK_BOUND_M_S3[DEFAULT_CALIBRATION]
