# Benchmark programs: each prints its figures (see docs/BENCHMARKS.md for the commands).
