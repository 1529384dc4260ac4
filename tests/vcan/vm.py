"""Run a command inside a small VM that has a real Debian kernel and a `vcan0` interface.

The development and CI machines have no CAN in their kernel. virtme-ng (`vng`) boots Debian's
`linux-image-amd64` kernel under `qemu-system-x86_64` with the host's root filesystem mounted
read-only over 9p; this module wraps it so that a test (tests/vcan/test_vcan_vm.py) or a developer
can run one command there and get its exit code and output back:

    result = run_in_vm([sys.executable, "-m", "pytest", "-m", "vcan", "tests/vcan/test_vcan_smoke.py"])

What `run_in_vm` does, in order:

1. warms the caches on the host (`warm=["module", "module:function"]`: each module is
   imported, each function called without arguments, in one host subprocess), so that jitted
   code is loaded from the numba cache inside the guest instead of being compiled there, and
   matplotlib's font cache is built once (`MPLCONFIGDIR`, default in the work folder);
2. writes a guest script into a work folder and boots the VM once with
   `vng --disable-kvm --force-9p` (KVM guests hang on these machines: software emulation only);
   inside, as root: `modprobe vcan`, `ip link add dev vcan0 type vcan`, `ip link set up vcan0`,
   the environment below, then the command, started in `cwd` (the checkout);
3. waits at most `timeout_s`, then kills the whole process group (vng, virtme-run, qemu): it
   never hangs; returns a `VmResult` (exit code, stdout, stderr, boot and total seconds).

Folders the guest may write (everything else is read-only there): the work folder, the numba
cache and whatever `rwdirs` adds. The guest gets `AMT_IN_VM=1` (so the vcan plumbing in
tests/conftest.py never recurses), `PYTHONDONTWRITEBYTECODE=1`, `PYTHONUNBUFFERED=1` (output
reaches the host as it is printed, also when the run is killed at its timeout), and the numba variables of
`numba_env()`: `NUMBA_CPU_NAME=generic` and one `NUMBA_CACHE_DIR` (default `.numba_cache/` in
the checkout) on both sides, so the host's compiled code is valid in the guest (emulated CPU).

By hand (debugging): `.venv/bin/python tests/vcan/vm.py -- ip -d link show vcan0`, or
`.venv/bin/python tests/vcan/vm.py --verbose -- .venv/bin/python -m pytest -m vcan -p no:cacheprovider tests/vcan/test_vcan_smoke.py`.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_TIMEOUT_S = 1500.0    # hard cap; the VM part measured 5-7 min idle, 13.5 min with three test suites beside it
DEFAULT_CPUS = 2
DEFAULT_MEMORY = "2G"
POLL_S = 0.5                  # how often the runner looks at the guest while it waits
NUMBA_DEFAULTS = {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(ROOT / ".numba_cache")}
GUEST_ENV_KEYS = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT",
                  "NUMBA_DEBUG_CACHE", "PYTHONHASHSEED", "HYPOTHESIS_PROFILE", "MPLCONFIGDIR", "MPLBACKEND")
VCAN_SETUP = ("modprobe vcan", "ip link add dev vcan0 type vcan", "ip link set up vcan0")
# Modules that udev would load at boot for qemu's emulated q35 board (SATA, CD-ROM, watchdogs,
# KVM, SIMD crypto, PC speaker, ...). The guest needs none of them for vcan; under software
# emulation loading them costs seconds (kvm alone ~10 s), so the kernel is told to refuse them.
SKIP_MODULES = ("kvm", "kvm_amd", "kvm_intel", "ccp", "irqbypass", "ahci", "libahci", "libata", "sr_mod",
                "cdrom", "sg", "scsi_mod", "i2c_i801", "i2c_smbus", "iTCO_wdt", "iTCO_vendor_support",
                "intel_pmc_bxt", "lpc_ich", "i6300esb", "pcspkr", "psmouse", "serio_raw", "evdev", "button",
                "aesni_intel", "ghash_clmulni_intel", "crc32_pclmul", "crc32c_intel", "crct10dif_pclmul",
                "sha1_ssse3", "sha256_ssse3", "sha512_ssse3", "crypto_simd", "cryptd")
KILL_GRACE_S = 5.0            # SIGTERM, then SIGKILL after this long
KERNEL_ENV = "AMT_VM_KERNEL"
TIMEOUT_ENV = "AMT_VM_TIMEOUT_S"
SKIP_VM_ENV = "AMT_SKIP_VM"       # =1: make test / pytest skip the VM part on purpose (reported SKIPPED)
# Each host program the VM run needs, with the Debian package that brings it. .ci/vm-host-packages
# installs the whole list (make test runs it first); missing_tools() is the check just before a
# boot, so that a machine set up some other way fails with the same one-line remedy.
HOST_PROGRAMS = {"qemu-system-x86_64": "qemu-system-x86",   # the emulator
                 "file": "file",                            # virtme-ng reads busybox's linkage and the kernel version with it
                 "modprobe": "kmod",                        # virtme-ng finds the kernel's modules with it; the guest loads vcan
                 "ip": "iproute2",                          # the guest makes vcan0
                 "candump": "can-utils"}                    # the vcan tests record the bus with it
BUSYBOX_PACKAGE = "busybox-static"
KERNEL_PACKAGE = "linux-image-amd64"
# virtme-ng looks for programs on PATH, then in these folders (a normal user's PATH lacks sbin)
SEARCH_DIRS = ("/usr/local/bin", "/usr/local/sbin", "/usr/bin", "/usr/sbin", "/bin", "/sbin")


def install_command(packages) -> str:
    """The exact shell command that installs `packages` from Debian's archive."""
    return "sudo apt-get update && sudo apt-get install -y --no-install-recommends " + " ".join(packages)


