# costmap_node defaults (loaded by launch/costmap.launch into the node's private namespace).
map_frame: odom
rate: 10.0                 # Hz; a costmap is published only when a new cloud arrived
# method: unset, dense for a dense model (hdif's one-pass path), patch (the paper's per-patch
# method) for a patch model; set it to force one
stride: 0.2                # m between patch queries (patch path); the reference used 0.4 (900 patches)
batch_size: 256
speeds: [3.0, 5.0, 7.0, 10.0]   # one cost_v<speed> layer each, for speed-aware planning
unknown_threshold: 0.5     # a window more than half unknown ...
unknown_cost: 0.5          # ... gets this cost (the paper's choice)
precision: ""              # dense trunk: "" bf16 where the CPU has AMX/AVX512-BF16, else fp32; or fp32 | bf16 | int8
int8_calibration: ""       # precision int8: `hdif quantize`'s JSON ("": <model>.int8.json beside the checkpoint)
max_points: 400000         # bounded work per cloud: larger clouds are randomly subsampled
odom_jump_m: 5.0           # an odometry jump larger than this resets the map
time_backwards_tolerance: 0.5   # s; time going back further (bag loop) resets the map
time_jump_confirm: 3       # messages in a row that must agree with a jump back before it resets (1 = the first)
base_frame: ""             # odometry child_frame_id expected ("" = not checked); another one is a WARN
stale_after: 1.0           # s without clouds before /diagnostics reports the map stale
tf_timeout: 0.05          # wall s to wait for the cloud's transform
odom_wait: 0.1            # wall s to wait for odometry to reach the cloud's stamp (else the newest pose, <= 0.2 s old)
far_view: false            # true: the map reaches far_view_speed x far_view_horizon (+ 1 m) ahead, 2 m behind
far_view_speed: 3.5        # m/s
far_view_horizon: 5.0      # s (the planner's horizon)
fill_radius: 0.0           # m; > 0: empty cells take the count-weighted mean of observed cells this near (0.3 with far_view)
fill_min_confidence: 0.01  # ... if at least this share of that square is observed ...
fill_from: 6.0             # ... and the cell lies at least this far ahead (m): the near field stays as observed
map:
  # resolution: unset, the map follows the model's checkpoint (its training map cell, sim: 0.05 m;
  # 0.02 m without a model). Set it (here, in an override, or resolution:=) to override the model.
  length_x: 12.0
  length_y: 12.0
  lookahead: 4.0           # map centre = robot + 4 m along the heading (the paper's -2..10 m)
  max_height_above_base: 2.0
