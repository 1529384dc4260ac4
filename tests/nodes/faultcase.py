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


def fault_toml(target, kind, t0, t1=None, **params) -> str:
    """One [[faults]] table: `target`, `kind`, t_start `t0`, t_end `t1` (none: to the end) and the
    kind's parameters."""
    lines = [f'target = "{target}"', f'kind = "{kind}"', f"t_start = {t0}"] + ([f"t_end = {t1}"] if t1 else [])
    lines += [f"{k} = {v!r}".replace("'", '"') for k, v in params.items()]
    return "[[faults]]\n" + "\n".join(lines) + "\n"
