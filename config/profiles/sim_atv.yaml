# Proving-ground ATV profile. The imu_cost section is read by hdif.cost.load_profile and must
# equal hdif.cost.BUILTIN_PROFILES["sim_atv"] (test/unit/test_cost.py checks this).
# No statistics are shipped: fit them on the simulated data set (hdif.cost.fit_stats) and store
# them with the model.
name: sim_atv
imu_cost:
  window_s: 1.0
  band_hz: [1.0, 30.0]
  rate_hz: null          # read from the stamps (the simulated IMU runs at 100-200 Hz)
  gap_factor: 3.0
  stats: null
