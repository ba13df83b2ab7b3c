# The paper's ATV-Pole layout: a grass patch between two dirt paths, the dirt paths bordered by
# loose gravel (which looks like dirt but rides rougher). Route: straight to the goal 200 m ahead.
# Laid out so that the paths lie inside the 12 x 12 m local map's view (+-6 m) from the straight line.
name: gravel_border
description: ATV-Pole - grass patch between dirt paths bordered by loose gravel, goal 200 m ahead
seed: 2
background: short_grass
features:
  - {type: area, name: grass, class: tall_vegetation,
     points: [[22, -4.5], [178, -4.5], [178, 4.5], [22, 4.5]]}
  - {type: path, name: dirt_left, class: smooth_dirt, width_m: 3.5, smooth: 3,
     border: {class: fine_gravel, width_m: 2.0},
     points: [[0, 0], [10, 0], [20, 8], [180, 8], [190, 0], [202, 0]]}
  - {type: path, name: dirt_right, class: smooth_dirt, width_m: 3.5, smooth: 3,
     border: {class: fine_gravel, width_m: 2.0},
     points: [[0, 0], [10, 0], [20, -8], [180, -8], [190, 0], [202, 0]]}
route: {points: [[0, 0], [200, 0]]}
# The paper gave its short-scale runs the goal only (no intermediate waypoints to miss).
waypoint_spacing_m: 1000
