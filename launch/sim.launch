<!-- The simulated proving ground alone: sim_node owns /clock (use_sim_time is set here).
     roslaunch hdif sim.launch course:=red robot:=atv real_time_factor:=1.0 -->
<launch>
  <arg name="course" default="grass_patch" doc="config/courses/NAME.yaml or a path"/>
  <arg name="robot" default="atv"/>
  <arg name="seed" default="-1" doc="-1: the course's own seed"/>
  <arg name="real_time_factor" default="1.0" doc="1 real time, 2 twice as fast, 0 as fast as possible"/>
  <arg name="pace_to_controller" default="false" doc="lock-step: wait for a command each control period"/>
  <arg name="control_period" default="0.1" doc="s between the commands pace_to_controller waits for"/>
  <arg name="pace_topic" default="" doc="lock-step: after every N-th cloud wait for this topic to carry its stamp"/>
  <arg name="pace_every_n_clouds" default="1"/>
  <arg name="stall_timeout" default="300" doc="wall s without a simulation step before sim_node dumps its threads' stacks, writes its partial result marked stalled and exits (status 75); 0 = off"/>
  <arg name="lidar" default="true"/>
  <arg name="raw_sensors" default="false" doc="raw lidar (points_raw) + rendered camera (camera/*) instead of the coloured points"/>
  <arg name="camera_width" default="320"/>
  <arg name="camera_height" default="240"/>
  <arg name="exit_when_done" default="false"/>
  <arg name="max_time" default="0" doc="simulated seconds, 0 = until the course ends"/>
  <arg name="stack_name" default="ros"/>
  <arg name="result_file" default=""/>
  <arg name="output" default="screen"/>
  <arg name="presize_windows" default="false" doc="the world's window mappings sized for the lidar's largest box and resident from the start (flat RSS, about 4 x 43 MB for the ATV); false: sized as the windows come"/>
  <arg name="malloc_mmap_threshold" default="0" doc="bytes; &gt; 0: glibc allocations this large are mmapped and returned to the system when freed (a fixed threshold; it costs page faults: a third more CPU in this node); 0: glibc's dynamic default"/>

  <param name="/use_sim_time" value="true"/>
  <node pkg="hdif" type="sim_node" name="sim_node" output="$(arg output)" required="$(arg exit_when_done)">
    <env if="$(eval int(arg('malloc_mmap_threshold')) > 0)" name="MALLOC_MMAP_THRESHOLD_" value="$(arg malloc_mmap_threshold)"/>
    <!-- tile generation: single-threaded BLAS is several times faster on a busy machine -->
    <env name="OPENBLAS_NUM_THREADS" value="1"/>
    <param name="course" value="$(arg course)"/>
    <param name="robot" value="$(arg robot)"/>
    <param name="seed" value="$(arg seed)" unless="$(eval arg('seed') == -1)"/>
    <param name="real_time_factor" value="$(arg real_time_factor)"/>
    <param name="pace_to_controller" value="$(arg pace_to_controller)"/>
    <param name="control_period" value="$(arg control_period)"/>
    <param name="pace_topic" value="$(arg pace_topic)"/>
    <param name="pace_every_n_clouds" value="$(arg pace_every_n_clouds)"/>
    <param name="stall_timeout" value="$(arg stall_timeout)"/>
    <param name="lidar" value="$(arg lidar)"/>
    <param name="raw_sensors" value="$(arg raw_sensors)"/>
    <param name="camera_width" value="$(arg camera_width)"/>
    <param name="camera_height" value="$(arg camera_height)"/>
    <param name="exit_when_done" value="$(arg exit_when_done)"/>
    <param name="max_time" value="$(arg max_time)"/>
    <param name="stack_name" value="$(arg stack_name)"/>
    <param name="result_file" value="$(arg result_file)"/>
    <param name="presize_windows" value="$(arg presize_windows)"/>
  </node>
</launch>
