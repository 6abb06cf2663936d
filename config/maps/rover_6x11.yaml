# The paper's 6x11 rover grid (Section VI, Fig. 3a): reach the goal 'G' while the
# satellite reports the rover's cell only every kappa ticks.
name: rover_6x11
cell_size: 1.0            # metres per cell
grid: |                   # '.' free, '#' obstacle, 'G' goal, 'S' start (free)
  ...........
  ..#....#...
  ..#..#.#..G
  S....#.....
  ..#..#..#..
  ........#..
noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}
rewards: {goal: 100.0, step: -1.0, collision: -10.0}
discount: 0.95
kappa: 6
