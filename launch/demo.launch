<!-- The closed loop on the simulated proving ground: sim_node (owns /clock) + the hdif stack
     (costmap_node + MPPI nodelet). Headless. `make demo` and `hdif experiment` run it.
     roslaunch hdif demo.launch model:=$(rospack find hdif)/models/dense_sim_atv course:=grass_patch
     roslaunch hdif demo.launch baseline:=true course:=grass_patch
     lockstep (default): the simulator waits for every command and for the fused costmap of every
     N-th cloud, so the run is the same on a slow or busy machine and goes as fast as the CPU allows;
     lockstep:=false runs against the wall clock at real_time_factor.
     raw_sensors:=true: the simulator publishes its raw lidar scan and a rendered camera, and
     hdif/ColorizeCloud makes the coloured cloud from them (docs/colorize.md). -->
<launch>
  <arg name="course" default="grass_patch"/>
  <arg name="robot" default="atv"/>
  <arg name="seed" default="-1"/>
  <arg name="model" default=""/>
  <arg name="baseline" default="false"/>
  <arg name="lockstep" default="true"/>
  <arg name="costmap_every_n_clouds" default="2" doc="lockstep: a costmap every N clouds (lidar 10 Hz: 2 = 5 Hz)"/>
  <arg name="real_time_factor" default="0.5" doc="without lockstep: the 2-core CPU keeps up with inference at 0.5"/>
  <arg name="max_time" default="0" doc="simulated seconds, 0 = until the course ends"/>
  <arg name="exit_when_done" default="true"/>
  <arg name="result_file" default=""/>
  <arg name="resolution" default="0.05" doc="the simulated lidar's data is mapped at 5 cm (docs/dataset.md)"/>
  <arg name="lethal_height" default="1.5" doc="the paper's short-scale runs; 0.5 on the long courses"/>
  <arg name="target_speed" default="3.5"/>
  <arg name="method" default="dense" doc="costmap inference: dense | patch"/>
  <arg name="overrides" default="" doc="YAML over config/hdif.yaml (experiments)"/>
  <arg name="costmap_overrides" default="" doc="YAML into costmap_node's namespace after config/costmap.yaml (experiments)"/>
  <arg name="far_view" default="false" doc="costmap reaches target_speed x far_view_horizon ahead (docs/costmap.md)"/>
  <arg name="far_view_horizon" default="5.0" doc="s, with far_view"/>
  <arg name="fill_radius" default="0.0" doc="m; fill sparse map cells, publish confidence (0: off; 0.3 with far_view)"/>
  <arg name="output" default="log"/>
  <arg name="raw_sensors" default="false" doc="raw lidar + rendered camera, colourised by hdif/ColorizeCloud"/>
  <arg name="sim_stall_timeout" default="300" doc="sim_node's ~stall_timeout: wall s without a simulation step before it dumps its threads' stacks, writes its partial result marked stalled and exits; 0 = off"/>
  <arg name="sim_presize_windows" default="false" doc="sim_node's ~presize_windows: window mappings sized for the lidar's largest box at the start (the soak sets it)"/>
  <arg name="rviz" default="false" doc="start rviz with config/rviz/hdif.rviz"/>
  <arg name="occlusion_splat" default="flat" doc="with raw_sensors: the colouriser's flat | sloped footprints"/>

  <include file="$(find hdif)/launch/sim.launch">
    <arg name="course" value="$(arg course)"/>
    <arg name="robot" value="$(arg robot)"/>
    <arg name="seed" value="$(arg seed)"/>
    <arg name="real_time_factor" value="$(arg real_time_factor)" unless="$(arg lockstep)"/>
    <arg name="real_time_factor" value="0" if="$(arg lockstep)"/>
    <arg name="pace_to_controller" value="$(arg lockstep)"/>
    <arg name="control_period" value="0.05"/>
    <arg name="pace_topic" value="hdif/fused_costmap" if="$(arg lockstep)"/>
    <arg name="pace_every_n_clouds" value="$(arg costmap_every_n_clouds)"/>
    <arg name="stall_timeout" value="$(arg sim_stall_timeout)"/>
    <arg name="max_time" value="$(arg max_time)"/>
    <arg name="exit_when_done" value="$(arg exit_when_done)"/>
    <arg name="stack_name" value="baseline" if="$(arg baseline)"/>
    <arg name="stack_name" value="hdif" unless="$(arg baseline)"/>
    <arg name="result_file" value="$(arg result_file)"/>
    <arg name="raw_sensors" value="$(arg raw_sensors)"/>
    <arg name="presize_windows" value="$(arg sim_presize_windows)"/>
    <arg name="output" value="screen"/>
  </include>

  <include if="$(arg raw_sensors)" file="$(find hdif)/launch/colorize.launch">
    <arg name="output" value="$(arg output)"/>
    <arg name="occlusion_splat" value="$(arg occlusion_splat)"/>
    <!-- Lock-step: a cloud waits for its image however loaded the machine (the simulator waits too). -->
    <arg name="image_wait" value="2.0" if="$(arg lockstep)"/>
  </include>

  <include file="$(find hdif)/launch/hdif.launch">
    <arg name="robot" value="$(arg robot)"/>
    <arg name="model" value="$(arg model)"/>
    <arg name="baseline" value="$(arg baseline)"/>
    <arg name="resolution" value="$(arg resolution)"/>
    <arg name="lethal_height" value="$(arg lethal_height)"/>
    <arg name="target_speed" value="$(arg target_speed)"/>
    <arg name="costmap_sync_every_n_clouds" value="$(arg costmap_every_n_clouds)" if="$(arg lockstep)"/>
    <arg name="method" value="$(arg method)"/>
    <arg name="overrides" value="$(arg overrides)"/>
    <arg name="costmap_overrides" value="$(arg costmap_overrides)"/>
    <!-- Lock-step: waiting costs nothing (the simulator waits too), so the nodes wait for their
         inputs of a step rather than go on without them (a wait given up is a different run). -->
    <arg name="lockstep_odom_wait" value="1.0" if="$(arg lockstep)"/>
    <arg name="costmap_odom_wait" value="2.0" if="$(arg lockstep)"/>
    <arg name="costmap_tf_timeout" value="2.0" if="$(arg lockstep)"/>
    <!-- ... and the controller never shrinks its samples for a slow solve: the deadline measures
         wall time, so under load it would make the plans depend on the machine's load. In lock-step
         the simulator waits for the command, so a slow solve cannot delay a stop in simulated time. -->
    <arg name="solve_deadline" value="0" if="$(arg lockstep)"/>
    <arg name="far_view" value="$(arg far_view)"/>
    <arg name="far_view_horizon" value="$(arg far_view_horizon)"/>
    <arg name="fill_radius" value="$(arg fill_radius)"/>
    <arg name="output" value="$(arg output)"/>
    <arg name="rviz" value="$(arg rviz)"/>
  </include>
</launch>
