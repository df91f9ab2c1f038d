"""Benchmarks, comparison suites and the paper-figure scripts."""
