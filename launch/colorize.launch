<!-- hdif/ColorizeCloud: a raw lidar cloud + cameras -> the x, y, z, rgb cloud costmap_node reads.
     roslaunch hdif colorize.launch points_raw:=/lidar/points cameras:="[front, left]"
     Each camera namespace NS gives NS/image_raw and NS/camera_info. docs/colorize.md. -->
<launch>
  <arg name="points_raw" default="points_raw"/>
  <arg name="points" default="points"/>
  <arg name="cameras" default="[camera]" doc="YAML list of camera namespaces"/>
  <arg name="fixed_frame" default="odom" doc="frame in which the world stands still between stamps"/>
  <arg name="out_of_view" default="drop" doc="drop | nan (keep points no camera coloured, rgb NaN)"/>
  <arg name="occlusion" default="true"/>
  <arg name="occlusion_splat" default="flat" doc="flat | sloped (footprints along the surface's slope, docs/colorize.md)"/>
  <arg name="stamp_tolerance" default="0.05"/>
  <arg name="image_wait" default="0.2" doc="wall s a cloud waits for its images (lock-step simulation: longer)"/>
  <arg name="motion_compensation" default="false" doc="re-express the points at the stamp from per-point times + odometry"/>
  <arg name="odom_topic" default="odom" doc="nav_msgs/Odometry used by motion_compensation"/>
  <arg name="output" default="screen"/>

  <node pkg="nodelet" type="nodelet" name="colorize" args="standalone hdif/ColorizeCloud" output="$(arg output)">
    <remap from="points_raw" to="$(arg points_raw)"/>
    <remap from="points" to="$(arg points)"/>
    <rosparam param="cameras" subst_value="true">$(arg cameras)</rosparam>
    <param name="fixed_frame" value="$(arg fixed_frame)"/>
    <param name="out_of_view" value="$(arg out_of_view)"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="occlusion_splat" value="$(arg occlusion_splat)"/>
    <param name="stamp_tolerance" value="$(arg stamp_tolerance)"/>
    <param name="image_wait" value="$(arg image_wait)"/>
    <param name="motion_compensation" value="$(arg motion_compensation)"/>
    <param name="odom_topic" value="$(arg odom_topic)"/>
  </node>
</launch>
