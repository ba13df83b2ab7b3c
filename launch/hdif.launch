<!-- hdif on a robot: a nodelet manager with the MPPI controller, and the learned costmap node.
     Examples:
       roslaunch hdif hdif.launch robot:=atv model:=$HOME/models/atv points:=/lidar/colored odom:=/odometry
       roslaunch hdif hdif.launch robot:=warthog baseline:=true        (lethal height only, no model)
       roslaunch hdif hdif.launch with_costmap:=false                  (bring your own hdif/costmap)
     In baseline mode the costmap node only builds the local map and the controller plans on it
     (its height layers give the lethal layer; the learned layer is off), so no model is needed. -->
<launch>
  <arg name="robot" default="atv" doc="config/robots/ROBOT.yaml"/>
  <arg name="model" default="" doc="cost model checkpoint for costmap_node (x, x.json or x.safetensors); '': the shipped models/dense_sim_atv (WARN)"/>
  <arg name="baseline" default="false" doc="true: the paper's baseline (learned layer off)"/>
  <arg name="with_costmap" default="true" doc="start costmap_node (false: hdif/costmap comes from elsewhere)"/>
  <arg name="manager" default="hdif_manager"/>
  <arg name="start_manager" default="true" doc="false: load into an already running manager named MANAGER"/>
  <arg name="config" default="$(find hdif)/config/hdif.yaml"/>
  <arg name="points" default="points"/>
  <arg name="odom" default="odom"/>
  <arg name="goal" default="goal"/>
  <arg name="waypoints" default="waypoints"/>
  <arg name="external_costmap" default="external_costmap"/>
  <arg name="cmd_vel" default="cmd_vel"/>
  <arg name="ackermann_cmd" default="hdif/ackermann_cmd"/>
  <arg name="resolution" default="" doc="local map cell [m]; '': the model's training map cell from its checkpoint (sim: 0.05); set: overrides the model (WARN if it disagrees)"/>
  <arg name="costmap_rate" default="10.0"/>
  <arg name="costmap_sync_every_n_clouds" default="0" doc="0: costmap on a timer (costmap_rate); N: after every N-th cloud (lock-step simulation)"/>
  <arg name="overrides" default="" doc="YAML over config (same layout), e.g. MPPI weights for an experiment"/>
  <arg name="method" default="" doc="costmap inference path: dense | patch (the paper's); '': the model's (dense for a dense model)"/>
  <arg name="lethal_height" default="0.5" doc="m; the paper: 0.5 on long courses, 1.5 short-scale"/>
  <arg name="target_speed" default="3.5"/>
  <arg name="far_view" default="false" doc="costmap reaches target_speed x far_view_horizon ahead (false: the paper's 12 m map)"/>
  <arg name="far_view_horizon" default="5.0" doc="s, with far_view"/>
  <arg name="fill_radius" default="0.0" doc="m; costmap_node fills sparse cells and publishes confidence (0: off); 0.3 with far_view"/>
  <arg name="rviz" default="false" doc="start rviz with config/rviz/hdif.rviz (apt install rviz)"/>
  <arg name="costmap_overrides" default="" doc="YAML loaded into costmap_node's namespace after config/costmap.yaml"/>
  <arg name="costmap_odom_wait" default="" doc="costmap_node ~odom_wait ('': config/costmap.yaml's)"/>
  <arg name="costmap_tf_timeout" default="" doc="costmap_node ~tf_timeout ('': config/costmap.yaml's)"/>
  <arg name="lockstep_odom_wait" default="0" doc="controller: wall s a tick waits for odometry at its stamp (lock-step simulation)"/>
  <arg name="solve_deadline" default="" doc="controller: control periods a solve may take before K shrinks (0: never; '': config/hdif.yaml's)"/>
  <arg name="output" default="screen"/>
  <arg name="malloc_mmap_threshold" default="33554432" doc="bytes; &gt; 0: glibc allocations this large are mmapped and returned to the system when freed (a fixed threshold; 131072 gives every costmap's blocks their own mappings: RSS swings with the blocks alive, and page faults); 0: glibc's dynamic default. With the next two the manager's heap keeps what it freed and reuses it for the next costmap"/>
  <arg name="malloc_trim_threshold" default="268435456" doc="bytes; &gt; 0: glibc returns the heap's free top to the system only above this (MALLOC_TRIM_THRESHOLD_); 0: glibc's default"/>
  <arg name="malloc_arena_max" default="1" doc="&gt; 0: at most this many glibc arenas (MALLOC_ARENA_MAX; 1: every thread allocates from the one heap, so a block one thread frees serves the next costmap whichever thread decodes it); 0: glibc's default (8 per core)"/>

  <node if="$(arg start_manager)" pkg="nodelet" type="nodelet" name="$(arg manager)" args="manager"
        output="$(arg output)">
    <env if="$(eval int(arg('malloc_mmap_threshold')) > 0)" name="MALLOC_MMAP_THRESHOLD_" value="$(arg malloc_mmap_threshold)"/>
    <env if="$(eval int(arg('malloc_trim_threshold')) > 0)" name="MALLOC_TRIM_THRESHOLD_" value="$(arg malloc_trim_threshold)"/>
    <env if="$(eval int(arg('malloc_arena_max')) > 0)" name="MALLOC_ARENA_MAX" value="$(arg malloc_arena_max)"/>
    <param name="num_worker_threads" value="4"/>
  </node>

  <include file="$(find hdif)/launch/controller.launch">
    <arg name="manager" value="$(arg manager)"/>
    <arg name="robot" value="$(arg robot)"/>
    <arg name="config" value="$(arg config)"/>
    <arg name="baseline" value="$(arg baseline)"/>
    <arg name="costmap" value="hdif/local_map" if="$(arg baseline)"/>
    <arg name="odom" value="$(arg odom)"/>
    <arg name="goal" value="$(arg goal)"/>
    <arg name="waypoints" value="$(arg waypoints)"/>
    <arg name="external_costmap" value="$(arg external_costmap)"/>
    <arg name="cmd_vel" value="$(arg cmd_vel)"/>
    <arg name="ackermann_cmd" value="$(arg ackermann_cmd)"/>
    <arg name="lethal_height" value="$(arg lethal_height)"/>
    <arg name="target_speed" value="$(arg target_speed)"/>
    <arg name="overrides" value="$(arg overrides)"/>
    <arg name="lockstep_odom_wait" value="$(arg lockstep_odom_wait)"/>
    <arg name="solve_deadline" value="$(arg solve_deadline)"/>
    <arg name="output" value="$(arg output)"/>
  </include>

  <include if="$(arg with_costmap)" file="$(find hdif)/launch/costmap.launch">
    <arg name="points" value="$(arg points)"/>
    <arg name="odom" value="$(arg odom)"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="local_map_only" value="$(arg baseline)"/>
    <arg name="resolution" value="$(arg resolution)"/>
    <arg name="rate" value="$(arg costmap_rate)"/>
    <arg name="sync_every_n_clouds" value="$(arg costmap_sync_every_n_clouds)"/>
    <arg name="method" value="$(arg method)"/>
    <arg name="overrides" value="$(arg costmap_overrides)"/>
    <arg name="odom_wait" value="$(arg costmap_odom_wait)"/>
    <arg name="tf_timeout" value="$(arg costmap_tf_timeout)"/>
    <arg name="far_view" value="$(arg far_view)"/>
    <arg name="far_view_speed" value="$(arg target_speed)"/>
    <arg name="far_view_horizon" value="$(arg far_view_horizon)"/>
    <arg name="fill_radius" value="$(arg fill_radius)"/>
    <arg name="output" value="$(arg output)"/>
  </include>

  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz" args="-d $(find hdif)/config/rviz/hdif.rviz"/>
</launch>
