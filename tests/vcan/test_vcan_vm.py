"""Run every `@pytest.mark.vcan` test inside a VM with a real Debian kernel and vcan0.

The host has no CAN in its kernel, so tests/conftest.py skips the vcan tests here; this file
boots the VM once (tests/vcan/vm.py), runs them all inside, and fails unless every one of them ran
and passed: the vcan tests are never silently skipped. When the VM's host tools are missing it
fails too (CI or not), in one line with the command that installs them (`make test` runs
.ci/vm-host-packages first, so this means a machine that was set up some other way). It is
skipped only where vcan0 exists natively (in the VM itself, or on a Linux box with vcan: the vcan
tests ran natively), or when asked for with AMT_SKIP_VM=1 (`make test AMT_SKIP_VM=1`), and then
pytest's summary says so.

The other tests here check the runner's parts on the host without booting anything.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.vcan import vm

ROOT = Path(__file__).resolve().parents[2]
VCAN_NATIVE = Path("/sys/class/net/vcan0").exists() or os.environ.get("AMT_IN_VM") == "1"
COUNT_WORDS = {"error": "errors", "warning": "warnings"}
COLLECT_TIMEOUT_S = 300.0
# pytest options inside the VM: the checkout is read-only there (no cache plugin), and the
# hypothesis and benchmark plugins are not loaded: importing hypothesis alone costs ~1 s on the
# host and a minute or more under emulation, and no vcan test needs their pytest integration
# (@given still works without it; the `benchmark` fixture does not exist inside).
INNER_PYTEST_ARGS = ("-p", "no:cacheprovider", "-p", "no:hypothesispytest", "-p", "no:benchmark",
                     "--color=no", "-q", "-rfEs", "--durations=15")


def parse_pytest_summary(text: str) -> dict[str, int] | None:
    """Counts from pytest's closing line ("3 passed, 1 skipped in 2.1s"); {} for "no tests ran";
    None when the text has no closing line at all (pytest did not finish)."""
    for line in reversed(text.splitlines()):
        line = line.strip().strip("=").strip()
        if re.fullmatch(r"no tests ran in [\d.]+s( \([\d:]+\))?", line):
            return {}
        m = re.fullmatch(r"((?:\d+ [a-z]+)(?:, \d+ [a-z]+)*) in [\d.]+s( \([\d:]+\))?", line)
        if m:
            return {COUNT_WORDS.get(word, word): int(n) for n, word in re.findall(r"(\d+) ([a-z]+)", m.group(1))}
    return None


def slowest(text: str) -> list[str]:
    """The guest's `--durations` lines ("12.34s call tests/...")."""
    return [line.strip() for line in text.splitlines() if re.match(r"\s*\d+\.\d+s (call|setup|teardown) ", line)]


def collect_vcan_tests(paths=("tests",)) -> dict:
    """Collect (not run) the suite on the host; return the vcan tests' ids, files and VM_WARM."""
    out = Path(vm.tempfile.mkdtemp(prefix="amt-vcan-collect-")) / "vcan.json"
    env = dict(os.environ, AMT_VM_COLLECT=str(out))
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *paths],
                          cwd=ROOT, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=COLLECT_TIMEOUT_S, check=False)
    if not out.exists():
        last = (proc.stdout.strip().splitlines() or ["no output"])[-1]
        raise AssertionError(f"collecting the vcan tests failed (exit {proc.returncode}): {last}")
    found = json.loads(out.read_text())
    found["collect_returncode"] = proc.returncode
    return found


def _tail(text: str, n: int = 60) -> str:
    return "\n".join(text.splitlines()[-n:])


def require_vm() -> None:
    """Skip on the explicit opt-out only; fail, in one line, when the VM cannot be booted here."""
    opt_out = os.environ.get(vm.SKIP_VM_ENV, "")
    if opt_out == "1":
        pytest.skip(f"{vm.SKIP_VM_ENV}=1: the VM part was skipped on purpose, so the vcan tests did NOT run")
    if opt_out not in ("", "0"):
        pytest.fail(f"{vm.SKIP_VM_ENV}={opt_out!r}: set it to 1 to skip the VM part, or unset it", pytrace=False)
    missing = vm.missing_tools()
    if missing:
        pytest.fail(vm.missing_reason(missing), pytrace=False)


