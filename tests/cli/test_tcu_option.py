"""`--tcu float64|float32|fixed` on `amt-hil sim` and `amt-hil run`: metrics.json says which
TCU ran (and a fixed-point one's overflows); an unknown variant is refused in one line, before
any output."""
import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: a new interpreter per run

AMT = [sys.executable, "-m", "hil.cli"]


def amt(*args):
    return subprocess.run(AMT + list(args), capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("cmd", ["sim", "run"])
def test_float32_runs_and_metrics_say_so(tmp_path, cmd):
    out64, out32 = tmp_path / "a", tmp_path / "b"
    extra = ["--no-trace"] if cmd == "run" else []
    r = amt(cmd, "upshift-2-3", "--out", str(out64), *extra)
    assert r.returncode == 0, r.stderr
    r = amt(cmd, "upshift-2-3", "--out", str(out32), "--tcu", "float32", *extra)
    assert r.returncode == 0, r.stderr
    m64, m32 = (json.loads((o / "metrics.json").read_text()) for o in (out64, out32))
    assert m64["tcu_variant"] == "float64" and m32["tcu_variant"] == "float32"
    assert m32["all_shifts_completed"]
    (a,), (b,) = m64["shifts"], m32["shifts"]
    assert b["duration_s"] == pytest.approx(a["duration_s"], rel=0.01)
    assert b["energy_J"] == pytest.approx(a["energy_J"], rel=0.01)
    # the resolved scenario is the float64 design's (it reruns either variant)
    assert (out64 / "scenario.toml").read_text().split("\n", 3)[3] == (out32 / "scenario.toml").read_text().split("\n", 3)[3]


@pytest.mark.parametrize("cmd", ["sim", "run"])
def test_the_fixed_point_tcu_runs_and_metrics_say_so_with_its_overflows(tmp_path, cmd):
    """In process (`sim`) and behind its CAN node (`run`: the DBC's raw integers in and out)."""
    extra = ["--no-trace"] if cmd == "run" else []
    r = amt(cmd, "upshift-2-3", "--out", str(tmp_path / "fx"), "--tcu", "fixed", *extra)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "fx" / "metrics.json").read_text())
    assert m["tcu_variant"] == "fixed" and m["all_shifts_completed"]
    assert m["tcu_overflows"] == {"total": 0, "by_signal": {}}
    assert m["false_alarms"]["count"] == 0 if cmd == "run" else "false_alarms" not in m


@pytest.mark.parametrize("cmd", ["sim", "run"])
def test_unknown_variants_are_refused_in_one_line(tmp_path, cmd):
    r = amt(cmd, "upshift-2-3", "--out", str(tmp_path / "o"), "--tcu", "float16")
    assert r.returncode == 2 and "invalid choice: 'float16'" in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_dbc_the_fixed_point_node_cannot_take_is_refused_in_one_line_before_the_nodes_start(tmp_path):
    """Checked by `run` itself, also for a bus whose TCU node is a process of its own (it would
    otherwise die there with a traceback on its stderr)."""
    from hil.can.dbc import DEFAULT_DBC

    dbc = tmp_path / "scaled.dbc"
    dbc.write_text(DEFAULT_DBC.read_text().replace("SG_ GearEngaged : 12|3@1+ (1,0)", "SG_ GearEngaged : 12|3@1+ (2,0)"))
    r = amt("run", "upshift-2-3", "--out", str(tmp_path / "o"), "--dbc", str(dbc), "--no-trace", "--tcu", "fixed")
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "scaled.dbc: message PLANT_Actuation: signal GearEngaged" in r.stderr
    assert not (tmp_path / "o").exists()


FLOAT_RUNS_PROBE = """
import sys
import numpy as np
from numba import njit
from hil.cli.main import main
from controller.precision import as_float, bound, lit, within

for argv in ({runs}):
    assert main(list(argv)) == 0, argv

# the overloads type afresh here (no cache): a float TCU's compile must not load qtype either
@njit(cache=False)
def probe(x):
    y = within(bound(lit(x, 0.5) * x, 4), x, lit(x, 2.0))
    return as_float(y)

for t in (np.float64, np.float32):
    assert probe(t(1.5)) == 0.75
print(sorted(m for m in sys.modules if m == "controller.qtype"))
"""


def test_float_runs_never_load_the_fixed_point_machinery(tmp_path):
    # controller.qtype registers a numba rewrite and a typeof for numpy void when imported: a
    # float64 or float32 run, in-process or on the rig's nodes, must not pay for or risk it
    runs = [("sim", "upshift-2-3", "--out", str(tmp_path / "a")),
            ("sim", "upshift-2-3", "--tcu", "float32", "--out", str(tmp_path / "b")),
            ("run", "upshift-2-3", "--bus", "virtual", "--no-trace", "--out", str(tmp_path / "c"))]
    r = subprocess.run([sys.executable, "-c", FLOAT_RUNS_PROBE.format(runs=", ".join(map(repr, runs)) + ",")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == "[]"
    # and the probe sees the machinery when it is there: a fixed-point run loads it
    r = subprocess.run([sys.executable, "-c", FLOAT_RUNS_PROBE.format(
        runs=repr(("sim", "upshift-2-3", "--tcu", "fixed", "--out", str(tmp_path / "d"))) + ",")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == "['controller.qtype']"