APT_HINT = ("run: " + install_command([*HOST_PROGRAMS.values(), BUSYBOX_PACKAGE, KERNEL_PACKAGE])
            + " (or: sudo .ci/vm-host-packages)")


class VmError(RuntimeError):
    """The VM cannot be run here or did not run the command (one-line reason)."""


@dataclasses.dataclass(frozen=True)
class VmResult:
    returncode: int          # the guest command's exit code (124 on timeout, 255 if it never ran)
    stdout: str
    stderr: str
    boot_s: float | None     # host seconds from starting vng to vcan0 being up in the guest
    total_s: float           # host seconds from starting vng to the VM being gone
    timed_out: bool
    workdir: Path            # guest script, vng's stdout/stderr, the guest's exit code

    @property
    def ran(self) -> bool:
        """True when the guest command ran to its end and reported its exit code."""
        return (self.workdir / "exit_code").exists()


def numba_env(environ: dict[str, str] | None = None) -> dict[str, str]:
    """`environ` (default os.environ) with NUMBA_CPU_NAME and NUMBA_CACHE_DIR set if missing."""
    env = dict(os.environ if environ is None else environ)
    for key, value in NUMBA_DEFAULTS.items():
        env.setdefault(key, value)
    return env


def _version_key(version: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"[.+~-]", version))


def _has_vcan_module(modules_dir: Path) -> bool:
    try:
        return "/vcan.ko" in (modules_dir / "modules.dep").read_text()
    except OSError:
        return False


def find_kernel(boot: Path = Path("/boot"), modules: Path = Path("/lib/modules")) -> Path:
    """Newest `boot/vmlinuz-VERSION` whose `modules/VERSION` has the vcan module ($AMT_VM_KERNEL wins)."""
    forced = os.environ.get(KERNEL_ENV)
    if forced:
        path = Path(forced)
        if not path.is_file():
            raise VmError(f"${KERNEL_ENV}={forced}: no such kernel image")
        return path
    found = []
    for image in boot.glob("vmlinuz-*"):
        version = image.name.removeprefix("vmlinuz-")
        if image.is_file() and _has_vcan_module(modules / version):
            found.append((_version_key(version), image))
    if not found:
        raise VmError(f"no kernel with the vcan module in {boot} ({APT_HINT})")
    return max(found)[1]


