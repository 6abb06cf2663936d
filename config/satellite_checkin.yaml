# satellite_checkin parameters (the simulated world and satellite):
#   ros2 run psomdp_ros satellite_checkin --ros-args --params-file $(ros2 pkg prefix psomdp_ros)/share/psomdp_ros/config/satellite_checkin.yaml
# Parameters marked (live) may change at run time (ros2 param set): a new map_file, kappa,
# checkin_schedule or discount is switched to at once (the rover hears of it in the next
# check-in); the others are read-only. kappa, checkin_schedule and discount are not set here,
# so they come from the map file; override them only together with rover_planner's.
satellite_checkin:
  ros__parameters:
    autostart: true     # configure and activate at start-up; false: wait for a lifecycle manager
    map_file: ""        # (live) map YAML (grid or occupancy_map); "" = config/maps/rover_6x11.yaml
    map_topic: ""       # live map topic, as rover_planner's; "" = map_file only
    free_thresh: 0.25   # a live map's cell is free below free_thresh * 100
    frame_id: map       # frame of the check-in poses
    start_row: -1       # true start cell (row, col); -1, -1 = the map's start S
    start_col: -1
    seed: 0             # seed of the stochastic dynamics (and, on a stream of their own, of the missed passes)
    miss_probability: 0.0  # probability that a pass is missed (no check-in), per pass
    pass_delay: 0       # applied commands between a pass's observation and its check-in message
    max_ticks: 1000     # tick limit of an episode
    episodes: 1         # episodes to run (0 = no limit); each new one starts at a check-in at the start cell
    peer_timeout: 1.0   # (live) wall seconds without a sign of life from the rover before it counts as silent
    log_throttle: 5.0   # (live) wall seconds between two warnings of one kind
    diagnostics_period: 1.0  # (live) wall seconds between two statuses on /diagnostics
