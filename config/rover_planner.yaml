# rover_planner parameters:
#   ros2 run psomdp_ros rover_planner --ros-args --params-file $(ros2 pkg prefix psomdp_ros)/share/psomdp_ros/config/rover_planner.yaml
# Parameters marked (live) may change at run time (ros2 param set): tick_period, peer_timeout,
# log_throttle and diagnostics_period at once; map_file, kappa, checkin_schedule and discount are
# solved in the background and switched to at the next check-in. The others are read-only.
# kappa, checkin_schedule and discount are not set here, so they come from the map file; set
# them (e.g. -p kappa:=8 or -p checkin_schedule:=[4,8,6], not both) only to override the map,
# and then on satellite_checkin too: the nodes refuse each other on a mismatch.
rover_planner:
  ros__parameters:
    autostart: true            # configure and activate at start-up; false: wait for a lifecycle manager
    map_file: ""               # (live) map YAML (grid or occupancy_map); "" = config/maps/rover_6x11.yaml
    map_topic: ""              # OccupancyGrid topic of a live map (e.g. map); "" = map_file only
    free_thresh: 0.25          # a live map's cell is free below free_thresh * 100
    tick_period: 0.5           # (live) seconds per tick; one action is published per tick
    policy_file: ""            # policy cache (.npz); "" = $ROS_HOME/psomdp/<map>_kappa<kappa>.npz (<map>_schedule<g0>-<g1>-….npz for a schedule)
    resolve_on_mismatch: true  # a policy_file for another map/κ/γ, or invalid: re-solve and overwrite (true) or fail (false)
    on_missed_pass: continue   # at a missed pass: plan the gap from the belief (continue) or wait with no-ops (wait)
    checkin_grace: 0           # ticks to wait (no-op) for a due check-in before the pass counts as missed
    peer_timeout: 1.0          # (live) wall seconds without a sign of life from the satellite before it counts as silent
    log_throttle: 5.0          # (live) wall seconds between two warnings of one kind
    diagnostics_period: 1.0    # (live) wall seconds between two statuses on /diagnostics
    frame_id: map              # frame of the check-in poses and the grids
