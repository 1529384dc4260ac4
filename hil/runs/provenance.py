"""Which code made a run: the package version, the git commit of the checkout (if it is one)
and a digest of the sources and data that decide a run's numbers.

metrics.json records it (`code`), campaigns' manifests too, so that two results can be told
apart or matched later. The digest covers every .py file of the blocks, controller, plant and
hil packages, the DBC and the built-in scenarios: two checkouts with the same digest compute
the same runs.
"""
from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = ("blocks", "controller", "plant", "hil")
_DATA = ("*.py", "*.dbc", "*.toml")


def sources_digest() -> str:
    """sha256 over the sources and data files of the rig's packages (paths and contents)."""
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        files = sorted(f for pattern in _DATA for f in (_ROOT / pkg).rglob(pattern) if "__pycache__" not in f.parts)
        for f in files:
            h.update(str(f.relative_to(_ROOT)).encode())
            h.update(b"\0")
            h.update(f.read_bytes())
    return h.hexdigest()


def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.cache
def code_version() -> dict:
    """{"version", "git_commit", "git_dirty", "sources_sha256"}; git fields None outside a checkout."""
    try:
        version = metadata.version("amt-hil")
    except metadata.PackageNotFoundError:
        version = None
    commit = _git("rev-parse", "HEAD") if (_ROOT / ".git").exists() else None
    dirty = None
    if commit is not None:
        status = _git("status", "--porcelain", "--untracked-files=no", "--", *_PACKAGES)
        dirty = bool(status) if status is not None else None
    return {"version": version, "git_commit": commit, "git_dirty": dirty, "sources_sha256": sources_digest()}


def run_record(scenario, plant_side, tcu_side, command: str, **rig) -> tuple[dict, str]:
    """(metrics.json's reproduction keys, the resolved scenario's TOML) of a run about to start.

    metrics.json gets `parameters` (every plant, TCU and driver parameter as resolved after
    the wear curve and the overrides), `rig` (the command and whatever `rig` adds: bus, mode,
    DBC), `code` (`code_version`) and `tcu_variant` (the TCU's number format: float64, float32, fixed),
    and `param_rounding` where the float64 TCU's parameters were rounded (a floor's run)."""
    from hil.sim.resolved import resolved_parameters, resolved_scenario_toml

    code = code_version()
    tcu_p = tcu_side.design_p if tcu_side.design_p is not None else tcu_side.tcu_p
    params = resolved_parameters(plant_side.plant_p, tcu_p, plant_side.drv_p)
    record = {"parameters": params, "rig": {"command": command, **rig}, "code": code,
              "tcu_variant": tcu_side.variant}
    rerun = "`amt-hil sim` or `amt-hil run` on this file reruns the run"
    if tcu_side.param_rounding is not None:
        record["param_rounding"] = tcu_side.param_rounding
        rerun = f"`amt-hil sim --round-params {tcu_side.param_rounding}` on this file reruns the run"
    where = f"amt-hil {code['version'] or ''} {command}".replace("  ", " ")
    comment = (f"Resolved scenario of '{scenario.name}' ({scenario.source}), written by {where}.\n"
               f"Every parameter is explicit: {rerun}.")
    return record, resolved_scenario_toml(scenario, plant_side.plant_p, tcu_p, comment)
