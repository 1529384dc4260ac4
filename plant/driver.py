"""The driver: plays a scenario's time-ordered events as pedal position and gear request.

The pedal moves to each new target at a bounded rate (a human foot does not step), the gear
request is the driver's selected gear and stays until the next `shift_to` event (7 = no request
before the first one). Events live in fixed-size arrays of the parameter record so the step
allocates nothing; MAX_EVENTS bounds a scenario.
"""
import numpy as np

from blocks.jit import njit
from blocks.params import Param, ParamTable, state_record

MAX_EVENTS = 256
GEAR_NONE = 7

DRIVER = ParamTable(
    "driver",
    [
        Param("dt_s", 0.001, "s", 1e-4, 0.01, "tick period"),
        Param("pedal_rate_per_s", 5.0, "1/s", 0.1, 1000.0, "pedal travel rate (full travel in 0.2 s)"),
        Param("pedal_init", 0.0, "1", 0.0, 1.0, "pedal position at the start"),
    ],
    derived=[
        ("n_events", np.int64, ()),
        ("ev_tick", np.int64, (MAX_EVENTS,)),
        ("ev_pedal", np.float64, (MAX_EVENTS,)),  # NaN = unchanged
        ("ev_gear", np.int64, (MAX_EVENTS,)),  # -1 = unchanged
        ("pedal_step", np.float64, ()),
    ],
)

DRIVER_DW = np.dtype([("next_event", np.int64), ("tick", np.int64), ("pedal", np.float64),
                      ("pedal_target", np.float64), ("gear_request", np.int64)])
DRIVER_Y = np.dtype([("pedal", np.float64), ("gear_request", np.int64)])


def make_driver_params(events, dt_s=0.001, overrides=None, where=""):
    """Driver parameter record from events: an iterable of (t_s, pedal or None, gear or None),
    in time order."""
    p = DRIVER.record({"dt_s": dt_s, **(overrides or {})}, where=where)
    events = list(events)
    if len(events) > MAX_EVENTS:
        raise ValueError(f"{where}events: {len(events)} events, at most {MAX_EVENTS}")
    p["n_events"] = len(events)
    p["ev_pedal"][:] = np.nan
    p["ev_gear"][:] = -1
    last = -1
    for k, (t_s, pedal, gear) in enumerate(events):
        tick = int(round(t_s / dt_s))
        if tick < last:
            raise ValueError(f"{where}events[{k}].t = {t_s} s is before the previous event")
        last = tick
        p["ev_tick"][k] = tick
        if pedal is not None:
            p["ev_pedal"][k] = pedal
        if gear is not None:
            p["ev_gear"][k] = gear
    p["pedal_step"] = p["pedal_rate_per_s"] * dt_s
    return p


def new_driver_records():
    return state_record(DRIVER_DW), state_record(DRIVER_Y)


@njit
def driver_reset(p, dw, y):
    dw["next_event"] = 0
    dw["tick"] = 0
    dw["pedal"] = p["pedal_init"]
    dw["pedal_target"] = p["pedal_init"]
    dw["gear_request"] = GEAR_NONE
    _apply_events(p, dw)
    dw["pedal"] = dw["pedal_target"]  # events at t = 0 are the initial condition, no ramp
    y["pedal"] = dw["pedal"]
    y["gear_request"] = dw["gear_request"]


@njit
def _apply_events(p, dw):
    while dw["next_event"] < p["n_events"] and p["ev_tick"][dw["next_event"]] <= dw["tick"]:
        k = dw["next_event"]
        if not np.isnan(p["ev_pedal"][k]):
            dw["pedal_target"] = p["ev_pedal"][k]
        if p["ev_gear"][k] >= 0:
            dw["gear_request"] = p["ev_gear"][k]
        dw["next_event"] += 1


@njit
def driver_step(p, dw, y):
    """Advance one tick; outputs the pedal (0..1) and the gear request (0..5, 7 = none)."""
    dw["tick"] += 1
    _apply_events(p, dw)
    d = dw["pedal_target"] - dw["pedal"]
    if d > p["pedal_step"]:
        d = p["pedal_step"]
    elif d < -p["pedal_step"]:
        d = -p["pedal_step"]
    dw["pedal"] += d
    y["pedal"] = dw["pedal"]
    y["gear_request"] = dw["gear_request"]
    return 0
