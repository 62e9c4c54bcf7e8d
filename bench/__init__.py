"""Benchmarks that print figures (never timed tests).

Each module exposes ``run(data_dir) -> list[Figure]``; ``vrfighter bench`` runs them all and prints
ours beside a baseline measured in the same process on the same data, as medians of repeats.
"""
