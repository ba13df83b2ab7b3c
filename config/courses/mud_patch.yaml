# Navigation past mud: a patch of mud 30 m long lies across the straight line to the goal, 70 m
# ahead; a dirt trail runs through it and two dirt paths curve around it (firm ground, like the
# paths around grass_patch's tall grass). The route is the straight line (the paper's CTE is
# measured against it): a costmap that knows mud is rough leaves the line for a bypass, one that
# takes mud for dirt drives through. The bypasses' inner edges (5 m out) lie inside the 12 x 12 m
# local map's view (+-6 m) from the straight line.
name: mud_patch
description: mud patch across the straight line to the goal 70 m ahead, dirt bypasses either side
seed: 1
background: short_grass
features:
  - {type: path, name: dirt_straight, class: smooth_dirt, width_m: 4.0,
     points: [[0, 0], [72, 0]]}
  - {type: area, name: mud, class: mud, points: [[20, -4.5], [50, -4.5], [50, 4.5], [20, 4.5]]}
  - {type: path, name: dirt_left, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [8, 0], [17, 7.0], [53, 7.0], [62, 0], [72, 0]]}
  - {type: path, name: dirt_right, class: smooth_dirt, width_m: 4.0, smooth: 3,
     points: [[0, 0], [8, 0], [17, -7.0], [53, -7.0], [62, 0], [72, 0]]}
route: {points: [[0, 0], [70, 0]]}
# The goal only, as the paper's short-scale runs.
waypoint_spacing_m: 1000
