"""Runs: what one run produces and how it is judged: metrics, plots, the run folder, MDF4,
the fault report, provenance, trace replay. Campaigns are `hil.campaigns`; the number-format
tooling is `hil.formats`.

Imports from `hil.can`, `hil.sim` and `hil.nodes` only (docs/architecture.md).
"""
