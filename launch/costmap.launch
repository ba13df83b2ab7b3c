<!-- The learned costmap node alone. Example:
     roslaunch hdif costmap.launch model:=$HOME/models/atv points:=/lidar/colored odom:=/odometry -->
<launch>
  <arg name="points" default="points"/>
  <arg name="odom" default="odom"/>
  <arg name="model" default="" doc="checkpoint path (x, x.json or x.safetensors); '': the shipped models/dense_sim_atv (WARN)"/>
  <arg name="local_map_only" default="false" doc="publish the local map without a model"/>
  <arg name="method" default="" doc="dense | patch; '': the model's (dense for a dense model, else patch)"/>
  <arg name="precision" default="" doc="dense trunk: fp32 | bf16 | int8 (needs the model's .int8.json, hdif quantize); '': the config's (bf16 where the CPU has it, else fp32)"/>
  <arg name="rate" default="10.0"/>
  <arg name="sync_every_n_clouds" default="0" doc="0: on the timer; N: publish after every N-th cloud"/>
  <arg name="speeds" default="[3.0, 5.0, 7.0, 10.0]"/>
  <arg name="map_frame" default="odom"/>
  <arg name="resolution" default="" doc="local map cell [m]; '': the model's training map cell from its checkpoint (sim: 0.05); set: overrides the model (WARN if it disagrees)"/>
  <arg name="far_view" default="false" doc="lengthen the map to far_view_speed x far_view_horizon ahead (false: the paper's 12 m map)"/>
  <arg name="far_view_speed" default="3.5" doc="m/s, with far_view: the speed the map must look ahead for"/>
  <arg name="far_view_horizon" default="5.0" doc="s, with far_view: the planner's horizon"/>
  <arg name="fill_radius" default="0.0" doc="m; fill empty cells from observed ones this near, publish confidence (0: off, the paper's map)"/>
  <arg name="fill_min_confidence" default="0.01" doc="least observed share of the neighbourhood to fill a cell"/>
  <arg name="fill_from" default="6.0" doc="m; fill only cells at least this far ahead (the near field stays as observed)"/>
  <arg name="config" default="$(find hdif)/config/costmap.yaml"/>
  <arg name="overrides" default="" doc="YAML loaded into the node's namespace after config (experiments: costmap settings)"/>
  <arg name="odom_wait" default="" doc="wall s to wait for odometry at a cloud's stamp ('': config's; lock-step: longer)"/>
  <arg name="tf_timeout" default="" doc="wall s to wait for a cloud's transform ('': config's)"/>
  <arg name="adapt_topic" default="" doc="hdif/ModelVersion topic of online-learned models to swap in (adapt.launch's hdif/model_version); '': off, the model above runs throughout"/>
  <arg name="adapt_probation" default="5" doc="with adapt_topic: costmaps after a swap that roll it back when non-finite or off by the bound"/>
  <arg name="adapt_max_mean_shift" default="0.15" doc="with adapt_topic: the most the mean known cost may move during probation"/>
  <arg name="output" default="screen"/>
  <arg name="malloc_mmap_threshold" default="0" doc="bytes; &gt; 0: glibc allocations this large are mmapped and returned to the system when freed (a fixed threshold; it costs page faults: a third more CPU in this node); 0: glibc's dynamic default"/>

  <node pkg="hdif" type="costmap_node" name="costmap_node" output="$(arg output)" required="false">
    <env if="$(eval int(arg('malloc_mmap_threshold')) > 0)" name="MALLOC_MMAP_THRESHOLD_" value="$(arg malloc_mmap_threshold)"/>
    <rosparam command="load" file="$(arg config)"/>
    <param name="model" value="$(arg model)"/>
    <param name="local_map_only" value="$(arg local_map_only)"/>
    <param if="$(eval method != '')" name="method" value="$(arg method)"/>
    <param if="$(eval precision != '')" name="precision" value="$(arg precision)"/>
    <param name="rate" value="$(arg rate)"/>
    <param name="sync_every_n_clouds" value="$(arg sync_every_n_clouds)"/>
    <param name="map_frame" value="$(arg map_frame)"/>
    <!-- Only when given: unset, costmap_node maps at the checkpoint's resolution. -->
    <param if="$(eval resolution != '')" name="map/resolution" value="$(arg resolution)"/>
    <rosparam param="speeds" subst_value="true">$(arg speeds)</rosparam>
    <!-- rosparam, not param: roslaunch applies a node's <param>s after all its <rosparam>s, and the
         overrides below must win over these too. -->
    <rosparam subst_value="true">
      far_view: $(arg far_view)
      far_view_speed: $(arg far_view_speed)
      far_view_horizon: $(arg far_view_horizon)
      fill_radius: $(arg fill_radius)
      fill_min_confidence: $(arg fill_min_confidence)
      fill_from: $(arg fill_from)
    </rosparam>
    <rosparam if="$(eval adapt_topic != '')" subst_value="true">
      adapt_topic: $(arg adapt_topic)
      adapt_probation: $(arg adapt_probation)
      adapt_max_mean_shift: $(arg adapt_max_mean_shift)
    </rosparam>
    <rosparam if="$(eval odom_wait != '')" subst_value="true">odom_wait: $(arg odom_wait)</rosparam>
    <rosparam if="$(eval tf_timeout != '')" subst_value="true">tf_timeout: $(arg tf_timeout)</rosparam>
    <rosparam if="$(eval overrides != '')" command="load" file="$(arg overrides)"/>
    <remap from="points" to="$(arg points)"/>
    <remap from="odom" to="$(arg odom)"/>
  </node>
</launch>
