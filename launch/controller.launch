<!-- The MPPI controller nodelet, loaded into an existing nodelet manager. Example, into a stack
     that already runs a manager named /vehicle_manager and publishes /odometry:
       roslaunch hdif controller.launch manager:=vehicle_manager odom:=/odometry robot:=warthog
     The node is named mppi_controller: config/hdif.yaml's section of that name configures it. -->
<launch>
  <arg name="manager" doc="name of the running nodelet manager to load into"/>
  <arg name="robot" default="atv" doc="config/robots/ROBOT.yaml: wheelbase, limits, footprint"/>
  <arg name="config" default="$(find hdif)/config/hdif.yaml"/>
  <arg name="baseline" default="false" doc="true: the paper's baseline, learned layer off (lethal height only)"/>
  <arg name="costmap" default="hdif/costmap" doc="hdif/GridMap the controller plans on"/>
  <arg name="local_map" default="hdif/local_map"/>
  <arg name="odom" default="odom"/>
  <arg name="goal" default="goal"/>
  <arg name="waypoints" default="waypoints"/>
  <arg name="external_costmap" default="external_costmap"/>
  <arg name="cmd_vel" default="cmd_vel"/>
  <arg name="ackermann_cmd" default="hdif/ackermann_cmd"/>
  <arg name="lethal_height" default="0.5" doc="m above local ground; the paper: 0.5 long courses, 1.5 short-scale"/>
  <arg name="target_speed" default="3.5" doc="m/s (the paper's 3.5)"/>
  <arg name="lockstep_odom_wait" default="0" doc="lock-step simulation: wall s a tick waits for the odometry stamped at it (0: off)"/>
  <arg name="solve_deadline" default="" doc="control periods a solve may take before K shrinks (0: never; '': config's)"/>
  <arg name="output" default="screen"/>

  <arg name="overrides" default="" doc="YAML loaded after config, same layout (experiments: K_g, speed_aware, ...)"/>
  <rosparam command="load" file="$(arg config)"/>
  <rosparam if="$(eval overrides != '')" command="load" file="$(arg overrides)"/>
  <node pkg="nodelet" type="nodelet" name="mppi_controller" output="$(arg output)"
        args="load hdif/MppiController $(arg manager)">
    <rosparam command="load" file="$(find hdif)/config/robots/$(arg robot).yaml" ns="robot"/>
    <param name="use_learned_cost" value="$(eval not baseline)"/>
    <param name="lethal_height" value="$(arg lethal_height)"/>
    <param name="target_speed" value="$(arg target_speed)"/>
    <param name="lockstep_odom_wait" value="$(arg lockstep_odom_wait)"/>
    <param if="$(eval solve_deadline != '')" name="solve_deadline" value="$(arg solve_deadline)"/>
    <remap from="hdif/costmap" to="$(arg costmap)"/>
    <remap from="hdif/local_map" to="$(arg local_map)"/>
    <remap from="odom" to="$(arg odom)"/>
    <remap from="goal" to="$(arg goal)"/>
    <remap from="waypoints" to="$(arg waypoints)"/>
    <remap from="external_costmap" to="$(arg external_costmap)"/>
    <remap from="cmd_vel" to="$(arg cmd_vel)"/>
    <remap from="hdif/ackermann_cmd" to="$(arg ackermann_cmd)"/>
  </node>
</launch>
