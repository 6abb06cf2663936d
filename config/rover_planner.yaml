# rover_planner parameters:
#   ros2 run psomdp_ros rover_planner --ros-args --params-file $(ros2 pkg prefix psomdp_ros)/share/psomdp_ros/config/rover_planner.yaml
# Every parameter is read-only: it is read once at start-up. map_file, kappa and discount
# must match satellite_checkin's.
rover_planner:
  ros__parameters:
    map_file: ""               # grid map YAML; "" = the package's config/maps/rover_6x11.yaml
    kappa: 6                   # check-in period κ in ticks, 1..12 (default: the map's)
    discount: 0.95             # discount factor γ per tick, [0, 1) (default: the map's)
    tick_period: 0.5           # seconds per tick; one action is published per tick
    policy_file: ""            # policy cache (.npz); "" = $ROS_HOME/psomdp/<map>_kappa<kappa>.npz
    resolve_on_mismatch: true  # a policy_file for another map/κ/γ: re-solve and overwrite (true) or fail (false)
    frame_id: map              # frame of the check-in poses and the grids
