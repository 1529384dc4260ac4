"""A shift's timeline: where its time goes, phase by phase and within the closing, as a
Markdown table (docs/controller.md section 4 shows the one of `upshift-2-3`).

    python -m hil.runs.timeline upshift-2-3 [--shift N] [--calibration comfort]

Each row is a stretch of the shift with what the TCU does there and what the car sees at its
end: the engine speed and torque request, the clutch's true torque, the slip, the vehicle's
acceleration. The stretches are the phases, with slipping-opening split at the fade's end
(the engine's torque request at its target) and slipping-closing at the disks' first torque
(the clutch's true torque above 5 N m) and at the slip's last 5 rad/s.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from controller.calibrations import CALIBRATIONS
from blocks.codes import (
    GO_TO_SLIPPING,
    PHASE_NAMES,
    SLIPPING_CLOSING,
    SLIPPING_OPENING,
    SYNCHRONIZATION,
)

FADED_NM = 1.0     # the fade's end: the torque request within this of its target (0 N m)
TOUCH_NM = 5.0     # the disks' first torque in the closing
LAST_SLIP_RAD_S = 5.0

WHAT = {
    "fade": "the engine's torque fades at the jerk-sized rate; the bearing follows it down",
    "release": "the clutch's capacity comes off; the gear is pulled out",
    "sync": "the synchronizer's cone brings the clutch shaft to the new gear's speed",
    "approach": "the bearing moves fast to the near end of the kiss belief's band",
    "to first torque": "the bearing rises through the band at the torque plan's rate until the disks carry torque",
    "inertia phase": "the clutch's torque rises to the car's plan, the engine is pulled to the new speed",
    "landing": "the engine meets the clutch's torque: the slip lands with zero slip rate",
}


def _stretches(sig, k0, k1):
    """(name, first tick, end tick) of a shift's stretches between ticks k0 and k1."""
    ph = sig["phase"]
    cuts = []
    for k in range(k0, k1):
        p = ph[k]
        if p == SLIPPING_OPENING:
            name = "fade" if abs(sig["T_e_ref"][k]) > FADED_NM else "release"
        elif p == SYNCHRONIZATION:
            name = "sync"
        elif p == GO_TO_SLIPPING:
            name = "approach"
        elif p == SLIPPING_CLOSING:
            slip = abs(sig["w_e"][k] - sig["w_c"][k])
            if not cuts or cuts[-1][0] not in ("inertia phase", "landing"):
                name = "to first torque" if abs(sig["T_c"][k]) < TOUCH_NM else "inertia phase"
            else:
                name = "landing" if slip < LAST_SLIP_RAD_S else cuts[-1][0]
        else:
            name = PHASE_NAMES[p].lower()
        if not cuts or cuts[-1][0] != name:
            cuts.append([name, k, k + 1])
        else:
            cuts[-1][2] = k + 1
    return cuts


def timeline_markdown(signals: np.ndarray, shift: dict, dt_s: float) -> str:
    """The Markdown table of one shift (a `compute_metrics` shift) of a run's signals."""
    k0 = int(round(shift["t_request"] / dt_s))
    k1 = int(round(shift["t_lockup"] / dt_s)) if shift["t_lockup"] is not None else len(signals)
    rows = ["| stretch | from (ms) | length (ms) | what the TCU does | at its end: w_e (rad/s), slip (rad/s), "
            "T_e_ref (N m), T_c (N m), a (m/s^2) |", "|---|---|---|---|---|"]
    for name, a, b in _stretches(signals, k0, k1):
        e = signals[b - 1]
        rows.append(f"| {name} | {(a - k0) * dt_s * 1e3:.0f} | {(b - a) * dt_s * 1e3:.0f} | {WHAT.get(name, '')} | "
                    f"{e['w_e']:.0f}, {e['w_e'] - e['w_c']:.1f}, {e['T_e_ref']:.0f}, {e['T_c']:.0f}, {e['a']:.2f} |")
    rows.append(f"| **total** | | **{shift['duration_s'] * 1e3:.0f}** | request to lock-up; floor "
                f"{shift['duration_floor_s'] * 1e3:.0f} ms (plant.floor), ratio {shift['floor_ratio']:.2f} | |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    from hil.runs.metrics import scenario_metrics
    from hil.sim.cosim import simulate
    from hil.sim.scenario import ScenarioError, load_scenario

    ap = argparse.ArgumentParser(prog="python -m hil.runs.timeline", description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="a built-in scenario's name or a scenario file")
    ap.add_argument("--shift", type=int, default=0, help="which shift of the run (0 = the first)")
    ap.add_argument("--calibration", default=None, choices=sorted(CALIBRATIONS),
                    help="the TCU calibration to run (default: the scenario's)")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
        if args.calibration is not None:
            sc = dataclasses.replace(sc, calibration=args.calibration)
    except (ScenarioError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    signals = simulate(sc).signals
    shifts = scenario_metrics(sc, signals)["shifts"]
    if not 0 <= args.shift < len(shifts):
        print(f"error: --shift {args.shift}: the run has shifts 0..{len(shifts) - 1}", file=sys.stderr)
        return 2
    sh = shifts[args.shift]
    dt = float(signals["t"][1] - signals["t"][0])
    print(f"{sc.name}, shift {args.shift}: {sh['from_gear']} -> {sh['to_gear']}, {sh['outcome']}\n")
    print(timeline_markdown(signals, sh, dt), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
