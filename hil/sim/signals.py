"""The recorded signals of a run: one row per 1 ms tick, and their CSV file.

`SIGNALS_DTYPE` is the record that `hil.sim.cosim` (and the HIL nodes) fill tick by tick from jitted
code, so every field is float64 or int64. The first 14 columns are the contract of
docs/architecture.md (`signals.csv`); the rest are extras for metrics and debugging.

Units: time in s, speeds in rad/s, bearing positions in mm, torques in N m, speed of the car in
m/s, its acceleration in m/s^2, energies in J (cumulative from the start of the run).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from blocks.errors import InputError

F = np.float64
I = np.int64

# (name, dtype, unit, description); the order is the column order of signals.csv.
SIGNAL_FIELDS: tuple[tuple[str, type, str, str], ...] = (
    ("t", F, "s", "time of the tick"),
    ("phase", I, "", "TCU phase code (docs/architecture.md)"),
    ("gear", I, "", "true engaged gear, 0 = neutral"),
    ("w_e", F, "rad/s", "true engine speed"),
    ("w_c", F, "rad/s", "true clutch (gearbox input shaft) speed"),
    ("w_w", F, "rad/s", "true wheel speed"),
    ("x_c", F, "mm", "true bearing position"),
    ("x_c_ref", F, "mm", "bearing position request from the TCU"),
    ("T_e", F, "N m", "true engine torque"),
    ("T_e_ref", F, "N m", "engine torque request from the TCU"),
    ("T_c", F, "N m", "true torque transmitted by the clutch"),
    ("T_c_hat", F, "N m", "TCU's estimate of the clutch torque, eq. (7)"),
    ("w_e_ref", F, "rad/s", "TCU's engine speed reference"),
    ("w_c_ref", F, "rad/s", "TCU's clutch speed reference"),
    # extras
    ("target_gear", I, "", "gear the TCU is shifting to (or holds)"),
    ("gear_cmd", I, "", "gear the TCU commands the gearbox actuator to"),
    ("gear_request", I, "", "driver's gear request, 7 = none"),
    ("pedal", F, "1", "accelerator pedal, 0..1"),
    ("T_s", F, "N m", "true synchronizer torque"),
    ("T_s_ref", F, "N m", "synchronizer torque request from the TCU"),
    ("locked", I, "", "1 while the clutch is locked (plant physics)"),
    ("v", F, "m/s", "vehicle speed"),
    ("a", F, "m/s^2", "vehicle acceleration"),
    ("x_kiss_est", F, "mm", "TCU's kiss point estimate"),
    ("E_engine", F, "J", "work done by the engine"),
    ("E_clutch", F, "J", "energy dissipated in the clutch, eq. (17)"),
    ("E_sync", F, "J", "energy dissipated in the synchronizer"),
    ("E_damp", F, "J", "energy dissipated in the driveline damping"),
    ("E_load", F, "J", "energy taken by rolling resistance and drag"),
    ("E_kin", F, "J", "kinetic plus potential energy of the car and the driveline"),
    ("tcu_status", I, "", "TCU status bit flags"),
    ("plant_status", I, "", "plant status bit flags"),
    # the TCU's loops (controller.laws.loop_info): P, I, feedforward and limit flag, for tuning
    ("c3_p", F, "N m", "engine speed loop (C3): proportional part of the torque request"),
    ("c3_i", F, "N m", "engine speed loop: integral part"),
    ("c3_ff", F, "N m", "engine speed loop: feedforward (C1 and the estimated clutch torque)"),
    ("c3_lim", I, "", "1 while the engine speed loop's output sat on a limit"),
    ("slip_p", F, "N m", "slip loop (clutch torque, slipping-closing): proportional part"),
    ("slip_i", F, "N m", "slip loop: integral part"),
    ("slip_ff", F, "N m", "slip loop: feedforward (engine torque, inertia of the slip, slip rate)"),
    ("slip_lim", I, "", "1 while the slip loop's output sat on a limit (its rate or range)"),
    ("sync_p", F, "N m", "synchronizer loop: proportional part"),
    ("sync_i", F, "N m", "synchronizer loop: integral part"),
    ("sync_ff", F, "N m", "synchronizer loop: feedforward"),
    ("sync_lim", I, "", "1 while the synchronizer loop's output sat on a limit"),
    # detector words (blocks.detectors): which detectors were active on the tick
    ("detectors_tcu", I, "", "TCU detector bits of TCU step k (blocks.detectors)"),
    ("detectors_plant", I, "", "plant node detector bits of tick k (blocks.detectors; 0 in a sim)"),
)

CONTRACT_COLUMNS: tuple[str, ...] = tuple(f[0] for f in SIGNAL_FIELDS[:14])
# the loop columns and where each sits in TCU_Y's loop_info (loop row, part column)
LOOP_PARTS = ("p", "i", "ff", "lim")
LOOP_COLUMNS: tuple[tuple[str, int, int], ...] = tuple(
    (f"{loop}_{part}", r, c) for r, loop in enumerate(("c3", "slip", "sync")) for c, part in enumerate(LOOP_PARTS))
SIGNALS_DTYPE = np.dtype([(name, dt) for name, dt, _, _ in SIGNAL_FIELDS])
UNITS: dict[str, str] = {name: unit for name, _, unit, _ in SIGNAL_FIELDS}

# 10 significant digits keep 1 ms over a 600 s run (600.001), 0.001 mm and 0.01 rad/s, and
# energies of a few MJ to better than 0.01 J.
FLOAT_FORMAT = "%.10g"
CSV_CHUNK_ROWS = 20_000


class SignalsError(InputError):
    """A signals CSV file is missing, malformed or has columns other than SIGNALS_DTYPE's."""


def write_csv(path: str | Path, signals: np.ndarray) -> None:
    """Write `signals` (a SIGNALS_DTYPE array) to `path` with a header of field names."""
    if signals.dtype != SIGNALS_DTYPE:
        raise SignalsError(f"{path}: signals must have SIGNALS_DTYPE, got {signals.dtype}")
    row_fmt = ",".join("%d" if signals.dtype[name].kind == "i" else FLOAT_FORMAT for name in signals.dtype.names) + "\n"
    # One %-format per row over tolist() tuples is about twice as fast as np.savetxt; chunks
    # bound the memory of the text of long runs.
    with open(path, "w", newline="") as f:
        f.write(",".join(signals.dtype.names) + "\n")
        for i in range(0, len(signals), CSV_CHUNK_ROWS):
            f.write("".join([row_fmt % row for row in signals[i : i + CSV_CHUNK_ROWS].tolist()]))


def read_csv(path: str | Path) -> np.ndarray:
    """Read a signals CSV written by `write_csv` back into a SIGNALS_DTYPE array."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), None)
    except OSError as e:
        raise SignalsError(f"{path}: cannot read ({e.strerror})") from None
    expected = list(SIGNALS_DTYPE.names)
    if header != expected:
        raise SignalsError(f"{path}: header does not match SIGNALS_DTYPE columns ({','.join(expected)})")
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise SignalsError(f"{path}: malformed row ({e})") from None
    if table.size == 0:
        return np.zeros(0, SIGNALS_DTYPE)
    if table.shape[1] != len(expected):
        raise SignalsError(f"{path}: rows have {table.shape[1]} values, expected {len(expected)}")
    out = np.zeros(table.shape[0], SIGNALS_DTYPE)
    for j, name in enumerate(expected):
        out[name] = table[:, j]
    return out
