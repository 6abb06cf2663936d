"""
Files read and written.

Problem files (maps and ``.npz`` models), policy files, the policy cache and file checks.
"""
