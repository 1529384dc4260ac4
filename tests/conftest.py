"""Test plumbing shared by the whole suite: numba cache settings, the hypothesis profile, the
`vcan` marker and the background compiles of `fresh_compile` (tests/fresh_compile.py).

numba: every test process (and every process a test starts) compiles with
`NUMBA_CPU_NAME=generic` into one `NUMBA_CACHE_DIR` (default `.numba_cache/` in the checkout),
unless the caller set them. The VM of tests/vcan/test_vcan_vm.py emulates a CPU other than the
host's; with a generic target and the same cache folder on both sides the guest loads what the
host compiled instead of compiling ~18x slower. It is set here, at conftest import, because
numba reads these variables when it is first imported, which is after this file is loaded.

`@pytest.mark.vcan` tests need a SocketCAN `vcan0`:
- `vcan0` exists (/sys/class/net/vcan0: inside the VM, or a Linux box with vcan): they run here;
- it does not: they are skipped with "runs inside the VM (tests/vcan/test_vcan_vm.py)", and
  tests/vcan/test_vcan_vm.py boots the VM and runs them all there, failing unless all of them pass;
- inside the VM (`AMT_IN_VM=1`) they are never skipped: a missing vcan0 there is a failure.

`AMT_VM_COLLECT=PATH` (set by tests/vcan/test_vcan_vm.py for a `--collect-only` run): write the
vcan tests' node ids, their files and the union of their modules' `VM_WARM` lists (numba warm-up
targets, see docs/vcan.md) to PATH as JSON.
"""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
VCAN_CHANNEL = "vcan0"
VM_SKIP_REASON = "runs inside the VM (tests/vcan/test_vcan_vm.py)"

os.environ.setdefault("NUMBA_CPU_NAME", "generic")
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

# a suite started in the background by a shell without job control (`cmd &` in a script)
# inherits SIGINT ignored, and so would every amt-hil process the Ctrl-C tests start (Python
# leaves an ignored SIGINT ignored): they would run to the end instead of stopping. The tests
# send what a terminal's Ctrl-C sends, so the suite takes a terminal's disposition.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# property tests draw the same examples on every run and machine, so that a failure CI saw is
# the one a developer reproduces (and CI is not failed by a draw no one changed anything for);
# HYPOTHESIS_PROFILE=explore draws afresh each run; `make test-fast` draws a tenth as many
# (HYPOTHESIS_PROFILE=fast: the codec's property tests scale with it, tests/can/test_codec.py)
settings.register_profile("derandomized", derandomize=True, database=None)
settings.register_profile("fast", derandomize=True, database=None, max_examples=10)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "derandomized"))


def vcan_present(channel: str = VCAN_CHANNEL) -> bool:
    """True when the SocketCAN interface `channel` exists in this kernel/network namespace."""
    return Path("/sys/class/net", channel).exists()


def in_vm() -> bool:
    return os.environ.get("AMT_IN_VM") == "1"


def _write_collection(path: str, items) -> None:
    warm: list[str] = []
    for item in items:
        module = getattr(item, "module", None)
        for target in getattr(module, "VM_WARM", ()) if module is not None else ():
            if target not in warm:
                warm.append(target)
    files = list(dict.fromkeys(item.nodeid.split("::", 1)[0] for item in items))
    Path(path).write_text(json.dumps({"nodeids": [i.nodeid for i in items], "files": files, "warm": warm}))


def pytest_collection_modifyitems(config, items):
    vcan_items = [item for item in items if item.get_closest_marker("vcan") is not None]
    collect_path = os.environ.get("AMT_VM_COLLECT")
    if collect_path:
        _write_collection(collect_path, vcan_items)
    if vcan_present() or in_vm():
        return
    skip = pytest.mark.skip(reason=VM_SKIP_REASON)
    for item in vcan_items:
        item.add_marker(skip)


_PROBES: list = []  # the session's fresh_compile.Probes, once collection is done


def pytest_collection_finish(session):
    from tests.fresh_compile import MARKER, Probes

    marked = [item for item in session.items
              if item.get_closest_marker(MARKER) is not None and "fresh_compile" in item.fixturenames]
    if marked and not session.config.option.collectonly and not session.testsfailed:
        _PROBES.append(Probes(marked))


def pytest_sessionfinish(session):
    while _PROBES:
        _PROBES.pop().close()


@pytest.fixture
def fresh_compile(request):
    """The finished child of this test's `@fresh_compile.probe` (tests/fresh_compile.py): a
    subprocess.CompletedProcess, exit status 0 (else the test errors at its setup, showing the
    child's stderr)."""
    from tests.fresh_compile import completed

    if not _PROBES:
        pytest.fail(f"{request.node.nodeid}: no fresh compiles were started (collection errors?)", pytrace=False)
    return completed(_PROBES[0].result(request.node.nodeid))


@pytest.fixture
def vcan_channel() -> str:
    """The SocketCAN channel of the `vcan` tests ("vcan0"); use with interface="socketcan"."""
    return VCAN_CHANNEL
