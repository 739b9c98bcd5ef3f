"""Benchmarks: measured side by side with a baseline in the same run (docs/benchmarks.md)."""
