# The paper's Fig. 2: ranks of obstacles three cells apart, where check-ins every 3
# ticks beat check-ins every 2 ticks for cells far from the goal.
name: counterexample
cell_size: 1.0            # metres per cell
grid: |                   # '.' free, '#' obstacle, 'G' goal, 'S' start (free)
  .............
  ...#..#..#...
  S...........G
  ...#..#..#...
  .............
noise: {stay: 0.0, drift_left: 0.05, drift_right: 0.05}
rewards: {goal: 100.0, step: -1.0, collision: -1000.0}
discount: 0.99
kappa: 3
