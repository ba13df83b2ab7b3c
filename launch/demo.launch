<!-- The closed loop on the simulated proving ground: sim_node (owns /clock) + the hdif stack
     (costmap_node + MPPI nodelet). Headless. `make demo` runs it twice (HDIF and the baseline).
     roslaunch hdif demo.launch model:=$(rospack find hdif)/models/dense_sim_atv course:=grass_patch
     roslaunch hdif demo.launch baseline:=true course:=grass_patch -->
<launch>
  <arg name="course" default="grass_patch"/>
  <arg name="robot" default="atv"/>
  <arg name="seed" default="-1"/>
  <arg name="model" default=""/>
  <arg name="baseline" default="false"/>
  <arg name="real_time_factor" default="0.5" doc="the 2-core CPU keeps up with inference at 0.5"/>
  <arg name="max_time" default="0" doc="simulated seconds, 0 = until the course ends"/>
  <arg name="exit_when_done" default="true"/>
  <arg name="result_file" default=""/>
  <arg name="resolution" default="0.05" doc="the simulated lidar's data is mapped at 5 cm (docs/dataset.md)"/>
  <arg name="lethal_height" default="1.5" doc="the paper's short-scale runs; 0.5 on the long courses"/>
  <arg name="target_speed" default="3.5"/>
  <arg name="output" default="log"/>

  <include file="$(find hdif)/launch/sim.launch">
    <arg name="course" value="$(arg course)"/>
    <arg name="robot" value="$(arg robot)"/>
    <arg name="seed" value="$(arg seed)"/>
    <arg name="real_time_factor" value="$(arg real_time_factor)"/>
    <arg name="max_time" value="$(arg max_time)"/>
    <arg name="exit_when_done" value="$(arg exit_when_done)"/>
    <arg name="stack_name" value="baseline" if="$(arg baseline)"/>
    <arg name="stack_name" value="hdif" unless="$(arg baseline)"/>
    <arg name="result_file" value="$(arg result_file)"/>
    <arg name="output" value="screen"/>
  </include>

  <include file="$(find hdif)/launch/hdif.launch">
    <arg name="robot" value="$(arg robot)"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="baseline" value="$(arg baseline)"/>
    <arg name="resolution" value="$(arg resolution)"/>
    <arg name="lethal_height" value="$(arg lethal_height)"/>
    <arg name="target_speed" value="$(arg target_speed)"/>
    <arg name="output" value="$(arg output)"/>
  </include>
</launch>
