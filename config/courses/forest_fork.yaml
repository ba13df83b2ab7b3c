# The paper's UGV-Forest-Fork layout: a forest trail forks and meets again; the left branch is
# littered with small rocks and branches (all below a lethal height), the right one is clear. Trees
# fill the forest between the branches, so the straight route to the goal is blocked. The branches
# run 6.5 m either side of the straight line: inside the 12 x 12 m local map's view.
name: forest_fork
description: UGV-Forest-Fork - littered left branch vs clear right branch through a forest
seed: 4
background: tall_vegetation
features:
  - {type: path, name: stem, class: smooth_dirt, width_m: 3.5, smooth: 2,
     points: [[-5, 0], [22, 0]]}
  - {type: path, name: fork_left, class: smooth_dirt, width_m: 3.5, smooth: 3,
     points: [[18, 0], [28, 6.5], [68, 6.5], [80, 0]]}
  - {type: path, name: fork_right, class: smooth_dirt, width_m: 3.5, smooth: 3,
     points: [[18, 0], [28, -6.5], [68, -6.5], [80, 0]]}
  - {type: path, name: exit, class: smooth_dirt, width_m: 3.5, smooth: 2,
     points: [[76, 0], [105, 0]]}
scatter:
  - {kind: tree, density_per_100m2: 3.0, within_classes: [tall_vegetation],
     clear_of: [stem, fork_left, fork_right, exit], clearance_m: 0.8}
  - {kind: debris, density_per_100m2: 10.0, within_features: [fork_left]}
  - {kind: branch, density_per_100m2: 5.0, within_features: [fork_left]}
route: {points: [[0, 0], [100, 0]]}
# The paper gave its short-scale runs the goal only (no intermediate waypoints to miss).
waypoint_spacing_m: 1000
