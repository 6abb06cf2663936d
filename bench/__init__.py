"""
The benchmark behind `make bench` (entry point: bench/run_benchmark.py).

One module per concern: ``machine`` (the probe), ``runner`` (children, estimates, rounds),
``phases`` (what is measured, declared as data), ``targets`` (what the measurements must
show), ``records`` (queries and value agreement), ``report`` (tables and the generated
section of docs/benchmark.md), ``figures`` (fig4.png, scaling.png), ``random_maps`` (seeded
grids for the scaling phase); ``measure_one`` is one measurement in its own process.
"""
