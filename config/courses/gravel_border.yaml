# The paper's ATV-Pole layout: a grass patch between two dirt paths, the dirt paths bordered by
# loose gravel (which looks like dirt but rides rougher). Route: straight to the goal 200 m ahead.
name: gravel_border
description: ATV-Pole - grass patch between dirt paths bordered by loose gravel, goal 200 m ahead
seed: 2
background: short_grass
features:
  - {type: area, name: grass, class: tall_vegetation,
     points: [[25, -8], [175, -8], [175, 8], [25, 8]]}
  - {type: path, name: dirt_left, class: smooth_dirt, width_m: 3.5, smooth: 3,
     border: {class: fine_gravel, width_m: 2.0},
     points: [[0, 0], [12, 0], [26, 13], [174, 13], [188, 0], [202, 0]]}
  - {type: path, name: dirt_right, class: smooth_dirt, width_m: 3.5, smooth: 3,
     border: {class: fine_gravel, width_m: 2.0},
     points: [[0, 0], [12, 0], [26, -13], [174, -13], [188, 0], [202, 0]]}
route: {points: [[0, 0], [200, 0]]}
waypoint_spacing_m: 50