# ---- the VM run -------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.skipif(VCAN_NATIVE, reason="vcan0 exists here: the vcan tests ran natively")
def test_every_vcan_test_passes_inside_the_vm(tmp_path, capsys):
    require_vm()
    found = collect_vcan_tests()
    assert "tests/vcan/test_vcan_smoke.py" in found["files"], f"vcan tests found: {found['files']}"
    n_vcan = len(found["nodeids"])
    workdir = tmp_path / "vm"
    command = [sys.executable, "-m", "pytest", "-m", "vcan", *INNER_PYTEST_ARGS,
               f"--basetemp={workdir / 'basetemp'}", *found["files"]]
    res = vm.run_in_vm(command, workdir=workdir, warm=found["warm"])
    boot = f"{res.boot_s:.1f} s" if res.boot_s is not None else "never"
    report = (f"VM: exit {res.returncode}, boot {boot}, total {res.total_s:.1f} s, {n_vcan} vcan tests collected "
              f"on the host; logs in {res.workdir}\n--- guest stdout ---\n{_tail(res.stdout)}\n"
              f"--- guest stderr ---\n{_tail(res.stderr, 20)}")
    counts = parse_pytest_summary(res.stdout)
    with capsys.disabled():        # one line in the CI log, pass or fail
        print(f"\n[vcan VM] boot {boot}, total {res.total_s:.0f} s, exit {res.returncode}, inside: {counts}, "
              f"vcan tests collected on the host: {n_vcan}")
        for line in slowest(res.stdout):  # where the VM's minutes go, in every CI log
            print(f"[vcan VM] {line}")
    print(report)
    assert not res.timed_out, report
    assert res.ran, report
    assert counts is not None, f"no pytest summary from the guest\n{report}"
    assert counts.get("failed", 0) == 0 and counts.get("errors", 0) == 0, report
    assert counts.get("passed", 0) >= n_vcan, f"only {counts.get('passed', 0)} of {n_vcan} vcan tests passed\n{report}"
    assert res.returncode == 0, report


@pytest.mark.slow
@pytest.mark.skipif(VCAN_NATIVE, reason="vcan0 exists here: the vcan tests ran natively, no VM is needed")
def test_runner_kills_the_vm_at_its_timeout(tmp_path):
    require_vm()
    t0 = time.monotonic()
    res = vm.run_in_vm(["sleep", "600"], workdir=tmp_path, timeout_s=20)
    elapsed = time.monotonic() - t0
    assert res.timed_out and res.returncode == 124 and not res.ran
    assert elapsed < 20 + 2 * vm.KILL_GRACE_S + 5
    # vng's and qemu's command lines both name the work folder (--exec script, --rwdir/fsdev path)
    left = subprocess.run(["pgrep", "-a", "-f", "--", str(tmp_path)], capture_output=True, text=True, check=False)
    assert left.stdout.strip() == "", f"VM processes left running: {left.stdout}"


# ---- the runner's parts, on the host ------------------------------------------------------------

def test_the_guest_s_slowest_tests_are_picked_from_its_output():
    text = "x\n===== slowest 10 durations =====\n185.20s call     tests/vcan/test_vcan_hil.py::test_rt\n" \
           "12.01s setup    tests/vcan/test_vcan_hil.py::test_a\n(3 durations < 0.005s hidden)\n2 passed in 200.1s\n"
    assert slowest(text) == ["185.20s call     tests/vcan/test_vcan_hil.py::test_rt",
                             "12.01s setup    tests/vcan/test_vcan_hil.py::test_a"]


@pytest.mark.parametrize("text, counts", [
    ("===== 5 passed, 1 warning in 3.21s =====", {"passed": 5, "warnings": 1}),
    ("1 failed, 4 passed, 2 errors in 10.00s", {"failed": 1, "passed": 4, "errors": 2}),
    ("... \n3 passed, 2 deselected in 187.11s (0:03:07)\n", {"passed": 3, "deselected": 2}),
    ("1 error in 0.50s", {"errors": 1}),
    ("no tests ran in 0.01s", {}),
    ("collected 3 items\ntests/x.py ..", None),
])
def test_pytest_summary_line_is_parsed_into_counts(text, counts):
    assert parse_pytest_summary(text) == counts


def _fake_kernel(boot: Path, modules: Path, version: str, vcan: bool) -> Path:
    image = boot / f"vmlinuz-{version}"
    image.write_bytes(b"\0")
    (modules / version).mkdir(parents=True)
    dep = "kernel/drivers/net/can/vcan.ko.xz: kernel/drivers/net/can/dev/can-dev.ko.xz\n" if vcan else "kernel/fs/x.ko:\n"
    (modules / version / "modules.dep").write_text(dep)
    return image


