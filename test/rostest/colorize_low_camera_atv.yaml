# The paper's ATV (Yamaha Viking-class side-by-side): kinematic bicycle model with first-order
# actuator lag (paper appendix, Alg. 1) plus a 7-DOF linear suspension (body heave/pitch/roll and
# four wheels on tyre springs). Frames: base_link is at the rear axle centre, at ground level when
# the vehicle stands on flat ground; x forward, z up (REP 103).
name: atv_low_camera
description: "The ATV with its camera on the bumper (0.7 m), below the roof lidar, for colourising tests"
kinematics:
  wheelbase_m: 2.0
  track_m: 1.3
  max_speed_mps: 10.0
  max_reverse_mps: 2.0
  max_steer_rad: 0.52
  max_steer_rate_radps: 1.2
  max_accel_mps2: 3.0
  k_v: 1.0              # 1/s: speed lag (v_dot = k_v (v_des - v))
  k_steer: 4.0          # 1/s: steering lag
  length_m: 3.0         # footprint for collision checks
  width_m: 1.5
  rear_overhang_m: 0.5
  slope_gain: 0.2       # share of g*sin(slope) the speed loop does not compensate
suspension:
  sprung_mass_kg: 600.0
  pitch_inertia_kgm2: 550.0
  roll_inertia_kgm2: 180.0
  cg_from_rear_m: 0.9
  cg_height_m: 0.6
  spring_npm: 24000.0   # per corner: body mode ~2 Hz
  damper_nspm: 1900.0   # ~0.5 damping ratio
  unsprung_mass_kg: 35.0
  tyre_npm: 140000.0    # wheel hop ~11 Hz
  tyre_contact_m: 0.22  # tyre enveloping length (filters short wavelengths)
lidar:                  # Velodyne Ultra Puck-like, mounted with the camera
  x: 1.2
  y: 0.0
  z: 1.8
  roll_deg: 0.0
  pitch_deg: 0.0
  yaw_deg: 0.0
  rate_hz: 10.0
  beams: 32
  elev_min_deg: -25.0
  elev_max_deg: 15.0
  az_res_deg: 0.4
  min_range_m: 1.0
  max_range_m: 35.0
  range_noise_m: 0.015
  step0_m: 0.05          # ray-march sample spacing at the sensor ...
  step_gain: 0.01        # ... growing by this fraction of the range
camera:                  # on the bumper, level: rocks hide from it ground the roof lidar sees
  x: 2.4
  y: 0.0
  z: 0.7
  roll_deg: 0.0
  pitch_deg: 0.0
  yaw_deg: 0.0
  hfov_deg: 90.0
  vfov_deg: 60.0
imu:
  x: 0.9
  y: 0.0
  z: 0.6
  rate_hz: 100.0
  accel_noise_mps2: 0.03
  gyro_noise_radps: 0.003
  accel_bias_mps2: 0.05
  gyro_bias_radps: 0.005
  bias_walk_per_s: 0.002
odometry:
  rate_hz: 50.0
  drift_yaw_radps: 0.0   # > 0: odometry yaw drifts by a random rate of this std (rad/s)
  drift_scale: 0.0       # > 0: odometry distance scale error std (fraction)
safety:
  waypoint_miss_m: 4.0   # the paper's safety-driver rule
  collision_horizon_s: 0.8
  damage_cost: 0.9       # sustained IMU cost above this ...
  damage_seconds: 3.0    # ... for this long is an intervention
  cost_min: 1.42586      # bandpower normalisation for the damage rule (TartanDrive statistics)
  cost_max: 15.10279
  stuck_seconds: 15.0
