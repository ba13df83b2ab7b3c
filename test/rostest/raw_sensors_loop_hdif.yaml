# raw_sensors_loop.test: the experiments' HDIF planner settings of the reported grass_patch runs
# (docs/results.md: learned_weight 10, unknown cost scaled with it), with which the
# pre-colourised closed loop leaves the grass.
mppi_controller:
  learned_weight: 10.0
  scale_unknown: true
