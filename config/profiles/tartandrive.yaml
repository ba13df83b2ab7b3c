# TartanDrive profile: the paper's public implementation's IMU-cost numbers (see docs/reference.md).
# The imu_cost section is read by hdif.cost.load_profile; it must equal
# hdif.cost.BUILTIN_PROFILES["tartandrive"] (test/unit/test_cost.py checks this).
# Other sections (topics, robot) belong to the tools that read them.
name: tartandrive
imu_cost:
  window_s: 1.0          # 100 samples at 100 Hz: one Hann segment of the whole window
  band_hz: [1.0, 30.0]   # bandpower integrated over PSD bins with 1 <= f <= 30 Hz
  rate_hz: 100.0         # the statistics were fitted on 100 Hz windows: resample every stream to it
  gap_factor: 3.0        # a sample interval > 3x nominal is a gap; windows across it are skipped
  stats:                 # TartanDrive bandpower min/max
    method: minmax
    min: 1.42586
    max: 15.10279

# TartanDrive topics (its published topic table); clouds: /deep_cloud (stereo-derived, colourised).
# Check your bags with `rosbag info` and adjust; tf_static must give the sensors' extrinsics.
topics:
  points: /deep_cloud
  imu: /multisense/imu/imu_data   # 200 Hz; resampled to 100 Hz by rate_hz above
  odom: /odometry/filtered_odom   # 50 Hz
  tf: /tf
  tf_static: /tf_static

# hdif dataset (src/hdif/learning/dataset.py); command-line options override these.
dataset:
  every_m: 0.20
  patch_size_m: 2.0
  patch_pixels: 64
  resolution: 0.02
  max_height_above_base: 2.0
  history_m: 20.0
  future_m: 2.0
  chunk_m: 20.0
  min_speed: 0.1
  max_unknown_fraction: 0.5
  val_fraction: 0.2
  split_by: segment
  segment_m: 50.0
  guard_m: 3.0
  balance_ratio: 2.0
  high_cost_threshold: median
  seed: 0
