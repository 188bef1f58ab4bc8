"""Benchmarks: `python -m bench` writes reports/bench.json and reports/bench.md."""
