# satellite_checkin parameters (the simulated world and satellite):
#   ros2 run psomdp_ros satellite_checkin --ros-args --params-file $(ros2 pkg prefix psomdp_ros)/share/psomdp_ros/config/satellite_checkin.yaml
# Every parameter is read-only. map_file, kappa and discount must match rover_planner's.
satellite_checkin:
  ros__parameters:
    map_file: ""        # grid map YAML; "" = the package's config/maps/rover_6x11.yaml
    kappa: 6            # check-in period κ: a check-in after every κ commanded actions
    discount: 0.95      # discount factor γ of the published return
    frame_id: map       # frame of the check-in poses
    start_row: -1       # true start cell (row, col); -1, -1 = the map's start S
    start_col: -1
    seed: 0             # seed of the stochastic dynamics
    max_ticks: 1000     # tick limit of an episode
    episodes: 1         # episodes to run (0 = no limit); each new one starts at a check-in at the start cell
