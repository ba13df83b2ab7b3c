# Clearpath Warthog-like UGV. It is skid-steer; as in the paper it is treated as Ackermann
# (kinematic bicycle with a virtual wheelbase) because its cameras face forward. Stiffer, shorter
# travel suspension and balloon tyres (long contact patch), sensors lower than on the ATV.
name: warthog
description: Warthog-class UGV treated as Ackermann, sensors at 1.1 m
kinematics:
  wheelbase_m: 1.1
  track_m: 1.0
  max_speed_mps: 5.0
  max_reverse_mps: 2.0
  max_steer_rad: 0.6
  max_steer_rate_radps: 1.5
  max_accel_mps2: 2.0
  k_v: 1.5
  k_steer: 5.0
  length_m: 1.55
  width_m: 1.4
  rear_overhang_m: 0.22
  slope_gain: 0.3
suspension:
  sprung_mass_kg: 230.0
  pitch_inertia_kgm2: 60.0
  roll_inertia_kgm2: 45.0
  cg_from_rear_m: 0.55
  cg_height_m: 0.45
  spring_npm: 30000.0   # stiff: body mode ~3.6 Hz
  damper_nspm: 1500.0
  unsprung_mass_kg: 25.0
  tyre_npm: 60000.0     # soft balloon tyres
  tyre_contact_m: 0.32
lidar:                  # Ouster OS1-64-like (64 beams, +-22.5 deg)
  x: 0.75
  y: 0.0
  z: 1.1
  roll_deg: 0.0
  pitch_deg: 0.0
  yaw_deg: 0.0
  rate_hz: 10.0
  beams: 64
  elev_min_deg: -22.5
  elev_max_deg: 22.5
  az_res_deg: 0.7
  min_range_m: 0.8
  max_range_m: 35.0
  range_noise_m: 0.02
  step0_m: 0.05
  step_gain: 0.01
camera:
  x: 0.8
  y: 0.0
  z: 1.05
  roll_deg: 0.0
  pitch_deg: 8.0
  yaw_deg: 0.0
  hfov_deg: 80.0
  vfov_deg: 55.0
imu:
  x: 0.55
  y: 0.0
  z: 0.45
  rate_hz: 200.0
  accel_noise_mps2: 0.04
  gyro_noise_radps: 0.004
  accel_bias_mps2: 0.05
  gyro_bias_radps: 0.005
  bias_walk_per_s: 0.002
odometry:
  rate_hz: 50.0
  drift_yaw_radps: 0.0
  drift_scale: 0.0
safety:
  waypoint_miss_m: 4.0
  collision_horizon_s: 0.8
  damage_cost: 0.9
  damage_seconds: 3.0
  cost_min: 0.0          # the Warthog statistics (docs/reference.md)
  cost_max: 6.8313
  stuck_seconds: 15.0
