"""The number-format tooling: what sizes and checks the TCU's float32 and fixed-point formats
(controller.qtype, controller.fixedrecords, controller.qformats) against the float64 reference
(docs/number-formats.md). Nothing in a float run imports it.

    ranges            the float64 TCU's signal ranges over a sample, and controller/qformats.py
                      generated from them (`python -m hil.formats.ranges --write`)
    qcheck            the closed loop with the float states rounded to their Q formats
    backtoback        one run of a TCU variant against the float64 reference, on the bounds
    backtoback_sweeps `amt-hil backtoback REF VAR`: two sweeps compared row by row and as
                      populations

Imports from every layer below `hil.cli` (it runs campaigns; docs/architecture.md).
"""
