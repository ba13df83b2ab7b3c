# The paper's ATV-Warehouse layout: a patch of tall grass straight ahead between two smoother dirt
# paths that curve around it and meet again before the goal. The route is the straight line to the
# goal (the paper measures cross-track error against it): a costmap that knows how things feel
# leaves it for a dirt path, a geometry-only stack drives through the grass. Laid out so that the
# paths lie inside the 12 x 12 m local map's view (+-6 m) from the straight line.
name: grass_patch
description: ATV-Warehouse - tall grass patch between two dirt paths, goal 110 m straight ahead
seed: 1
background: short_grass
features:
  - {type: area, name: grass, class: tall_vegetation,
     points: [[20, -5], [90, -5], [90, 5], [20, 5]]}
  - {type: path, name: dirt_left, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [8, 0], [18, 7.5], [92, 7.5], [102, 0], [112, 0]]}
  - {type: path, name: dirt_right, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [8, 0], [18, -7.5], [92, -7.5], [102, 0], [112, 0]]}
route: {points: [[0, 0], [110, 0]]}
# The paper gave its short-scale runs the goal only (no intermediate waypoints to miss).
waypoint_spacing_m: 1000
