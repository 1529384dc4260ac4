"""The one numba configuration of the project.

Every jitted function in `controller/`, `plant/` and `hil/` is decorated with `njit` from here
(or `njit_inline`: the same, inlined into its one caller), so the compile options are set once:

- ``cache=True``: compiled code is written next to the source (or to ``NUMBA_CACHE_DIR``), so a
  second process (the TCU node, the VM) loads it instead of compiling again.
- ``fastmath=False``: IEEE semantics; results must match the pure-Python run
  (``NUMBA_DISABLE_JIT=1``) and be portable to a fixed-point ECU port bit for bit in logic.
- ``nogil=True``: the HIL nodes may step a block from a thread while another thread does I/O.
- ``error_model="numpy"``: a division by zero gives inf/nan instead of raising; the blocks
  check their own inputs and return status codes, they never raise.

Record names in symbols: by their layout, not by a process's counter (`_mangle_records_by_layout`).

Stale cache guard: numba keys a cached function on its own source file only, so a cached caller
(the closed loop in hil/cosim.py) would keep running an old `plant_step` inlined into it after
plant/ changed. On import, this module hashes every source file that holds jitted code (in subpackages too);
when the hash differs from the one stored with the cache, the project's cache files are removed
first, so that nothing compiled from older sources is ever loaded.
"""
import hashlib
import os
from pathlib import Path

import numba

JIT_OPTIONS = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")

_ROOT = Path(__file__).resolve().parents[1]
_JIT_PACKAGES = ("blocks", "controller", "plant", "hil")
_STAMP = "amt-hil-sources.sha256"


def _mangle_records_by_layout() -> None:
    """numba names a record type in symbol names by its type code, a counter of the process that
    made the type (`types.Record.mangling_args`). Code cached by two processes can thus give
    one symbol to functions compiled for two different records, and a process that loads both
    libraries links the second caller to the first definition: code for another layout, a
    segfault (the float32 and the fixed-point TCU nodes in one process, each compiled and
    cached by a process of its own). Named by a digest of the record's description instead
    (fields, types, offsets, titles, size), one name is one layout in every process."""
    def mangling_args(self):
        digest = int.from_bytes(hashlib.sha1(self.name.encode()).digest()[:7], "big")
        return self.__class__.__name__, (digest,)

    numba.core.types.Record.mangling_args = property(mangling_args)


_mangle_records_by_layout()


def njit(fn):
    """Compile `fn` with the project's numba options (see module docstring)."""
    return numba.njit(**JIT_OPTIONS)(fn)


def njit_inline(fn):
    """`njit`, and inlined by numba into the jitted code that calls it (``inline="always"``).

    For the stages a step calls once a tick: LLVM does not inline them (too large), and a call
    costs a spill of the records' pointers and a reload of every field the caller reads after
    it; inlined, the TCU step's three stages save about 4 of its 36 ns. The function stays
    callable on its own (from Python and tests); each caller compiles its own copy, so this is
    for functions with one caller."""
    return numba.njit(inline="always", **JIT_OPTIONS)(fn)


# every file of these packages counts, jitted or not: compiled code freezes the module constants
# it reads (controller.params.N_INV_TAB in controller.clutch_model), and numba keys a cache
# on the reading function's file only
_CONSTANT_PACKAGES = ("blocks", "controller", "plant")


def _jitted_sources() -> list[Path]:
    """Every source file under the jitted packages (subpackages included) that holds jitted code
    (`@njit`, or an `@overload` that jitted code inlines), and every file of the packages whose
    module constants jitted code reads."""
    files = []
    for pkg in _JIT_PACKAGES:
        for f in sorted((_ROOT / pkg).rglob("*.py")):
            text = f.read_bytes()
            if pkg in _CONSTANT_PACKAGES or b"@njit" in text or b"@overload" in text:
                files.append(f)
    return files


def _sources_hash(files) -> str:
    """Hash of the files with jitted code (an edit elsewhere keeps the cache)."""
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(_ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _cache_dirs(files):
    """(stamp folder, folders where numba keeps this project's cache files, and only this project's)."""
    src = sorted({f.parent for f in files} | {_ROOT / "blocks"})
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        # numba's layout under NUMBA_CACHE_DIR: <folder name>_<sha1 of the source folder path>,
        # one per source folder (numba.core.caching._UserProvidedCacheLocator)
        return Path(env), [Path(env) / f"{d.name}_{hashlib.sha1(str(d).encode()).hexdigest()}" for d in src]
    return _ROOT / "blocks" / "__pycache__", [d / "__pycache__" for d in src]


def _drop_stale_cache() -> None:
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return
    try:
        files = _jitted_sources()
        digest = _sources_hash(files)
        stamp_dir, dirs = _cache_dirs(files)
        stamp = stamp_dir / _STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return
        for d in dirs:
            if d.is_dir():
                for f in list(d.glob("*.nbi")) + list(d.glob("*.nbc")):
                    f.unlink(missing_ok=True)
        stamp_dir.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}")
        tmp.write_text(digest + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass  # a read-only tree without a writable cache: numba compiles in memory anyway


_drop_stale_cache()
