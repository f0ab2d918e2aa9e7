"""Side-by-side speed measurements (not tests): ``python -m benchmarks``."""
