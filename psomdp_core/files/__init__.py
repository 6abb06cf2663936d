"""
Files read and written.

The package holds problem files (maps and ``.npz`` models), policy files, the policy cache and
the checks every reader and writer shares.
"""