def find_vng() -> Path:
    """The `vng` of this venv (virtme-ng is a test dependency), else the one on PATH."""
    local = Path(sys.executable).parent / "vng"
    if local.is_file():
        return local
    which = shutil.which("vng")
    if which is None:
        raise VmError("vng not found (pip install -e '.[test]' installs virtme-ng)")
    return Path(which)


class Missing(NamedTuple):
    what: str                # what is not there, for the message
    package: str | None      # the Debian package that brings it (None: not from Debian)

    def __str__(self) -> str:
        return self.what


def _find_program(name: str) -> str | None:
    return shutil.which(name, path=os.pathsep.join([os.environ.get("PATH", os.defpath), *SEARCH_DIRS]))


def find_static_busybox() -> str | None:
    """The busybox virtme-ng would put into its initramfs, if it is statically linked, else None.

    The same lookup and test as virtme-ng's (mkinitramfs.find_busybox, is_statically_linked):
    it takes the first of busybox-static, busybox.static, busybox and refuses to boot when that
    one is dynamically linked, which a plain `busybox` package (or none) gives.
    """
    path = next(filter(None, (_find_program(n) for n in ("busybox-static", "busybox.static", "busybox"))), None)
    file_cmd = _find_program("file")
    if path is None or file_cmd is None:
        return None
    try:
        out = subprocess.run([file_cmd, "-L", path], stdin=subprocess.DEVNULL, capture_output=True,
                             text=True, timeout=60, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    return path if ("statically linked" in out or "static-pie linked" in out) else None


def missing_tools() -> list[Missing]:
    """What the VM needs on the host and is not there (empty list: ready to boot)."""
    missing = [Missing(prog, pkg) for prog, pkg in HOST_PROGRAMS.items() if _find_program(prog) is None]
    if find_static_busybox() is None:
        missing.append(Missing("a statically linked busybox", BUSYBOX_PACKAGE))
    try:
        find_kernel()
    except VmError:
        missing.append(Missing("a /boot/vmlinuz-* with the vcan module", KERNEL_PACKAGE))
    try:
        find_vng()
    except VmError:
        missing.append(Missing("vng", None))
    return missing


def missing_reason(missing) -> str:
    """One line: what is missing and the exact command(s) that install it."""
    packages = list(dict.fromkeys(m.package for m in missing if m.package))
    fixes = [f"run: {install_command(packages)}"] if packages else []
    if any(m.package is None for m in missing):
        fixes.append(f"{Path(sys.executable).parent / 'pip'} install -e '.[test]' (virtme-ng)")
    return (f"cannot boot the vcan VM, missing: {', '.join(map(str, missing))}: {'; and: '.join(fixes)} "
            f"(or skip the VM part on purpose: make test {SKIP_VM_ENV}=1)")


def warm_numba_cache(targets, env: dict[str, str] | None = None, timeout_s: float = 600.0) -> float:
    """Import each "module" / call each "module:function" in one host process; return its seconds.

    Run with the same numba variables as the guest (`numba_env`), so that the functions it
    compiles are written to the shared cache that the guest loads. The same process imports
    matplotlib's font manager, which builds its font cache in `$MPLCONFIGDIR` (the guest would
    otherwise rebuild it in every process that plots: ~20 s each under emulation).
    """
    targets = list(targets)
    for target in targets:
        if not re.fullmatch(r"[A-Za-z_][\w.]*(:[A-Za-z_]\w*)?", target):
            raise VmError(f"warm target {target!r}: expected 'package.module' or 'package.module:function'")
    code = ("import importlib, sys\n"
            "try:\n"
            "    import matplotlib.font_manager  # builds the font cache in $MPLCONFIGDIR\n"
            "except ImportError:\n"
            "    pass\n"
            "for t in sys.argv[1:]:\n"
            "    mod, _, fn = t.partition(':')\n"
            "    m = importlib.import_module(mod)\n"
            "    if fn:\n"
            "        getattr(m, fn)()\n")
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-c", code, *targets], cwd=ROOT, env=numba_env(env),
                              stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s,
                              check=False)
    except subprocess.TimeoutExpired:
        raise VmError(f"warming the numba cache ({', '.join(targets)}) took more than {timeout_s:.0f} s") from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise VmError(f"warming the numba cache failed ({', '.join(targets)}): {last}")
    return time.monotonic() - t0


