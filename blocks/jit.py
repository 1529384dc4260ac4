"""The one numba configuration of the project.

Every jitted function in `controller/` and `plant/` is decorated with `njit` from here, so the
compile options are set once:

- ``cache=True``: compiled code is written next to the source (or to ``NUMBA_CACHE_DIR``), so a
  second process (the TCU node, the VM) loads it instead of compiling again.
- ``fastmath=False``: IEEE semantics; results must match the pure-Python run
  (``NUMBA_DISABLE_JIT=1``) and be portable to a fixed-point ECU port bit for bit in logic.
- ``nogil=True``: the HIL nodes may step a block from a thread while another thread does I/O.
- ``error_model="numpy"``: a division by zero gives inf/nan instead of raising; the blocks
  check their own inputs and return status codes, they never raise.
"""
import numba

JIT_OPTIONS = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")


def njit(fn):
    """Compile `fn` with the project's numba options (see module docstring)."""
    return numba.njit(**JIT_OPTIONS)(fn)
