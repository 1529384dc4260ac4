"""signals.mf4: a run's signals in ASAM MDF 4.10, beside signals.csv (`--mf4`; docs/mdf4.md).

The file holds what signals.csv holds and what a measurement tool needs to read it alone:
- channel group "signals": every column of signals.csv as a channel of the same name, with its
  unit and its description (hil.sim.signals.SIGNAL_FIELDS) as comment, on the master channel
  `t` (s, one sample per 1 ms tick). Floats are float64, integers int64, as in the run's own
  record. The phase and the gear channels carry value-to-text conversions naming each code
  (blocks.codes), the status and detector words bit-field conversions naming each bit
  (controller.status, plant.plant, blocks.detectors): a tool shows "SLIPPING_CLOSING" and
  "ST_SHIFT_DONE|ST_KISS_UPDATED" where the CSV has 4 and 1536;
- channel group "shifts": one sample per shift of metrics.json, on the master `t_request`;
- the header: the scenario, the TCU number format, the code version and the rig, as MDF4's
  common properties; attachments: the resolved scenario (scenario.toml, every parameter
  explicit) and the resolved parameters (parameters.json).

asammdf writes it; it is the optional extra `mdf` (`pip install 'amt-hil[mdf]'`), and asking
for MDF4 without it fails with one line naming the extra (hil.can.recorder.require_asammdf).
"""
from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np


# shift fields of metrics.json written as channels of the "shifts" group, with their units
SHIFT_CHANNELS = (("from_gear", ""), ("to_gear", ""), ("outcome", ""), ("t_end", "s"), ("t_lockup", "s"),
                  ("duration_s", "s"), ("energy_J", "J"), ("slip_accel_lockup_rad_s2", "rad/s^2"),
                  ("jerk_peak_m_s3", "m/s^3"), ("w_e_min_rad_s", "rad/s"), ("energy_ratio", "1"),
                  ("duration_floor_s", "s"), ("floor_ratio", "1"))


def _value_texts(codes: dict[int, str]) -> dict:
    conv = {"default_addr": b"unknown"}
    for i, (v, text) in enumerate(sorted(codes.items())):
        conv[f"val_{i}"] = v
        conv[f"text_{i}"] = text.encode()
    return conv


def _bit_texts(bits: dict[int, str]) -> dict:
    # each bit its own range table: asammdf's shorthand (text_i with upper_i/lower_i) builds
    # the second and later ones with the wrong keys (asammdf 8.8), so they are given whole
    conv = {}
    for i, (bit, text) in enumerate(sorted(bits.items())):
        conv[f"mask_{i}"] = bit
        conv[f"text_{i}"] = {"upper_0": bit, "lower_0": bit, "text_0": text.encode(), "default_addr": b""}
    return conv


def _prefixed(module, prefix: str) -> dict[int, str]:
    return {v: k for k, v in vars(module).items() if k.startswith(prefix) and isinstance(v, int) and v > 0}


def conversions() -> dict[str, dict]:
    """{signals.csv column: asammdf conversion} of the coded integer columns."""
    import controller.status as tcu_status
    import plant.plant as plant
    from blocks import codes
    from blocks.detectors import DETECTORS

    phases = dict(enumerate(codes.PHASE_NAMES))
    gears = {codes.GEAR_NEUTRAL: "neutral", codes.GEAR_NONE: "none",
             **{g: f"gear {g}" for g in range(1, codes.N_GEARS + 1)}}
    gear = _value_texts(gears)
    return {
        "phase": _value_texts(phases),
        "gear": gear, "target_gear": gear, "gear_cmd": gear, "gear_request": gear,
        "tcu_status": _bit_texts(_prefixed(tcu_status, "ST_")),
        "plant_status": _bit_texts(_prefixed(plant, "ST_")),
        "detectors_tcu": _bit_texts({b: n for n, node, b, _ in DETECTORS if node == "tcu"}),
        "detectors_plant": _bit_texts({b: n for n, node, b, _ in DETECTORS if node == "plant"}),
        "locked": _value_texts({0: "slipping", 1: "locked"}),
    }


def _header_comment(metrics: dict) -> str:
    code = metrics.get("code") or {}
    props = {"scenario": metrics.get("scenario"), "source": metrics.get("source"),
             "tcu_variant": metrics.get("tcu_variant"), "code_version": code.get("version"),
             "code_git_commit": code.get("git_commit"), "code_git_dirty": code.get("git_dirty"),
             "code_sources_sha256": code.get("sources_sha256"),
             "rig": json.dumps(metrics.get("rig"), sort_keys=True) if metrics.get("rig") is not None else None}
    rows = "".join(f'<e name="{k}">{escape(str(v))}</e>' for k, v in props.items() if v is not None)
    text = f"amt-hil run of scenario {metrics.get('scenario')}: one sample per 1 ms tick"
    return f"<HDcomment><TX>{escape(text)}</TX><common_properties>{rows}</common_properties></HDcomment>"


