"""TCU calibrations: named parameter sets a scenario selects (`calibration = "comfort"`).

A calibration is a set of overrides of the TCU's parameter table (controller.params), applied
before the scenario's own `[tcu]` overrides. `standard` is the table's defaults. The torque
changes of every phase are sized for a vehicle jerk (`j_max_m_s3`, controller.design): each
program sets it a little under the jerk bound it is judged against (JERK_BOUND_M_S3), since
the driveline's first mode adds its overshoot on top. `comfort` also smooths the torque
ramps' ends over more time; `sport` only raises the jerk. The numbers are ours (docs/controller.md section 7 gives their measured effect).
"""
from __future__ import annotations

CALIBRATIONS: dict[str, dict] = {
    "standard": {},
    "comfort": {
        "j_max_m_s3": 8.5,
        "t_T_smooth_s": 0.06,
        # the full torque (224 N m) fades at this jerk in 1st gear in about 0.7 s: the opening's
        # bound must leave that time, or it cuts the fade short with a step
        "t_open_max_s": 1.2,
    },
    "sport": {
        "j_max_m_s3": 23.5,
    },
}
DEFAULT_CALIBRATION = "standard"
# the vehicle jerk each shift program is judged against (m/s^3): 17.6 (Chinese practice, DESIGN.md
# section 10) for the standard program, 10 (German practice) for comfort, 25 for sport (ours);
# the physical floor of a shift (plant.floor) is computed at it
JERK_BOUND_M_S3: dict[str, float] = {"standard": 17.6, "comfort": 10.0, "sport": 25.0}
DEFAULT_JERK_BOUND_M_S3 = JERK_BOUND_M_S3[DEFAULT_CALIBRATION]
