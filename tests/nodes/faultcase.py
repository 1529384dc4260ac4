"""Scenario files with [[faults]] for the tests: a built-in scenario's text plus fault tables."""
from __future__ import annotations

from pathlib import Path

from hil.sim.scenario import _scenario_dir, load_scenario


def faulted(tmp_path: Path, faults: str, base: str = "upshift-2-3", name: str = "faulted", replace: dict | None = None):
    """Load `base` with the TOML `faults` ([[faults]] tables) appended; `replace` swaps text in
    the base first (e.g. a shorter duration)."""
    text = (_scenario_dir() / f"{base}.toml").read_text()
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    path = Path(tmp_path) / f"{name}.toml"
    path.write_text(text + "\n" + faults)
    return load_scenario(path)