def test_find_kernel_takes_the_newest_image_that_has_the_vcan_module(tmp_path, monkeypatch):
    monkeypatch.delenv(vm.KERNEL_ENV, raising=False)
    boot, modules = tmp_path / "boot", tmp_path / "modules"
    boot.mkdir()
    _fake_kernel(boot, modules, "6.1.0-9-amd64", vcan=True)
    newest_with_vcan = _fake_kernel(boot, modules, "6.1.0-10-amd64", vcan=True)
    _fake_kernel(boot, modules, "6.1.0-11-amd64", vcan=False)
    (boot / "vmlinuz-6.9.0-orphan").write_bytes(b"\0")       # no modules folder at all
    assert vm.find_kernel(boot, modules) == newest_with_vcan


def test_find_kernel_without_a_usable_image_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.delenv(vm.KERNEL_ENV, raising=False)
    with pytest.raises(vm.VmError, match="no kernel with the vcan module.*linux-image-amd64"):
        vm.find_kernel(tmp_path, tmp_path)
    monkeypatch.setenv(vm.KERNEL_ENV, str(tmp_path / "nope"))
    with pytest.raises(vm.VmError, match="AMT_VM_KERNEL=.*no such kernel image"):
        vm.find_kernel(tmp_path, tmp_path)


def _run_guest_script(tmp_path, command, ip_ok=True):
    """Run the guest script on the host with stand-ins for modprobe and ip that log their args."""
    fake = tmp_path / "bin"
    fake.mkdir()
    log = tmp_path / "calls"
    for tool, rc in (("modprobe", 0), ("ip", 0 if ip_ok else 2)):
        (fake / tool).write_text(f"#!/bin/sh\necho {tool} \"$@\" >> {log}\nexit {rc}\n")
        (fake / tool).chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    env = {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    script = work / "guest.sh"
    script.write_text(vm.guest_script(command, work, tmp_path, env))
    proc = subprocess.run(["/bin/sh", str(script)], env={"PATH": f"{fake}:/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=30, check=False)
    calls = log.read_text().splitlines() if log.exists() else []
    return proc, calls, work


def test_guest_script_sets_up_vcan0_then_runs_the_command_with_the_shared_numba_env(tmp_path):
    command = ["sh", "-c", 'echo "$AMT_IN_VM $NUMBA_CPU_NAME $NUMBA_CACHE_DIR $PWD"; exit 3']
    proc, calls, work = _run_guest_script(tmp_path, command)
    assert calls == ["modprobe vcan", "ip link add dev vcan0 type vcan", "ip link set up vcan0"]
    assert proc.stdout.split() == ["1", "generic", str(tmp_path / "cache"), str(tmp_path)]
    assert proc.returncode == 3
    assert (work / "exit_code").read_text().strip() == "3"
    assert float((work / "ready").read_text()) > 0          # guest uptime when vcan0 was up


def test_guest_script_stops_before_the_command_when_vcan0_cannot_be_made(tmp_path):
    proc, _, work = _run_guest_script(tmp_path, ["touch", str(tmp_path / "ran")], ip_ok=False)
    assert proc.returncode == 99
    assert "vm: ip link add dev vcan0 type vcan failed" in proc.stderr
    assert not (tmp_path / "ran").exists() and not (work / "exit_code").exists()


def test_warm_numba_cache_imports_and_calls_targets_and_reports_failures(tmp_path):
    assert vm.warm_numba_cache(["json", "json:JSONEncoder"]) > 0
    with pytest.raises(vm.VmError, match="expected 'package.module' or 'package.module:function'"):
        vm.warm_numba_cache(["json; rm -rf /"])
    with pytest.raises(vm.VmError, match="warming the numba cache failed .*ModuleNotFoundError"):
        vm.warm_numba_cache(["amt_no_such_module_xyz"])
    with pytest.raises(vm.VmError, match="AttributeError"):
        vm.warm_numba_cache(["json:amt_no_such_function"])


def test_numba_env_keeps_callers_values_and_fills_the_defaults():
    env = vm.numba_env({"NUMBA_CACHE_DIR": "/elsewhere", "PATH": "/bin"})
    assert env == {"NUMBA_CACHE_DIR": "/elsewhere", "NUMBA_CPU_NAME": "generic", "PATH": "/bin"}
    assert vm.numba_env({})["NUMBA_CACHE_DIR"] == str(ROOT / ".numba_cache")


def test_run_in_vm_rejects_bad_arguments_with_one_line_reasons(tmp_path, monkeypatch):
    with pytest.raises(vm.VmError, match="timeout_s=0: must be > 0"):
        vm.run_in_vm(["true"], timeout_s=0)
    with monkeypatch.context() as m:
        m.setenv(vm.TIMEOUT_ENV, "ten")
        with pytest.raises(vm.VmError, match="AMT_VM_TIMEOUT_S='ten': not a number of seconds"):
            vm.run_in_vm(["true"])
    with pytest.raises(vm.VmError, match="cannot share a path with spaces"):
        vm._check_dir(tmp_path / "a b", "rwdir")
    with pytest.raises(vm.VmError, match="empty command"):
        vm.guest_script([], tmp_path, tmp_path, {})


def _path_with(tmp_path, **programs) -> str:
    """A PATH of one folder holding `programs` (name -> target to symlink), and nothing else."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, target in programs.items():
        (bin_dir / name).symlink_to(target)
    return str(bin_dir)


def test_missing_tools_names_each_program_with_its_package_and_one_install_line(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", _path_with(tmp_path))
    monkeypatch.setattr(vm, "SEARCH_DIRS", ())
    monkeypatch.setenv(vm.KERNEL_ENV, str(tmp_path / "no-such-vmlinuz"))
    missing = vm.missing_tools()
    assert {m.what for m in missing} >= {"qemu-system-x86_64", "file", "modprobe", "ip", "candump",
                                         "a statically linked busybox", "a /boot/vmlinuz-* with the vcan module"}
    reason = vm.missing_reason(missing)
    assert "\n" not in reason
    assert ("run: sudo apt-get update && sudo apt-get install -y --no-install-recommends qemu-system-x86 file kmod "
            "iproute2 can-utils busybox-static linux-image-amd64") in reason
    assert reason.endswith("(or skip the VM part on purpose: make test AMT_SKIP_VM=1)")


def test_a_dynamically_linked_busybox_counts_as_missing_busybox_static(tmp_path, monkeypatch):
    # The partial install of the issue: qemu there, Debian's plain `busybox` (dynamic) instead of
    # busybox-static; virtme-run refuses it after the VM test started. /bin/sh stands in for it.
    file_cmd = shutil.which("file")
    if file_cmd is None:                      # then busybox cannot be checked at all: also missing
        assert vm.find_static_busybox() is None
        return
    monkeypatch.setenv("PATH", _path_with(tmp_path, busybox=os.path.realpath("/bin/sh"), file=file_cmd))
    monkeypatch.setattr(vm, "SEARCH_DIRS", ())
    assert vm.find_static_busybox() is None
    missing = vm.missing_tools()
    assert vm.Missing("a statically linked busybox", "busybox-static") in missing
    assert "busybox-static" in vm.missing_reason(missing).split("--no-install-recommends ", 1)[1]


def test_require_vm_fails_in_one_line_when_tools_are_missing_and_skips_only_on_the_opt_out(monkeypatch):
    monkeypatch.setattr(vm, "missing_tools", lambda: [vm.Missing("qemu-system-x86_64", "qemu-system-x86")])
    for ci in ("true", None):                 # the same with or without CI
        if ci is None:
            monkeypatch.delenv("CI", raising=False)
        else:
            monkeypatch.setenv("CI", ci)
        monkeypatch.delenv(vm.SKIP_VM_ENV, raising=False)
        with pytest.raises(pytest.fail.Exception) as failed:
            require_vm()
        assert str(failed.value) == ("cannot boot the vcan VM, missing: qemu-system-x86_64: run: sudo apt-get update && "
                                     "sudo apt-get install -y --no-install-recommends qemu-system-x86 "
                                     "(or skip the VM part on purpose: make test AMT_SKIP_VM=1)")
    monkeypatch.setenv(vm.SKIP_VM_ENV, "1")
    with pytest.raises(pytest.skip.Exception, match="AMT_SKIP_VM=1: the VM part was skipped on purpose"):
        require_vm()
    monkeypatch.setenv(vm.SKIP_VM_ENV, "yes")
    with pytest.raises(pytest.fail.Exception, match="AMT_SKIP_VM='yes': set it to 1 to skip the VM part, or unset it"):
        require_vm()
