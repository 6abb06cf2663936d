"""
Bounds on PSO-MDP values.

Upper bounds from extra check-ins (Section III) and lower bounds from restricted suffixes
(Section IV).
"""
