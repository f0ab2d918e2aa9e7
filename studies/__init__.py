"""Research studies: measurements of the method (accuracy, seeds, scaling), not of speed.

Each runs as ``python -m studies.<name>``; ``python -m benchmarks`` holds the speed suites.
"""
