# Like the paper's Green course: about 950 m of dirt trail through short grass; the second half of
# the course (the northern part) is overgrown by tall vegetation on both sides of the trail. 3 m
# rocky shoulders line the trail: cobbles strewn with stones of 0.25-0.45 m (rigid, but below the
# 0.5 m lethal height).
name: green
description: Green - 950 m dirt trail with rocky shoulders through grass, half of it walled by tall vegetation
seed: 7
background: short_grass
hills: {amplitude_m: 2.5, wavelength_m: 180.0}
features:
  - {type: area, name: overgrown, class: tall_vegetation,
     points: [[450, 130], [450, 320], [0, 320], [0, 180], [330, 180], [360, 130]]}
  - {type: path, name: shoulder, class: cobbles, width_m: 10.0, smooth: 3,
     points: [[0, 0], [102, 13], [191, -25], [293, 0], [382, 64], [421, 166], [370, 255], [268, 280],
              [191, 229], [115, 268], [38, 242]]}
  - {type: path, name: trail, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [102, 13], [191, -25], [293, 0], [382, 64], [421, 166], [370, 255], [268, 280],
              [191, 229], [115, 268], [38, 242]]}
scatter:
  - {kind: tree, density_per_100m2: 0.5, within_features: [overgrown], clear_of: [trail], clearance_m: 1.5}
  - {kind: rock, density_per_100m2: 0.1, within_classes: [short_grass], clear_of: [trail], clearance_m: 2.0}
  - {kind: stone, density_per_100m2: 3.0, within_features: [shoulder], clear_of: [trail], clearance_m: 0.3}
route: {feature: trail}
waypoint_spacing_m: 50
