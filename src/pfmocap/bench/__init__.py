"""Benchmarks (``pfmocap bench ...``): each prints a table and ratios against baselines timed in
the same run, medians of repeats; never used as timed assertions in tests."""
