# The proving ground's loop driven nine times (~6.3 km, about 30 simulated minutes at 3.5 m/s): the
# long course of the soak test (tools/soak.py). Everything else is proving_ground.yaml's.
name: proving_ground_laps
description: the proving ground's loop nine times, for the soak test
seed: 9
background: short_grass
features:
  # The route carrier comes first so the pads paint over it.
  - {type: path, name: loop, class: short_grass, width_m: 0.5, smooth: 4,
     points: [[0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 0], [240, 0], [240, 100], [0, 100], [0, 2]]}
  - {type: area, name: concrete_pad, class: concrete, points: [[-15, -15], [60, -15], [60, 15], [-15, 15]]}
  - {type: area, name: dirt_pad, class: smooth_dirt, points: [[60, -15], [120, -15], [120, 15], [60, 15]]}
  - {type: area, name: gravel_pad, class: fine_gravel, points: [[120, -15], [180, -15], [180, 15], [120, 15]]}
  - {type: area, name: cobble_pad, class: cobbles, points: [[180, -15], [255, -15], [255, 15], [180, 15]]}
  - {type: area, name: veg_pad, class: tall_vegetation, points: [[170, 85], [255, 85], [255, 115], [170, 115]]}
  - {type: area, name: debris_pad, class: smooth_dirt, points: [[110, 85], [170, 85], [170, 115], [110, 115]]}
  - {type: area, name: gravel_pad2, class: fine_gravel, points: [[50, 85], [110, 85], [110, 115], [50, 115]]}
  - {type: area, name: dirt_pad2, class: smooth_dirt, points: [[-15, 30], [15, 30], [15, 70], [-15, 70]]}
scatter:
  - {kind: debris, density_per_100m2: 8.0, within_features: [debris_pad]}
  - {kind: branch, density_per_100m2: 3.0, within_features: [debris_pad]}
  - {kind: tree, density_per_100m2: 1.0, within_classes: [short_grass], clear_of: [loop], clearance_m: 12.0}
  - {kind: rock, density_per_100m2: 0.3, within_classes: [short_grass], clear_of: [loop], clearance_m: 12.0}
route: {feature: loop}
waypoint_spacing_m: 50
