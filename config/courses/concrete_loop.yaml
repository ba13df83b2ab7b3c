# The paper's UGV-Hill-Base-Right layout (Warthog): the goal is about 50 m diagonally to the right,
# on a concrete path that runs around a patch of vegetation. Route: the straight diagonal.
name: concrete_loop
description: UGV-Hill-Base-Right - concrete path around vegetation, goal 50 m diagonally right
seed: 3
background: short_grass
features:
  - {type: area, name: vegetation, class: tall_vegetation,
     points: [[3, -3], [34, -3], [34, -33], [3, -33]]}
  - {type: path, name: concrete, class: concrete, width_m: 3.0, smooth: 2,
     points: [[-4, 0], [38, 0], [38, -40]]}
route: {points: [[0, 0], [38, -36]]}
# The paper gave its short-scale runs the goal only (no intermediate waypoints to miss).
waypoint_spacing_m: 1000
