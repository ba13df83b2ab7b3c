# Proving-ground Warthog profile (the paper's second robot, config/robots/warthog.yaml). The imu_cost section
# must equal hdif.cost.BUILTIN_PROFILES["sim_warthog"] (test/unit/test_cost.py checks this). The same IMU
# cost definition and patch geometry as sim_atv, so a model trained on the ATV reads these patches
# unchanged and only the robot's response to the terrain differs. The IMU runs at 200 Hz (rate read
# from the stamps). No statistics are shipped: they are fitted on the Warthog train split
# (percentile, as sim_atv) and stored in the manifest, so labels are normalised by this robot's own
# bandpower range, as the paper's Warthog set had its own (docs/reference.md: min ~0, max 6.83 there).
# Used by `hdif experiment transfer` (docs/results/transfer.md).
name: sim_warthog
imu_cost:
  window_s: 1.0
  band_hz: [1.0, 30.0]
  rate_hz: null          # read from the stamps (the simulated IMU runs at 100-200 Hz)
  gap_factor: 3.0
  stats: null

# Topics of the proving ground's bags (the simulator's bag contract, docs/dataset.md).
topics:
  points: /points        # sensor_msgs/PointCloud2 x, y, z, rgb in the sensor frame
  imu: /imu              # sensor_msgs/Imu, linear_acceleration incl. gravity
  odom: /odom            # nav_msgs/Odometry odom -> base_link, twist in base_link
  tf: /tf                # optional: fallback source of sensor extrinsics
  tf_static: /tf_static  # base_link -> lidar, base_link -> imu

# hdif dataset (src/hdif/learning/dataset.py); command-line options override these.
dataset:
  every_m: 0.20          # a sample every 20 cm of travel (the paper's inference stride)
  patch_size_m: 2.0      # the 2 x 2 m patch under the robot...
  patch_pixels: 64       # ...resampled to 64 x 64
  resolution: 0.05       # aggregated-map cell = the local map's. 0.05, not the paper's 0.02: the simulated
                         # ATV's 32-beam lidar leaves 82 % of 2 cm cells of a patch unknown; the same cells as the
                         # ATV model's training data (docs/dataset.md)
  max_height_above_base: 2.0
  history_m: 20.0        # a patch's map holds the clouds of the last 20 m of travel before it
  future_m: 2.0          # and of 2 m after
  chunk_m: 20.0          # samples are cropped in chunks of 20 m (bounded memory)
  min_speed: 0.1         # m/s: slower odometry adds no travel (no samples at rest)
  max_unknown_fraction: 0.5
  val_fraction: 0.12     # the paper's Warthog split: 9.5k train / 1.3k val
  split_by: segment      # whole 20 m stretches of travel go to train or val
  segment_m: 20.0        # not sim_atv's 50: five drives hold ~60 50-m segments, and the 12 % drawn for val
                         # (7 segments) missed the rough ones (val cost variance 0.006 vs train 0.028);
                         # 20 m segments give val a train-like cost distribution (0.041 vs 0.032)
  guard_m: 3.0           # train samples this close to a val sample are dropped
  balance_ratio: 2.0     # high:low cost 2:1 (paper)
  high_cost_threshold: median
  stats_method: percentile  # used only when imu_cost.stats is null. Not the reference's min-max: one
                           # collision or safety-driver reset in a simulated drive spikes the bandpower
                           # (max 44 vs a median of 1), squeezing every other cost towards 0
  seed: 0
