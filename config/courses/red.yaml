# Like the paper's Red course: about 400 m of gravel trail with tight turns, vegetation and trees on
# the sides. Waypoints every 50 m along the trail: cutting between them crosses 4 m rocky shoulders
# (cobbles strewn with stones of 0.25-0.45 m: rigid, but below the 0.5 m lethal height), then the
# vegetation.
name: red
description: Red - 400 m gravel trail, tight turns, vegetation and trees on the sides
seed: 5
background: tall_vegetation
hills: {amplitude_m: 1.5, wavelength_m: 120.0}
features:
  - {type: path, name: shoulder, class: cobbles, width_m: 11.5, smooth: 3,
     points: [[0, 0], [44, 0], [63, 15], [56, 41], [28, 48], [18, 71], [35, 91], [66, 89], [81, 66],
              [106, 61], [124, 78], [116, 106], [89, 122], [94, 147], [122, 154], [147, 139]]}
  - {type: path, name: trail, class: fine_gravel, width_m: 3.5, smooth: 3,
     border: {class: short_grass, width_m: 1.0},
     points: [[0, 0], [44, 0], [63, 15], [56, 41], [28, 48], [18, 71], [35, 91], [66, 89], [81, 66],
              [106, 61], [124, 78], [116, 106], [89, 122], [94, 147], [122, 154], [147, 139]]}
scatter:
  - {kind: stone, density_per_100m2: 3.0, within_features: [shoulder], clear_of: [trail], clearance_m: 0.3}
  - {kind: tree, density_per_100m2: 1.0, within_classes: [tall_vegetation], clear_of: [trail], clearance_m: 1.0}
  - {kind: rock, density_per_100m2: 0.2, within_classes: [tall_vegetation], clear_of: [trail], clearance_m: 1.0}
  - {kind: debris, density_per_100m2: 1.0, within_classes: [tall_vegetation]}
route: {feature: trail}
waypoint_spacing_m: 50
