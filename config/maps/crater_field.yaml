# A small crater field (10 x 20 cells of 0.5 m) for quick runs.
# Drawn by tools/make_crater_field.py; the nav2 map_server map is occupancy/crater_field.yaml.
name: crater_field
occupancy_map: occupancy/crater_field.yaml   # nav2 map_server YAML, relative path
cell_size: 0.5            # metres per planning cell: 10 x 10 pixels
start: [-4.25, -0.25]       # metres in the map frame
goal: [4.25, 1.25]
noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}
rewards: {goal: 100.0, step: -1.0, collision: -10.0}
discount: 0.95
kappa: 6
