# satellite_checkin parameters (the simulated world and satellite):
#   ros2 run psomdp_ros satellite_checkin --ros-args --params-file $(ros2 pkg prefix psomdp_ros)/share/psomdp_ros/config/satellite_checkin.yaml
# Every parameter is read-only. kappa and discount are not set here, so they come from the
# map file; override them only together with rover_planner's.
satellite_checkin:
  ros__parameters:
    map_file: ""        # grid map YAML; "" = the package's config/maps/rover_6x11.yaml
    frame_id: map       # frame of the check-in poses
    start_row: -1       # true start cell (row, col); -1, -1 = the map's start S
    start_col: -1
    seed: 0             # seed of the stochastic dynamics
    max_ticks: 1000     # tick limit of an episode
    episodes: 1         # episodes to run (0 = no limit); each new one starts at a check-in at the start cell
    peer_timeout: 1.0   # wall seconds without a sign of life from the rover before it counts as silent
