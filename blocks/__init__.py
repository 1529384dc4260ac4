"""Infrastructure shared by the embedded-style blocks of `controller/` and `plant/`.

`blocks.jit` is the one numba configuration; `blocks.params` turns a parameter table (value,
unit, range, description) into a validated numpy record that jitted code reads by field name.
"""
