# TartanDrive profile: the paper's public implementation's IMU-cost numbers (see REFERENCE.md).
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
