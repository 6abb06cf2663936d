"""
Solvers of PSO-MDPs and the mechanisms they share.

It holds the naive solver and branch and bound (Section V) with its seeding and its prefix
search (Algorithm 1), the sequence MDPs both iterate on, the belief and value operators,
transition composition, sequence codes, the tail bounds that make pruning sound, the memory
estimates and the memory check.
"""