def _check_dir(path: Path, what: str) -> Path:
    path = Path(path).resolve()
    if re.search(r"[\s=,]", str(path)):
        raise VmError(f"{what} {path}: virtme-ng cannot share a path with spaces, '=' or ','")
    path.mkdir(parents=True, exist_ok=True)
    return path


def guest_script(command, workdir: Path, cwd: Path, env: dict[str, str]) -> str:
    """The shell script the guest runs: vcan0 up, mark ready, environment, command, exit code."""
    if isinstance(command, str):
        cmd = command
    else:
        if not command:
            raise VmError("run_in_vm: empty command")
        cmd = shlex.join(str(c) for c in command)
    q = shlex.quote
    lines = ["set -eu"]
    lines += [f"{step} || {{ echo {q('vm: ' + step + ' failed')} >&2; exit 99; }}" for step in VCAN_SETUP]
    lines.append(f"cut -d' ' -f1 /proc/uptime > {q(str(workdir / 'ready'))}")
    exports = {k: env[k] for k in GUEST_ENV_KEYS if k in env}
    exports.update(AMT_IN_VM="1", PYTHONDONTWRITEBYTECODE="1", PYTHONUNBUFFERED="1")
    lines += [f"export {k}={q(v)}" for k, v in exports.items()]
    lines += [f"cd {q(str(cwd))}", "set +e", cmd, "rc=$?",
              f"echo $rc > {q(str(workdir / 'exit_code'))}", "exit $rc"]
    return "\n".join(lines) + "\n"


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except (ProcessLookupError, PermissionError):
        return False


