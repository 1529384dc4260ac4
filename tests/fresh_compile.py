"""Fresh compiles for the tests that read compiled code, run in the background.

Some tests read the LLVM IR of the compiled steps: no double arithmetic in the float32 TCU,
integers only in the fixed-point one, no allocation in the plant, TCU and node steps. numba keeps
no IR for code it loads from its cache, so each of them compiles afresh, in a child process with
an empty cache of its own: 15 s to 95 s each, about 210 s in all with a fresh cache, nearly all
of it on one core. The suite itself runs on one core, and the machines have two.

So a test declares its compile as a probe (`@probe(CODE)`: Python source that prints its
findings on stdout), and the compiles start as soon as the suite's collection is done, one at a
time in a background thread, in the order the tests will run. The test takes the finished child
from the `fresh_compile` fixture (tests/conftest.py) and asserts on it, waiting if it is not
done yet. Only the collected tests' probes run: `pytest -k` on one test compiles one probe.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARKER = "fresh_compile"


def probe(code: str, timeout_s: float = 900.0):
    """Mark a test whose fresh compile is `code`, run as a file (so that numba can cache what
    it defines, in the child's own empty cache) from the checkout, within `timeout_s`."""
    return getattr(pytest.mark, MARKER)(code=textwrap.dedent(code), timeout_s=timeout_s)


class Probes:
    """The marked tests' compiles, one child at a time on a background thread."""

    def __init__(self, items):
        # the environment as the session starts, taken here on the main thread: a child starting
        # later would see whatever the test running then has monkeypatched into os.environ
        self._env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self._env.pop("NUMBA_DISABLE_JIT", None)
        self._root = Path(tempfile.mkdtemp(prefix="amt-fresh-compile-"))
        self._lock = threading.Lock()
        self._running: subprocess.Popen | None = None
        self._closed = False
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="fresh-compile")
        self._futures: dict[str, Future] = {}
        for i, item in enumerate(items):
            m = item.get_closest_marker(MARKER)
            self._futures[item.nodeid] = self._pool.submit(self._run, i, m.kwargs["code"], m.kwargs["timeout_s"])

    def _run(self, i: int, code: str, timeout_s: float) -> subprocess.CompletedProcess:
        """Probe `i`: `code` as a file in a folder of its own, with an empty numba cache there;
        killed after `timeout_s` (s), its stderr then saying so."""
        folder = self._root / f"probe-{i}"
        folder.mkdir()
        script = folder / "probe.py"
        script.write_text(code)
        env = {**self._env, "NUMBA_CACHE_DIR": str(folder / "numba_cache")}
        with self._lock:
            if self._closed:
                raise RuntimeError("the suite ended before this probe started")
            proc = self._running = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=env, text=True,
                                                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                                    stderr=subprocess.PIPE)
        try:
            out, err = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            err += f"\nfresh_compile: killed after {timeout_s:.0f} s"
        finally:
            with self._lock:
                self._running = None
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)

    def result(self, nodeid: str) -> subprocess.CompletedProcess:
        """The finished child of test `nodeid`, waiting for it if need be."""
        if nodeid not in self._futures:
            pytest.fail(f"{nodeid} takes the fresh_compile fixture but has no @probe", pytrace=False)
        return self._futures[nodeid].result()

    def close(self) -> None:
        """Stop what has not finished (an interrupted suite) and remove the children's folders."""
        with self._lock:
            self._closed = True
            if self._running is not None:
                self._running.kill()
        self._pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(self._root, ignore_errors=True)


def completed(res: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    """`res`, having exited 0; else the test errors at its setup with the child's last output."""
    assert res.returncode == 0, f"fresh compile failed (exit {res.returncode}):\n{res.stderr[-3000:]}"
    return res
