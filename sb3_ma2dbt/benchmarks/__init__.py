"""Benchmark scripts: each prints a table and writes a page under ``docs/results/``."""
