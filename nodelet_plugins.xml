<library path="lib/libhdif_nodelets">
  <class name="hdif/GridMapRelay" type="hdif::GridMapRelayNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Decodes every hdif/GridMap (any circular-buffer start index) into hdif's Eigen grid and
      re-encodes it with zero start indices, adding the C++ cell-centre coordinates as layers
      `cell_x` and `cell_y`. Used to pin the Python and C++ conversions to each other.
    </description>
  </class>
</library>
