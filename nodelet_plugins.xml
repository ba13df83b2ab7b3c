<library path="lib/libhdif_nodelets">
  <class name="hdif/GridMapRelay" type="hdif::GridMapRelayNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Decodes every hdif/GridMap (any circular-buffer start index) into hdif's Eigen grid and
      re-encodes it with zero start indices, adding the C++ cell-centre coordinates as layers
      `cell_x` and `cell_y`. Used to pin the Python and C++ conversions to each other.
    </description>
  </class>
  <class name="hdif/MppiController" type="hdif::MppiControllerNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Fuses hdif/costmap (learned, speed-aware) with a lethal-height layer and an optional external
      nav_msgs/OccupancyGrid, and drives to a goal or along waypoints with MPPI over the kinematic
      bicycle model. Publishes cmd_vel, hdif/ackermann_cmd, hdif/plan, hdif/fused_costmap,
      hdif/rollouts and /diagnostics; stops when the costmap or odometry is stale or invalid.
      See docs/nodelet.md.
    </description>
  </class>
  <class name="hdif/ColorizeCloud" type="hdif::ColorizeCloudNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Colourises a raw lidar cloud (points_raw) from N cameras (~cameras: namespaces with image_raw
      and camera_info), with tf at each stamp, an occlusion check and stamp matching; publishes the
      x, y, z, rgb cloud costmap_node reads (points) and /diagnostics. See docs/colorize.md.
    </description>
  </class>
</library>
