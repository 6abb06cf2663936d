# The rover-sized target: 30 x 60 cells of 0.5 m, about 1500 of them free (slow discount: the goal is worth the long way round).
# Drawn by tools/make_crater_field.py; the nav2 map_server map is occupancy/crater_field_60x30.yaml.
name: crater_field_60x30
occupancy_map: occupancy/crater_field_60x30.yaml   # nav2 map_server YAML, relative path
cell_size: 0.5            # metres per planning cell: 10 x 10 pixels
start: [1.25, 7.75]       # metres in the map frame
goal: [28.25, 6.75]
noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}
rewards: {goal: 100.0, step: -1.0, collision: -10.0}
discount: 0.99
kappa: 6
