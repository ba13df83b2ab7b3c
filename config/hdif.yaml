# hdif stack parameters, one section per node, keyed by the node's name: launch/controller.launch
# loads this file at the stack's namespace, so each section lands in that node's private namespace.
# Every key below that is also in cfg/MppiController.cfg can be changed at run time with
# `rosrun rqt_reconfigure rqt_reconfigure` or `rosrun dynamic_reconfigure dynparam set`.

mppi_controller:
  # --- fixed at start ---------------------------------------------------------------------------
  control_rate: 20.0          # Hz; the warm start is shifted by the measured time between steps
  threads: 2                  # MPPI rollout threads (this machine class has 2 cores)
  seed: 1                     # sampling seed (results are identical for any thread count)
  base_frame: base_link       # frame_id of hdif/ackermann_cmd
  solve_deadline: 1.0         # control periods: a longer solve shrinks the samples K (0 = never)
  lethal_source: auto         # auto | costmap | local_map | none (docs/nodelet.md)
  steering_min_speed: 0.5     # m/s; above it the steering is inferred from the yaw rate
  rollouts_rate: 2.0          # Hz of hdif/rollouts (only while someone subscribes)
  rollouts_shown: 16
  publish_speed_layers: false # true adds every fused_v<speed> layer to hdif/fused_costmap
  move_base_simple_topic: /move_base_simple/goal  # rviz's 2D Nav Goal, taken like goal ("" = off)
  action_stuck_timeout: 3.0   # s every rollout stays blocked before the move_base action goal aborts

  # --- MPPI (reconfigurable) --------------------------------------------------------------------
  samples: 2048               # K
  horizon: 50                 # T; T * dt = 5 s, 17.5 m at the paper's 3.5 m/s
  dt: 0.1
  temperature: 0.3
  control_cost_weight: 0.015
  goal_weight: 5.0            # K_g
  unavoidable_cost_margin: 0.0  # > 0: K_g rises to (1 + this) x the map cost per metre no way ahead avoids (0: the paper)
  goal_weight_max_factor: 4.0   # ... at most this x goal_weight
  map_weight: 1.0
  map_cost: per_step          # the paper's; per_distance: cost per metre (does not reward slowness)
  map_cost_reference_speed: 0.0  # m/s where per_distance equals per_step; 0 = target_speed
  sigma_v: 0.5
  sigma_delta: 0.3
  noise_correlation: 0.8
  target_speed: 3.5           # the paper's field runs; capped by the robot's max_speed_mps
  waypoint_radius: 2.0        # the paper's safety driver intervened at a 4 m miss
  footprint_front: 0.0        # m, rear axle to front; > 0 also checks lethal cells up to the front
                              # (0 = the paper's point check; ATV 2.5, Warthog: docs/nodelet.md)
  smoothing_half_window: 4
  smoothing_order: 3

  # --- fusion (reconfigurable) ------------------------------------------------------------------
  use_learned_cost: true      # false = the paper's baseline (launch arg baseline:=true)
  learned_weight: 1.0         # scale of the known learned cost (lethal not scaled)
  scale_unknown: false        # true: learned_weight scales unknown_cost too (learned mode; docs/results.md)
  hold_map_edge: false        # true: beyond the map, the nearest edge cell's cost (false: unknown_cost)
  speed_aware: true           # false: plan on the cost at the current speed only (docs/results.md)
  lethal_height: 0.5          # m above local ground; the paper also ran 1.5
  # lethal_inflation_radius: unset = half the robot width + 0.25 m (from config/robots/<robot>.yaml)
  ground_window: 1.0
  unknown_cost: 0.5           # the paper's value
  unknown_model: constant     # the paper's; expected: the known ground around it; ray: the last known cell on the ray from the vehicle
  unknown_radius: 2.0         # m, expected: the local mean's half-width
  unknown_margin: 0.0         # expected: added to that mean (learned cost units)
  learned_floor: none         # the paper's; quantile: cost above the smoothest ground in view at that speed
  learned_floor_quantile: 0.05  # quantile: the floor's quantile of known, non-lethal cells
  min_confidence: 0.0         # cells of the optional 'confidence' layer below it are unknown (0: ignored)
  uncertainty_unknown_above: 0.0  # cells of the optional 'uncertainty' layer above it are unknown (0: ignored)
  passable_cost_ratio: 0.0     # > 0: no non-lethal ground costs more per metre than this x goal_weight (0: the paper)
  external_weight: 1.0
  external_lethal_threshold: 100

  # --- watchdog (reconfigurable) ----------------------------------------------------------------
  # The costmap's stamp is its newest cloud's, so its age is the cloud period plus inference
  # latency; the timeout must exceed that, and a dead costmap_node is stopped for within
  # timeout - latency + one control period.
  costmap_timeout: 0.4
  odom_timeout: 0.3
  external_timeout: 2.0
  local_map_timeout: 1.0
