"""
Running a policy.

The package holds the rover's executive, the check-in protocol, the simulated world, the
nodes' runtimes and background solves.
"""