def _kill_group(proc: subprocess.Popen) -> None:
    """End vng's whole process group (vng, virtme-run, qemu): SIGTERM, then SIGKILL; wait for it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if not _group_alive(proc.pid):
            break
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            break
        deadline = time.monotonic() + KILL_GRACE_S
        while time.monotonic() < deadline:
            if proc.poll() is None:
                try:
                    proc.wait(timeout=0.1)
                except subprocess.TimeoutExpired:
                    pass
            elif not _group_alive(proc.pid):
                break
            else:
                time.sleep(0.1)   # orphans of the group being reaped by init
    if proc.poll() is None:
        proc.wait()


def run_in_vm(command, *, workdir: Path | None = None, rwdirs=(), warm=(), cwd: Path = ROOT,
              timeout_s: float | None = None, cpus: int = DEFAULT_CPUS, memory: str = DEFAULT_MEMORY,
              env: dict[str, str] | None = None, verbose: bool = False) -> VmResult:
    """Boot the VM once with vcan0 up, run `command` (argv list or shell string) inside, return.

    `workdir` (default: a new temporary folder) holds the guest script and logs and is writable
    in the guest, as are the numba cache and `rwdirs`. `timeout_s` (default $AMT_VM_TIMEOUT_S or
    1500) bounds the whole boot + run; on expiry the VM's process group is killed.
    """
    if timeout_s is None:
        raw = os.environ.get(TIMEOUT_ENV, str(DEFAULT_TIMEOUT_S))
        try:
            timeout_s = float(raw)
        except ValueError:
            raise VmError(f"${TIMEOUT_ENV}={raw!r}: not a number of seconds") from None
    if not timeout_s > 0:
        raise VmError(f"timeout_s={timeout_s}: must be > 0")
    missing = missing_tools()
    if missing:
        raise VmError(missing_reason(missing))
    vng, kernel = find_vng(), find_kernel()
    env = numba_env(env)
    workdir = _check_dir(Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="amt-vm-")), "workdir")
    env.setdefault("MPLCONFIGDIR", str(workdir / "mplconfig"))   # guest's $HOME is not the host's
    for stale in ("ready", "exit_code"):
        (workdir / stale).unlink(missing_ok=True)
    shared = [workdir, _check_dir(Path(env["NUMBA_CACHE_DIR"]), "NUMBA_CACHE_DIR"),
              _check_dir(Path(env["MPLCONFIGDIR"]), "MPLCONFIGDIR")]
    shared += [_check_dir(Path(d), "rwdir") for d in rwdirs]
    cwd = Path(cwd).resolve()
    script = workdir / "guest.sh"
    script.write_text(guest_script(command, workdir, cwd, env))

    warm_s = warm_numba_cache(warm, env)
    argv = [str(vng), "--disable-kvm", "--force-9p", "--cpus", str(cpus), "--memory", memory,
            "--run", str(kernel), "--user", "root", "--cwd", str(cwd),
            "--append", "module_blacklist=" + ",".join(SKIP_MODULES)]
    for d in dict.fromkeys(shared):
        argv += ["--rwdir", str(d)]
    if verbose:
        argv.append("--verbose")
    argv += ["--exec", f"/bin/sh {shlex.quote(str(script))}"]
    host_env = dict(env, PATH=f"{vng.parent}{os.pathsep}{env.get('PATH', os.defpath)}")
    (workdir / "vng.argv").write_text(shlex.join(argv) + "\n")

    out_path, err_path = workdir / "vm.stdout", workdir / "vm.stderr"
    timed_out, boot_s = False, None
    t0 = time.monotonic()
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(argv, cwd=cwd, env=host_env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=err, start_new_session=True)
        try:
            while True:
                try:
                    rc = proc.wait(timeout=POLL_S)
                    break
                except subprocess.TimeoutExpired:
                    now = time.monotonic()
                    if boot_s is None and (workdir / "ready").exists():
                        boot_s = now - t0
                    if now - t0 > timeout_s:
                        timed_out = True
                        rc = None
                        break
        finally:
            _kill_group(proc)          # on timeout, on an exception, or helpers left behind by vng
    total_s = time.monotonic() - t0
    if boot_s is None and (workdir / "ready").exists():
        boot_s = total_s
    stdout = out_path.read_text(errors="replace")
    stderr = err_path.read_text(errors="replace")
    exit_file = workdir / "exit_code"
    if timed_out:
        returncode = 124
        stderr += f"\nvm: killed after {timeout_s:.0f} s (timeout)\n"
    elif exit_file.exists():
        returncode = int(exit_file.read_text().strip() or 255)
    else:
        returncode = rc if rc not in (0, None) else 255
        if returncode == 99 or boot_s is None:
            stderr += "\nvm: the guest did not get vcan0 up (see the messages above)\n"
        else:
            stderr += "\nvm: the guest command did not report its exit code\n"
    stderr += f"vm: warmed the host caches in {warm_s:.1f} s\n"
    return VmResult(returncode, stdout, stderr, boot_s, total_s, timed_out, workdir)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Run a command in the vcan VM (virtme-ng, Debian kernel).")
    ap.add_argument("--timeout", type=float, default=None, help=f"seconds (default ${TIMEOUT_ENV} or {DEFAULT_TIMEOUT_S:.0f})")
    ap.add_argument("--warm", action="append", default=[], metavar="MOD[:FN]", help="import/call on the host first")
    ap.add_argument("--rwdir", action="append", default=[], help="extra folder the guest may write")
    ap.add_argument("--workdir", type=Path, default=None, help="keep the guest script and logs here")
    ap.add_argument("--verbose", action="store_true", help="show the guest kernel's boot messages")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARGS...] (default: ip -d link show vcan0)")
    args = ap.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    try:
        res = run_in_vm(command or ["ip", "-d", "link", "show", "vcan0"], workdir=args.workdir,
                        rwdirs=args.rwdir, warm=args.warm, timeout_s=args.timeout, verbose=args.verbose)
    except VmError as exc:
        print(f"vm: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(res.stdout)
    sys.stderr.write(res.stderr)
    boot = f"{res.boot_s:.1f} s" if res.boot_s is not None else "not up"
    print(f"vm: exit {res.returncode}, boot {boot}, total {res.total_s:.1f} s, logs in {res.workdir}", file=sys.stderr)
    return res.returncode


if __name__ == "__main__":
    sys.exit(main())
