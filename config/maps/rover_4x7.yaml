# The paper's 4x7 rover grid (Section VI, Fig. 3b).
name: rover_4x7
cell_size: 1.0            # metres per cell
grid: |                   # '.' free, '#' obstacle, 'G' goal, 'S' start (free)
  ....#.G
  ..#....
  ..#.#..
  S......
noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}
rewards: {goal: 100.0, step: -1.0, collision: -10.0}
discount: 0.95
kappa: 6
