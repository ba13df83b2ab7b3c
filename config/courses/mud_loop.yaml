# Adaptation drive: a dirt loop (8 m wide, 280 m a lap, driven ten times: 2.8 km, 7-10
# simulated minutes under the data-collection policy) that crosses six mud patches per lap,
# through short grass. Mud is the class the shipped ATV model never saw: flat to the lidar, darker than
# dirt, as rough as cobbles to ride. Minutes of the data-collection policy here give the online
# learner repeated crossings of mud and dirt at 1-10 m/s. The patches are wider than the
# trail plus the policy's 2.5 m weave, so every crossing is of mud, edge to edge.
name: mud_loop
description: dirt loop (ten laps) through short grass crossing six mud patches a lap, for online adaptation data
seed: 21
background: short_grass
features:
  - {type: path, name: loop, class: smooth_dirt, width_m: 8.0, smooth: 4,
     points: [[0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 0], [120, 0], [120, 45], [0, 45], [0, 2]]}
  - {type: area, name: mud_s1, class: mud, points: [[20, -8], [36, -8], [36, 8], [20, 8]]}
  - {type: area, name: mud_s2, class: mud, points: [[70, -8], [86, -8], [86, 8], [70, 8]]}
  - {type: area, name: mud_e, class: mud, points: [[112, 14], [128, 14], [128, 30], [112, 30]]}
  - {type: area, name: mud_n1, class: mud, points: [[84, 37], [100, 37], [100, 53], [84, 53]]}
  - {type: area, name: mud_n2, class: mud, points: [[30, 37], [46, 37], [46, 53], [30, 53]]}
  - {type: area, name: mud_w, class: mud, points: [[-8, 14], [8, 14], [8, 30], [-8, 30]]}
route: {feature: loop}
waypoint_spacing_m: 50
