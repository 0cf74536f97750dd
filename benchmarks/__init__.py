"""Benchmarks: `python -m benchmarks [--only bal] [--quick]`."""
