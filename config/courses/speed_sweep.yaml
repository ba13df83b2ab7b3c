# The paper's speed-sweep trail: 200 m straight, the same terrain throughout (fine gravel).
name: speed_sweep
description: straight 200 m fine-gravel trail with uniform terrain, for speed sweeps
seed: 8
background: short_grass
features:
  - {type: path, name: trail, class: fine_gravel, width_m: 6.0, smooth: 0,
     points: [[-10, 0], [215, 0]]}
route: {points: [[0, 0], [200, 0]]}
waypoint_spacing_m: 50