def _shift_signals(shifts: list[dict]):
    from asammdf import Signal

    from hil.runs.metrics import OUTCOMES

    t = np.array([s["t_request"] for s in shifts], np.float64)
    out = []
    for name, unit in SHIFT_CHANNELS:
        if name == "outcome":
            v = np.array([OUTCOMES.index(s["outcome"]) for s in shifts], np.int64)
            conv = _value_texts(dict(enumerate(OUTCOMES)))
        elif name in ("from_gear", "to_gear"):
            v, conv = np.array([s[name] for s in shifts], np.int64), None
        else:
            v = np.array([np.nan if s[name] is None else s[name] for s in shifts], np.float64)
            conv = None
        out.append(Signal(v, t, name=name, unit=unit, conversion=conv, master_metadata=("t_request", 1),
                          comment=f"metrics.json shifts[].{name}"))
    return out


def write_signals_mf4(path: str | Path, signals: np.ndarray, metrics: dict, scenario_toml: str | None = None) -> None:
    """Write `signals` (a hil.sim.signals.SIGNALS_DTYPE array) and `metrics` (metrics.json's
    content: its shifts, scenario, code and parameters) to `path` as MDF 4.10."""
    from asammdf import MDF, Signal

    from hil.sim.signals import SIGNAL_FIELDS

    convs = conversions()
    t = np.ascontiguousarray(signals["t"])
    channels = [Signal(np.ascontiguousarray(signals[name]), t, name=name, unit=unit, comment=desc,
                       conversion=convs.get(name), master_metadata=("t", 1))
                for name, _, unit, desc in SIGNAL_FIELDS if name != "t"]
    mdf = MDF(version="4.10")
    try:
        mdf.header.comment = _header_comment(metrics)
        mdf.append(channels, comment="signals: the columns of signals.csv, one sample per tick", common_timebase=True)
        shifts = metrics.get("shifts") or []
        if shifts:
            mdf.append(_shift_signals(shifts), comment="shifts: one sample per shift of metrics.json",
                       common_timebase=True)
        if scenario_toml is not None:
            mdf.attach(scenario_toml.encode(), file_name="scenario.toml", comment="the resolved scenario", embedded=True)
        if metrics.get("parameters") is not None:
            mdf.attach(json.dumps(metrics["parameters"], indent=1).encode(), file_name="parameters.json",
                       comment="every plant, TCU and driver parameter as resolved", embedded=True)
        mdf.save(str(path), overwrite=True)
    finally:
        mdf.close()


def _frame_signals(spec, frames: list, prefix: str):
    """asammdf Signals of every DBC signal of message `spec` (hil.can.dbc.MessageSpec) over
    `frames`, decoded with cantools (raw codes kept integer, their DBC value tables as texts)."""
    from asammdf import Signal

    msg = spec.message
    t = np.array([f.timestamp for f in frames], np.float64)
    rows = [msg.decode(bytes(f.data), decode_choices=False, scaling=True) for f in frames]
    out = []
    for sig in msg.signals:
        integer = sig.scale == 1 and sig.offset == 0 and not sig.is_float
        v = np.array([r[sig.name] for r in rows], np.int64 if integer else np.float64)
        conv = _value_texts({int(k): str(c) for k, c in sig.choices.items()}) if sig.choices else None
        out.append(Signal(v, t, name=f"{prefix}{spec.name}.{sig.name}", unit=sig.unit or "", conversion=conv,
                          comment=sig.comment or f"{spec.name}.{sig.name} (DBC)", master_metadata=("t", 1)))
    return out


def write_frames_mf4(path: str | Path, matrix, groups: list[tuple[str, str, list]], comment: str) -> None:
    """`groups` [(label, message name, frames)] decoded with `matrix` (hil.can.dbc.CanMatrix),
    one channel group each, its channels named `label.Message.Signal`, to `path` as MDF 4.10."""
    from asammdf import MDF

    mdf = MDF(version="4.10")
    try:
        mdf.header.comment = f"<HDcomment><TX>{escape(comment)}</TX></HDcomment>"
        for label, name, frames in groups:
            if frames:
                mdf.append(_frame_signals(matrix.messages[name], frames, f"{label}."), common_timebase=True,
                           comment=f"{label}: {name} frames decoded with {matrix.path.name}")
        mdf.save(str(path), overwrite=True)
    finally:
        mdf.close()
