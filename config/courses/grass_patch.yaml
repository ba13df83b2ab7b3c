# The paper's ATV-Warehouse layout: a patch of tall grass straight ahead between two smoother dirt
# paths that curve around it and meet again before the goal. The route is the straight line to the
# goal (the paper measures cross-track error against it): a costmap that knows how things feel
# leaves it for a dirt path, a geometry-only stack drives through the grass.
name: grass_patch
description: ATV-Warehouse - tall grass patch between two dirt paths, goal 110 m straight ahead
seed: 1
background: short_grass
features:
  - {type: area, name: grass, class: tall_vegetation,
     points: [[22, -11], [88, -11], [88, 11], [22, 11]]}
  - {type: path, name: dirt_left, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [12, 0], [24, 16], [86, 16], [98, 0], [112, 0]]}
  - {type: path, name: dirt_right, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [12, 0], [24, -16], [86, -16], [98, 0], [112, 0]]}
route: {points: [[0, 0], [110, 0]]}
waypoint_spacing_m: 50
