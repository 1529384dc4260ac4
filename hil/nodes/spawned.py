"""The entry points of the node processes `hil.nodes.runner` spawns: the first module such a
process imports (multiprocessing unpickles the process's target before its arguments), so the
only place that can keep something out of it.

What it keeps out: asammdf. python-can imports it, and pandas with it, for its MF4 reader and
writer whenever it is installed (the `mdf` extra); a node never writes MDF (the supervisor's
recorder writes the trace), and the import is half a node's start-up: 0.5 of 1.0 s here,
tens of seconds in the emulated VM. The supervisor and every other process keep it.
"""
import sys

# multiprocessing's spawn start method runs a child as `python -c ... --multiprocessing-fork`;
# sys.orig_argv keeps that command line (sys.argv becomes the parent's)
if "--multiprocessing-fork" in sys.orig_argv:
    sys.modules.setdefault("asammdf", None)  # `import asammdf` raises ImportError: python-can goes without


def run(main, *args):
    """`main(*args)`: a node process's body (hil.nodes.runner's `_tcu_main`, `_plant_main`,
    passed in as the first argument: unpickled after this module, and not imported by it)."""
    main(*args)
