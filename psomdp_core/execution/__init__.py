"""
Running a policy.

The executive, the check-in protocol, the simulated world and background solves.
"""
