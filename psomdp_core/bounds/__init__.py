"""
Bounds on PSO-MDP values.

Upper bounds from extra check-ins (Section IV) and lower bounds from restricted suffixes
(Section V).
"""
