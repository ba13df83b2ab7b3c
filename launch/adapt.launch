<!-- The online learner (hdif adapt_node) beside costmap_node: it learns from odom, imu and the costmap
     node's hdif/local_map and announces accepted models on hdif/model_version. To have costmap_node
     swap them in, start it with adapt_topic:=hdif/model_version. Example:
     roslaunch hdif adapt.launch prior_data:=$HOME/data/sim_atv folder:=$HOME/adapt imu:=/imu -->
<launch>
  <arg name="model" default="" doc="starting checkpoint; '': the shipped models/dense_sim_atv (use the one costmap_node runs)"/>
  <arg name="prior_data" doc="shard folder of the prior data set (hdif dataset): train split = the buffer's prior pool, val split = the forgetting check"/>
  <arg name="folder" default="$(env HOME)/.ros/hdif_adapt" doc="accepted versions (v0001/...), the buffer and the learner's state; a restart resumes from it"/>
  <arg name="profile" default="sim_atv" doc="IMU cost profile (name or YAML): the labels' band and window"/>
  <arg name="odom" default="odom"/>
  <arg name="imu" default="imu"/>
  <arg name="local_map" default="hdif/local_map"/>
  <arg name="base_frame" default="base_link"/>
  <arg name="assume_level_imu" default="false" doc="no tf base_frame &lt;- IMU frame: use the IMU's own z (else drop the samples)"/>
  <arg name="delay_m" default="0.5" doc="m of travel a sample waits before its patch is cut from the local map"/>
  <arg name="every_new" default="256" doc="new training samples between fine-tuning rounds"/>
  <arg name="steps" default="20" doc="optimisation steps per round"/>
  <arg name="lr" default="3e-5" doc="fine-tuning learning rate, 1e-5 .. 1e-4"/>
  <arg name="steps_per_minute" default="60" doc="CPU budget: at most this many steps a minute (one thread)"/>
  <arg name="tolerance" default="0.002" doc="the most a candidate's prior-validation MSE may exceed the starting model's"/>
  <arg name="seed" default="0"/>
  <arg name="config" default="" doc="YAML of further learner settings under learner: (hdif.online.learner.LearnerConfig keys)"/>
  <arg name="output" default="screen"/>

  <node pkg="hdif" type="adapt_node" name="adapt_node" output="$(arg output)" required="false">
    <param name="model" value="$(arg model)"/>
    <param name="prior_data" value="$(arg prior_data)"/>
    <param name="folder" value="$(arg folder)"/>
    <param name="profile" value="$(arg profile)"/>
    <param name="base_frame" value="$(arg base_frame)"/>
    <param name="assume_level_imu" value="$(arg assume_level_imu)"/>
    <param name="delay_m" value="$(arg delay_m)"/>
    <rosparam if="$(eval config != '')" command="load" file="$(arg config)"/>
    <rosparam subst_value="true">
      learner:
        every_new: $(arg every_new)
        steps: $(arg steps)
        lr: $(arg lr)
        steps_per_minute: $(arg steps_per_minute)
        tolerance: $(arg tolerance)
        seed: $(arg seed)
    </rosparam>
    <remap from="odom" to="$(arg odom)"/>
    <remap from="imu" to="$(arg imu)"/>
    <remap from="hdif/local_map" to="$(arg local_map)"/>
  </node>
</launch>
