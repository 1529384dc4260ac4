"""The compiled plant: the same trajectories jitted and in pure Python (NUMBA_DISABLE_JIT=1)
(that its step allocates nothing: the one allocation probe, tests/nodes/test_node_compile.py)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from plant.plant import make_plant_params
from tests.plant.test_plant_support import ratio, simulate

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: the plant with NUMBA_DISABLE_JIT in a subprocess

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parents[1]


# the realistic models on (docs/plant.md): engine paths and drag, toothed wheels, the EH actuator
REALISTIC = {"tau_e_s": 0.1, "tau_e_cut_s": 0.003, "T_drag_0_nm": 18.9, "T_drag_1_nm_s_rad": 0.028,
             "T_drag_2_nm_s2_rad2": 8.9e-5, "teeth_e": 60, "gap_teeth_e": 2, "teeth_c": 40, "teeth_w": 48,
             "actuator_model": 1}


def trajectory(realistic=False):
    """A run through every branch of the step: slipping launch-like close, lock-up, torque off,
    open, refused then done pull-out, synchronization, engagement, close, lock-up; engine lag,
    sensor noise, 5 % grade; with `realistic`, also the engine's two paths and drag, the toothed
    wheels and the electrohydraulic actuator. 450 ticks (~1-3 s in pure Python)."""
    over = {"noise_w_rad_s": 0.2, "noise_x_mm": 0.01, "tau_e_s": 0.02, "grade_pct": 5.0}
    p = make_plant_params(overrides={**over, **REALISTIC} if realistic else over)
    i2 = ratio(p, 2)
    x_k = p["x_kiss_mm"]
    y0, out, _ = simulate(
        p, (2, 320.0, 290.0, 290.0 / i2, x_k + 1.0, 80.0), 450,
        T_e=lambda t: float(np.interp(t, [0, 0.08, 0.16, 0.3, 0.4], [80, 80, 0, 30, 60])),
        x_c=lambda t: float(np.interp(t, [0, 0.05, 0.1, 0.16, 0.25, 0.3, 0.4], [x_k + 1, 9, 9, 0, 0, x_k, 9])),
        T_s=lambda t: 0.0 if t < 0.1 else 15.0,
        gear=lambda t: 2 if t < 0.1 else 3,
    )
    return out


def _run(code, env_extra, script, timeout=300):
    """Run `code` as the file `script` (a file, so that numba can cache what it defines)."""
    script.write_text(textwrap.dedent(code))
    env = {**os.environ, **env_extra, "PYTHONPATH": os.pathsep.join([str(TESTS), str(ROOT)])}
    res = subprocess.run([sys.executable, str(script)], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


@pytest.mark.parametrize("realistic", [False, True], ids=["paper", "realistic"])
def test_trajectory_is_the_same_jitted_and_with_numba_disabled(tmp_path, realistic):
    out_jit = trajectory(realistic)
    # the run really went through the events it is meant to exercise
    assert set(out_jit["gear"]) == {0, 2, 3}
    assert out_jit["locked"][0] == 0 and out_jit["locked"][-1] == 1
    path = tmp_path / "nojit.npy"
    _run(f"""
        import numba, numpy as np
        assert numba.config.DISABLE_JIT
        import test_plant_compile as m
        np.save({str(path)!r}, m.trajectory({realistic!r}))
        """, {"NUMBA_DISABLE_JIT": "1"}, tmp_path / "nojit_run.py")
    out_py = np.load(path)
    assert out_py.dtype == out_jit.dtype
    for name in out_jit.dtype.names:
        a, b = out_jit[name], out_py[name]
        if a.dtype.kind == "i":
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:
            # fastmath is off, so LLVM keeps IEEE order of operations; only libm calls (atan,
            # sin, cos in plant_init) may differ in the last bit: 1e-12 relative, plus 1e-12 of
            # the signal's own scale for values that pass through zero
            scale = max(1.0, float(np.max(np.abs(a))))
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * scale, err_msg=name)
