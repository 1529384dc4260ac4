"""Timing benchmarks (pytest-benchmark). Results: bench/RESULTS.md."""
