# Colourising test ground: dirt, a pad of short grass strewn with rocks 6-12 m ahead (occluders for
# a low camera), tall vegetation beyond.
name: colorize_occluder
description: dirt with a rocky grass pad ahead and tall vegetation beyond (colourising tests)
seed: 4
background: smooth_dirt
features:
  - {type: circle, name: pad, class: short_grass, center: [9, 0], radius_m: 3}
  - {type: area, name: veg, class: tall_vegetation, points: [[16, -8], [30, -8], [30, 8], [16, 8]]}
scatter:
  - {kind: rock, density_per_100m2: 25, within_features: [pad]}
route: {points: [[0, 0], [30, 0]]}
waypoint_spacing_m: 1000
