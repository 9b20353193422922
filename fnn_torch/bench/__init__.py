"""Benchmarks that print measured numbers next to a reference run in the same process (never timed tests)."""
