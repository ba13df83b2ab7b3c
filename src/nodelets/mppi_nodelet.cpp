// hdif/MppiController: fuses the learned costmap with the lethal-height layer (and an optional
// external occupancy grid) and drives to a goal with MPPI over the bicycle model (docs/design.md).
// Topics, parameters, frames and the watchdog are documented in docs/nodelet.md. This file is the
// ROS plumbing (subscriptions, locks, threads, tf, publishers); the rules it applies are the glue's
// (include/hdif/ros/mppi_*.hpp), which gtests pin without a ROS master.
//
// Threads, so that nothing slow sits in front of a command:
//  - costmap / local map / external / odom / goal callbacks run on the manager's multi-threaded
//    queue; the costmap callback does the fusion and lays out the cost volume (tens of ms on a
//    600 x 600 map) and hands the result over as an immutable shared_ptr;
//  - the control timer has its own callback queue and spinner thread: watchdog, state, solve,
//    command, then the plan; it never waits for a costmap to be fused;
//  - a watchdog timer has a queue and thread of its own too: a solve that overruns the control
//    period cannot delay the stop when the costmap or odometry goes stale (it publishes the zero
//    command itself), and solves longer than ~solve_deadline periods shrink the samples K;
//  - a visualisation thread turns a throttled snapshot of some rollouts into a MarkerArray, so
//    building and serialising markers for rviz never delays the next control step.
#include <actionlib/server/action_server.h>
#include <diagnostic_msgs/DiagnosticArray.h>
#include <diagnostic_msgs/DiagnosticStatus.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <dynamic_reconfigure/server.h>
#include <geometry_msgs/PoseStamped.h>
#include <geometry_msgs/Twist.h>
#include <hdif/AckermannDriveStamped.h>
#include <hdif/GridMap.h>
#include <hdif/MppiControllerConfig.h>
#include <move_base_msgs/MoveBaseAction.h>
#include <nav_msgs/OccupancyGrid.h>
#include <nav_msgs/Odometry.h>
#include <nav_msgs/Path.h>
#include <nodelet/nodelet.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <tf2/exceptions.h>
#include <tf2_geometry_msgs/tf2_geometry_msgs.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>
#include <visualization_msgs/MarkerArray.h>

#include <atomic>
#include <boost/make_shared.hpp>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <hdif/mppi.hpp>
#include <hdif/ros/goal_action.hpp>
#include <hdif/ros/grid_map_conversions.hpp>
#include <hdif/ros/mppi_glue.hpp>
#include <hdif/ros/mppi_inputs.hpp>
#include <hdif/ros/mppi_messages.hpp>
#include <hdif/ros/mppi_params.hpp>
#include <hdif/ros/mppi_watchdog.hpp>
#include <map>
#include <memory>
#include <mutex>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <thread>
#include <vector>

namespace hdif {

namespace {

using diagnostic_msgs::DiagnosticStatus;
using glue::Verdict;
using MoveBaseServer = actionlib::ActionServer<move_base_msgs::MoveBaseAction>;

// A timer with a callback queue and a spinner thread of its own (the control loop, the watchdog).
struct TimerThread {
  ros::CallbackQueue queue;
  std::unique_ptr<ros::AsyncSpinner> spinner;
  ros::Timer timer;

  template <class T>
  void start(const ros::NodeHandle& base, double period, void (T::*callback)(const ros::TimerEvent&), T* object) {
    ros::NodeHandle nh(base);
    nh.setCallbackQueue(&queue);
    timer = nh.createTimer(ros::Duration(period), callback, object);
    spinner = std::make_unique<ros::AsyncSpinner>(1, &queue);
    spinner->start();
  }
  void stop() {
    if (spinner) spinner->stop();
    timer.stop();
  }
};

// Zero speed with the steering held where it is (a stop is not a reason to jerk the wheel).
Control stopCommand(const Control& last) {
  Control u;
  u.v_des = 0.0;
  u.delta_des = std::isfinite(last.delta_des) ? last.delta_des : 0.0;
  return u;
}

}  // namespace

class MppiControllerNodelet : public nodelet::Nodelet {
 public:
  ~MppiControllerNodelet() override {
    watchdog_.stop();
    control_.stop();
    action_server_.reset();  // after the control thread (it ends goals); no goal callbacks after this
    {
      std::lock_guard<std::mutex> lock(vis_.mutex);
      vis_.quit = true;
    }
    vis_.cv.notify_all();
    if (vis_.thread.joinable()) vis_.thread.join();
  }

 private:
  // ---------------------------------------------------------------------------------------------
  // Setup

  void onInit() override {
    ros::NodeHandle& nh = getMTNodeHandle();
    ros::NodeHandle& pnh = getPrivateNodeHandle();
    readStartupParams(pnh);
    loadRobotProfile(pnh);
    action_ = glue::GoalActionTracker(start_.action_stuck_timeout);

    tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, nh, true);

    // Parameters first (the server's first callback fills them), so no input finds them missing.
    reconfigure_ = std::make_unique<dynamic_reconfigure::Server<hdif::MppiControllerConfig>>(reconfigure_mutex_, pnh);
    reconfigure_->setCallback([this](hdif::MppiControllerConfig& c, uint32_t level) { onReconfigure(c, level); });

    subscribe(nh);
    advertise(nh);
    // move_base's action beside the topics (relative name: a namespace works).
    action_server_ = std::make_unique<MoveBaseServer>(
        nh, "move_base", [this](MoveBaseServer::GoalHandle gh) { onActionGoal(gh); },
        [this](MoveBaseServer::GoalHandle gh) { onActionCancel(gh); }, false);
    action_server_->start();

    diagnostics_ = std::make_unique<diagnostic_updater::Updater>(getNodeHandle(), pnh, getName());
    diagnostics_->setHardwareID(start_.base_frame);
    diagnostics_->add("MPPI controller", this, &MppiControllerNodelet::diagnose);

    vis_.thread = std::thread(&MppiControllerNodelet::visualizationLoop, this);

    // The control loop gets its own queue and thread: a costmap being fused on the shared pool
    // must not delay a command (or a watchdog stop). The watchdog: its own queue and thread, at
    // the control rate but at least 20 Hz.
    const double period = 1.0 / start_.control_rate;
    control_.start(getNodeHandle(), period, &MppiControllerNodelet::onControl, this);
    watchdog_.start(getNodeHandle(), std::min(period, 0.05), &MppiControllerNodelet::onWatchdog, this);
    NODELET_INFO_STREAM("MppiController: " << start_.control_rate << " Hz, wheelbase " << vehicle_.wheelbase
                                           << " m, max speed " << vehicle_.v_max << " m/s, lethal source "
                                           << start_.lethal_source_name);
  }

  void readStartupParams(ros::NodeHandle& pnh) {
    glue::StartupParams& s = start_;
    s.control_rate = pnh.param("control_rate", s.control_rate);
    s.threads = pnh.param("threads", s.threads);
    s.seed = pnh.param("seed", s.seed);
    s.lockstep_odom_wait = pnh.param("lockstep_odom_wait", s.lockstep_odom_wait);
    s.rollouts_rate = pnh.param("rollouts_rate", s.rollouts_rate);
    s.rollouts_shown = pnh.param("rollouts_shown", s.rollouts_shown);
    s.steering_min_speed = pnh.param("steering_min_speed", s.steering_min_speed);
    s.base_frame = pnh.param<std::string>("base_frame", s.base_frame);
    s.publish_speed_layers = pnh.param("publish_speed_layers", s.publish_speed_layers);
    s.solve_deadline = pnh.param("solve_deadline", s.solve_deadline);
    s.lethal_source_name = pnh.param<std::string>("lethal_source", s.lethal_source_name);
    s.simple_goal_topic = pnh.param<std::string>("move_base_simple_topic", s.simple_goal_topic);
    s.action_stuck_timeout = pnh.param("action_stuck_timeout", s.action_stuck_timeout);
    for (const std::string& problem : glue::checkStartup(s)) NODELET_ERROR_STREAM("MppiController: " << problem);
  }

  void subscribe(ros::NodeHandle& nh) {
    using Self = MppiControllerNodelet;
    subs_.push_back(nh.subscribe("hdif/costmap", 1, &Self::onCostmap, this));
    subs_.push_back(nh.subscribe("hdif/local_map", 1, &Self::onLocalMap, this));
    subs_.push_back(nh.subscribe("external_costmap", 1, &Self::onExternal, this));
    subs_.push_back(nh.subscribe("odom", 5, &Self::onOdom, this, ros::TransportHints().tcpNoDelay()));
    subs_.push_back(nh.subscribe("goal", 1, &Self::onGoal, this));
    subs_.push_back(nh.subscribe("waypoints", 1, &Self::onWaypoints, this));
    // rviz's "2D Nav Goal" topic, taken like `goal`; "" = not subscribed.
    if (!start_.simple_goal_topic.empty())
      subs_.push_back(nh.subscribe(start_.simple_goal_topic, 1, &Self::onGoal, this));
  }

  void advertise(ros::NodeHandle& nh) {
    pubs_.fused = nh.advertise<hdif::GridMap>("hdif/fused_costmap", 1);
    pubs_.cmd = nh.advertise<geometry_msgs::Twist>("cmd_vel", 1);
    pubs_.ackermann = nh.advertise<hdif::AckermannDriveStamped>("hdif/ackermann_cmd", 1);
    pubs_.plan = nh.advertise<nav_msgs::Path>("hdif/plan", 1);
    pubs_.rollouts = nh.advertise<visualization_msgs::MarkerArray>("hdif/rollouts", 1);
    pubs_.watchdog_diagnostics = nh.advertise<diagnostic_msgs::DiagnosticArray>("/diagnostics", 1);
  }

  // The robot profile (config/robots/<name>.yaml) loaded under ~robot.
  void loadRobotProfile(ros::NodeHandle& pnh) {
    vehicle_ = BicycleParams();
    XmlRpc::XmlRpcValue robot;
    if (!pnh.getParam("robot", robot)) {
      NODELET_WARN(
          "MppiController: no robot profile under ~robot (load config/robots/<name>.yaml "
          "there); using the core's default vehicle");
      return;
    }
    glue::RobotVehicle profile;
    try {
      profile = glue::vehicleFromRobotProfile(robot);
    } catch (const std::invalid_argument& e) {
      NODELET_ERROR_STREAM("MppiController: robot profile rejected (" << e.what()
                                                                      << "); using the core's default vehicle");
      return;
    }
    vehicle_ = profile.vehicle;
    // Footprint inflation: rollouts are checked at the rear-axle point, so lethal cells grow by
    // half the width plus a margin unless the user set a radius.
    if (!pnh.hasParam("lethal_inflation_radius") && profile.width_m > 0.0)
      pnh.setParam("lethal_inflation_radius", 0.5 * profile.width_m + 0.25);
  }

  void onReconfigure(hdif::MppiControllerConfig& config, uint32_t /*level*/) {
    // Check the whole change before taking it: a refused one is handed back to the server as the
    // previous values (so `dynparam get` shows what is in force) and reported in the diagnostics.
    const std::string problem = glue::reconfigureProblem(config, solverContext(), start_.lethal_source);
    std::lock_guard<std::mutex> lock(params_mutex_);
    if (!problem.empty() && have_params_) {
      reconfigure_problem_ = "dynamic_reconfigure change refused (" + problem + "); previous values kept";
      NODELET_ERROR_STREAM("MppiController: " << reconfigure_problem_);
      config = params_;
      return;
    }
    reconfigure_problem_.clear();
    params_ = config;
    solver_dirty_ = true;  // applied at the next control tick (Mppi::retune, or a rebuild)
    have_params_ = true;
  }

  glue::SolverContext solverContext() const {
    glue::SolverContext c;
    c.threads = start_.threads;
    c.seed = static_cast<uint64_t>(start_.seed);
    c.vehicle = vehicle_;
    c.samples_cap = samples_cap_.load();
    return c;
  }

  bool params(hdif::MppiControllerConfig& out) {
    std::lock_guard<std::mutex> lock(params_mutex_);
    out = params_;
    return have_params_;
  }

  // ---------------------------------------------------------------------------------------------
  // Inputs

  void rejectCostmap(const std::string& why) {
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      in_.volume.reset();
      in_.costmap_problem = "costmap rejected: " + why;
      ++in_.costmaps_rejected;
    }
    NODELET_WARN_STREAM_THROTTLE(1.0, "MppiController: costmap rejected: " << why);
  }

  void onCostmap(const hdif::GridMap::ConstPtr& msg) {
    hdif::MppiControllerConfig p;
    if (!params(p)) return;
    const auto t0 = std::chrono::steady_clock::now();
    try {
      Grid costmap = fromMessage(*msg);
      if (costmap.geometry().frame_id.empty()) throw MessageFormatError("costmap has an empty frame_id");
      const glue::CostmapPipelineConfig config = glue::pipelineConfig(p, start_.lethal_source, solverContext());
      hdif::GridMap::ConstPtr local_msg;
      nav_msgs::OccupancyGrid::ConstPtr external_msg;
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        local_msg = in_.local_map_msg;
        external_msg = in_.external_msg;
      }
      std::string local_problem;
      std::unique_ptr<Grid> local_map = localMapFor(*msg, costmap, local_msg, config, p, &local_problem);
      std::string external_note;
      std::unique_ptr<OccupancyGrid> external = externalFor(*msg, costmap, external_msg, p, &external_note);
      glue::FusedCostmap fused =
          glue::fuseCostmap(std::move(costmap), local_map.get(), external.get(), config, local_problem);
      const double fuse_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      storeFused(fused, *msg, external_note, fuse_ms);
      if (fused.infinite_cells > 0)
        NODELET_WARN_STREAM_THROTTLE(
            5.0,
            "MppiController: " << fused.infinite_cells << " learned costmap cells are infinite: planned as lethal");
      if (fused.uncertainty_nonfinite_cells > 0)
        NODELET_WARN_STREAM_THROTTLE(5.0, "MppiController: " << fused.uncertainty_nonfinite_cells
                                                             << " costmap uncertainty cells are not finite: unknown");
      if (pubs_.fused.getNumSubscribers() > 0) publishFused(fused.grid, *msg);
    } catch (const MessageFormatError& e) {
      rejectCostmap(e.what());
    } catch (const std::invalid_argument& e) {  // a configuration the core refused
      rejectCostmap(std::string("configuration: ") + e.what());
    }
  }

  // The local map for the lethal layer, decoded only when the lethal-source rule would use it;
  // null with `problem` set when the one held is too far apart in time or unreadable.
  std::unique_ptr<Grid> localMapFor(const hdif::GridMap& costmap_msg, const Grid& costmap,
                                    const hdif::GridMap::ConstPtr& local_msg, const glue::CostmapPipelineConfig& config,
                                    const hdif::MppiControllerConfig& p, std::string* problem) {
    const LethalConfig& lc = config.lethal;
    if (!local_msg || !glue::lethalWantsLocalMap(config.lethal_source, glue::hasHeightLayers(costmap, lc)))
      return nullptr;
    *problem = glue::localMapSkewProblem((costmap_msg.info.header.stamp - local_msg->info.header.stamp).toSec(),
                                         p.local_map_timeout);
    if (!problem->empty()) return nullptr;
    try {
      return std::make_unique<Grid>(fromMessage(*local_msg, {lc.height_max_layer, lc.ground_layer}));
    } catch (const MessageFormatError& e) {
      *problem = std::string("local map unusable: ") + e.what();
      return nullptr;
    }
  }

  // The external costmap in the costmap's frame; null with `note` set when it is too far apart in
  // time, untransformable or malformed (an ignored external costmap is a note, not a rejection).
  std::unique_ptr<OccupancyGrid> externalFor(const hdif::GridMap& costmap_msg, const Grid& costmap,
                                             const nav_msgs::OccupancyGrid::ConstPtr& external_msg,
                                             const hdif::MppiControllerConfig& p, std::string* note) {
    if (!external_msg) return nullptr;
    *note = glue::externalAgeProblem((costmap_msg.info.header.stamp - external_msg->header.stamp).toSec(),
                                     p.external_timeout);
    if (!note->empty()) return nullptr;
    std::string err;
    geometry_msgs::TransformStamped tf;
    if (!lookup(costmap.geometry().frame_id, external_msg->header.frame_id, tf, err)) {
      *note = "external costmap ignored: " + err;
      return nullptr;
    }
    geometry_msgs::Pose origin;
    tf2::doTransform(external_msg->info.origin, origin, tf);
    try {
      return std::make_unique<OccupancyGrid>(glue::occupancyFromMessage(*external_msg, glue::toPose2D(origin)));
    } catch (const MessageFormatError& e) {
      *note = e.what();
      return nullptr;
    }
  }

  void storeFused(const glue::FusedCostmap& fused, const hdif::GridMap& msg, const std::string& external_note,
                  double fuse_ms) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    in_.volume = fused.volume;
    in_.costmap_received = true;
    in_.costmap_stamp = msg.info.header.stamp.toSec();
    in_.costmap_frame = msg.info.header.frame_id;
    in_.costmap_problem.clear();
    in_.lethal_from = fused.lethal_from;
    in_.lethal_note = fused.note;
    in_.external_note = external_note;
    in_.fuse_ms = fuse_ms;
    in_.infinite_cells = fused.infinite_cells;
    in_.uncertain_cells = fused.uncertain_cells;
    in_.uncertainty_nonfinite_cells = fused.uncertainty_nonfinite_cells;
    ++in_.costmaps_used;
  }

  void publishFused(const Grid& fused, const hdif::GridMap& in) {
    hdif::GridMapPtr out = boost::make_shared<hdif::GridMap>();
    toMessage(fused, *out, glue::fusedLayersToPublish(fused, start_.publish_speed_layers), {"fused"});
    out->info.header = in.info.header;
    out->info.pose.position.z = in.info.pose.position.z;
    pubs_.fused.publish(out);
  }

  void onLocalMap(const hdif::GridMap::ConstPtr& msg) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    in_.local_map_msg = msg;  // decoded lazily, only when a costmap needs it
  }

  void onExternal(const nav_msgs::OccupancyGrid::ConstPtr& msg) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    in_.external_msg = msg;
  }

  void onOdom(const nav_msgs::Odometry::ConstPtr& msg) {
    const std::string problem = glue::odometryProblem(*msg);
    const bool normalised = problem.empty() && glue::quaternionNormalised(msg->pose.pose.orientation);
    const std::string child_note = glue::odomChildNote(glue::normalizeFrameId(msg->child_frame_id), start_.base_frame);
    std::lock_guard<std::mutex> lock(input_mutex_);
    in_.odom_received = true;
    in_.odom_problem = problem;
    if (problem.empty()) {
      in_.odom = msg;
      if (normalised) ++in_.odom_normalised;
      in_.odom_child_note = child_note;
    } else {
      ++in_.odom_rejected;
    }
  }

  // Returns the new goal's version.
  uint64_t setGoalPoses(std::vector<geometry_msgs::PoseStamped> poses, const std::string& problem) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    in_.goal_poses = problem.empty() ? std::move(poses) : std::vector<geometry_msgs::PoseStamped>();
    in_.goal_problem = problem;
    in_.goal_next = 0;
    in_.goal_reached = false;
    return ++in_.goal_version;
  }

  void onGoal(const geometry_msgs::PoseStamped::ConstPtr& msg) {
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      if (glue::goalKeepsWaypoints(in_.goal_poses, in_.goal_problem, *msg)) return;
    }
    setGoalPoses({*msg}, glue::poseProblem(*msg, "goal"));
  }

  // An empty path cancels the goal.
  void onWaypoints(const nav_msgs::Path::ConstPtr& msg) {
    std::string problem;
    std::vector<geometry_msgs::PoseStamped> poses = glue::waypointPoses(*msg, &problem);
    setGoalPoses(std::move(poses), problem);
  }

  // target <- source at the latest common time; identity for the same frame.
  bool lookup(const std::string& target_id, const std::string& source_id, geometry_msgs::TransformStamped& tf,
              std::string& err) {
    const std::string target = glue::normalizeFrameId(target_id), source = glue::normalizeFrameId(source_id);
    if (target.empty() || source.empty()) {
      err = "empty frame_id ('" + source_id + "' to '" + target_id + "')";
      return false;
    }
    if (source == target) {
      tf = geometry_msgs::TransformStamped();
      tf.transform.rotation.w = 1.0;
      return true;
    }
    try {
      tf = tf_buffer_.lookupTransform(target, source, ros::Time(0));
      return true;
    } catch (const tf2::TransformException& e) {
      err = "no transform from '" + source + "' to '" + target + "': " + e.what();
      return false;
    }
  }

  // ---------------------------------------------------------------------------------------------
  // move_base action. Callbacks run with the action server's lock held, so action_mutex_ is always
  // taken after it; the control thread ends goals through a handle copied out of action_mutex_.

  void onActionGoal(MoveBaseServer::GoalHandle gh) {
    std::lock_guard<std::mutex> lock(action_mutex_);
    if (action_.active()) action_goal_.setCanceled(move_base_msgs::MoveBaseResult(), "preempted by a new goal");
    action_.clear();
    gh.setAccepted();
    const std::string problem = glue::poseProblem(gh.getGoal()->target_pose, "goal");
    // A refused goal stops the vehicle as the goal topic's would (the diagnostic says why).
    const uint64_t version = setGoalPoses({gh.getGoal()->target_pose}, problem);
    if (!problem.empty()) {
      gh.setAborted(move_base_msgs::MoveBaseResult(), "stopped: " + problem);
      return;
    }
    action_goal_ = gh;
    action_.start(version, ros::Time::now().toSec());
  }

  void onActionCancel(MoveBaseServer::GoalHandle gh) {
    std::lock_guard<std::mutex> lock(action_mutex_);
    if (!action_.active() || !(gh == action_goal_)) return;  // ended already
    action_.clear();
    {
      // The zero command now, not after the solve in progress (whose command is then not sent).
      std::lock_guard<std::mutex> command_lock(command_mutex_);
      setGoalPoses({}, "");
      publishCommandLocked(stopCommand(last_command_), ros::Time::now());
    }
    gh.setCanceled(move_base_msgs::MoveBaseResult(), "cancelled: stopped");
  }

  // After every control step: end the action goal if the step's verdict does, else feedback.
  void updateAction(const ros::Time& now) {
    MoveBaseServer::GoalHandle gh;
    glue::ActionUpdate u;
    {
      std::lock_guard<std::mutex> lock(action_mutex_);
      if (!action_.active()) return;
      uint64_t current;
      {
        std::lock_guard<std::mutex> input_lock(input_mutex_);
        current = in_.goal_version;
      }
      u = action_.update(glue::stepOutcome(ctl_.verdict.key), ctl_.verdict.message, ctl_.step_goal_version, current,
                         now.toSec());
      gh = action_goal_;
    }
    // A goal cancelled or preempted since the lock was released ends once only: actionlib refuses
    // (and logs) a second terminal state.
    std::string to_go;
    if (std::isfinite(ctl_.distance_to_go)) {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "; %.1f m to go", ctl_.distance_to_go);
      to_go = buf;
    }
    if (u.state == glue::ActionState::kSucceeded) {
      gh.setSucceeded(move_base_msgs::MoveBaseResult(), u.text);
    } else if (u.state == glue::ActionState::kAborted) {
      gh.setAborted(move_base_msgs::MoveBaseResult(), u.text + to_go);
    } else if (ctl_.have_pose) {
      move_base_msgs::MoveBaseFeedback fb;
      fb.base_position = ctl_.last_pose;
      gh.publishFeedback(fb);
    }
  }

  // ---------------------------------------------------------------------------------------------
  // Control

  void rebuildSolver(const hdif::MppiControllerConfig& p) {
    try {
      // Weights, noise, temperature: retuned in place, keeping the warm start; the rest rebuilds.
      if (mppi_ && mppi_->retune(glue::solverConfig(p, solverContext()))) {
        ctl_.solver_problem.clear();
        return;
      }
      mppi_ = std::make_unique<Mppi>(glue::solverConfig(p, solverContext()));
      ctl_.solver_problem.clear();
    } catch (const std::invalid_argument& e) {
      // Keep driving with the previous solver if there is one; say so either way.
      ctl_.solver_problem = std::string("MPPI parameters rejected: ") + e.what();
      NODELET_ERROR_STREAM("MppiController: " << ctl_.solver_problem);
    }
  }

  void publishCommand(const Control& u, const ros::Time& now) {
    std::lock_guard<std::mutex> lock(command_mutex_);  // the watchdog thread publishes too
    publishCommandLocked(u, now);
  }

  // The check and the command under one command_mutex_ (taken before input_mutex_), so a cancel
  // (which clears the goal and sends its stop under the same lock) cannot fall between them.
  bool publishCommandIfGoal(const Control& u, const ros::Time& now) {
    std::lock_guard<std::mutex> lock(command_mutex_);
    {
      std::lock_guard<std::mutex> input_lock(input_mutex_);
      if (in_.goal_poses.empty()) return false;
    }
    publishCommandLocked(u, now);
    return true;
  }

  void publishCommandLocked(const Control& u, const ros::Time& now) {
    pubs_.cmd.publish(boost::make_shared<geometry_msgs::Twist>(glue::toTwist(u, vehicle_.wheelbase)));
    hdif::AckermannDriveStampedPtr a = boost::make_shared<hdif::AckermannDriveStamped>();
    a->header.stamp = now;
    a->header.frame_id = start_.base_frame;
    a->drive = glue::toAckermann(u);
    pubs_.ackermann.publish(a);
    last_command_ = u;
  }

  void stop(const Verdict& why, const ros::Time& now) {
    publishCommand(stopCommand(lastCommand()), now);
    if (mppi_) mppi_->reset();
    ctl_.verdict = why;
  }

  void onControl(const ros::TimerEvent&) {
    const ros::Time now = ros::Time::now();
    const double t = now.toSec();
    if (start_.lockstep_odom_wait > 0.0 && !waitForOdometry(now)) ++odom_waits_given_up_;
    if (ctl_.have_last_tick && t < ctl_.last_tick) {
      // Time went backwards (a looping bag in sim time): the warm start is from another timeline.
      if (mppi_) mppi_->reset();
    }
    const double tick_dt = ctl_.have_last_tick ? t - ctl_.last_tick : 0.0;
    ctl_.last_tick = t;
    ctl_.have_last_tick = true;
    ctl_.model_steering =
        glue::lagSteering(ctl_.model_steering, lastCommand().delta_des, vehicle_.k_delta, tick_dt, vehicle_.delta_max);

    hdif::MppiControllerConfig p;
    bool dirty = false;
    {
      std::lock_guard<std::mutex> lock(params_mutex_);
      p = params_;
      dirty = solver_dirty_ && have_params_;
      solver_dirty_ = false;
    }
    if (dirty) {
      samples_cap_ = 0;  // new settings: measured afresh
      ctl_.samples_cap_note.clear();
      rebuildSolver(p);
    }

    controlStep(p, now);
    updateAction(now);
    if (ctl_.verdict.key != ctl_.published_key) {
      ctl_.published_key = ctl_.verdict.key;
      diagnostics_->force_update();  // a new reason to stop (or to go) is news now, not in a second
    } else {
      diagnostics_->update();
    }
  }

  // Lock-step simulation (the simulator holds /clock until it has this tick's command): odometry
  // stamped at the tick is published before the clock but on its own connection, so it may still
  // be in flight; waiting for it (wall time, bounded) makes the tick's input the same on any load.
  // False when the wait ran out: that tick planned on older odometry, so the run may not repeat
  // (counted in the diagnostics, which the simulator copies into a trial's result).
  bool waitForOdometry(const ros::Time& now) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(start_.lockstep_odom_wait);
    while (ros::ok() && std::chrono::steady_clock::now() < deadline) {
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        if (in_.odom && in_.odom->header.stamp >= now) return true;
      }
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    return false;
  }

  // What one control step plans on, copied out of input_mutex_.
  struct StepSnapshot {
    glue::StepInputs checks;
    nav_msgs::Odometry::ConstPtr odom;
    std::shared_ptr<const CostVolume> volume;
    std::vector<geometry_msgs::PoseStamped> goals;  // the waypoints still to drive to
    std::string costmap_frame;
    size_t goal_next = 0;
    uint64_t goal_version = 0;
  };

  StepSnapshot snapshotInputs() {
    StepSnapshot s;
    s.checks.have_solver = mppi_ != nullptr;
    s.checks.solver_problem = ctl_.solver_problem;
    std::lock_guard<std::mutex> lock(input_mutex_);
    s.odom = in_.odom;
    s.volume = in_.volume;
    s.checks.costmap_problem = in_.costmap_problem;
    s.checks.odom_problem = in_.odom_problem;
    s.checks.costmap_received = in_.costmap_received;
    s.checks.odom_received = in_.odom_received;
    s.checks.have_odom = in_.odom != nullptr;
    s.checks.odom_stamp = in_.odom ? in_.odom->header.stamp.toSec() : 0.0;
    s.checks.costmap_stamp = in_.costmap_stamp;
    s.costmap_frame = in_.costmap_frame;
    s.checks.goal_problem = in_.goal_problem;
    s.checks.goal_reached = in_.goal_reached;
    s.goal_next = in_.goal_next;
    s.goal_version = in_.goal_version;
    if (!in_.goal_reached && in_.goal_next < in_.goal_poses.size())
      s.goals.assign(in_.goal_poses.begin() + in_.goal_next, in_.goal_poses.end());
    s.checks.have_goal = !s.goals.empty();
    return s;
  }

  void controlStep(const hdif::MppiControllerConfig& p, const ros::Time& now) {
    const double t = now.toSec();
    const StepSnapshot in = snapshotInputs();
    ctl_.step_goal_version = in.goal_version;
    ctl_.costmap_age = in.checks.costmap_received ? t - in.checks.costmap_stamp : NAN;
    ctl_.odom_age = in.odom ? t - in.checks.odom_stamp : NAN;
    // The watchdog: every reason not to drive, most fundamental first.
    if (const auto verdict = glue::stepVerdict(in.checks, t, p.costmap_timeout, p.odom_timeout))
      return stop(*verdict, now);

    VehicleState state;
    std::string err = vehicleState(*in.odom, in.costmap_frame, &state);
    if (!err.empty()) return stop({DiagnosticStatus::ERROR, "odom_tf", "stopped: odometry: " + err}, now);
    std::vector<Eigen::Vector2d> waypoints;
    err = goalWaypoints(in.goals, in.costmap_frame, &waypoints);
    if (!err.empty()) return stop({DiagnosticStatus::ERROR, "goal_tf", "stopped: goal: " + err}, now);
    ctl_.distance_to_go = glue::distanceToGo(waypoints, state.x, state.y);
    const std::string why = glue::waypointProblem(waypoints, state.x, state.y);
    if (!why.empty()) return stop({DiagnosticStatus::ERROR, "goal_invalid", "stopped: " + why}, now);

    MppiResult r;
    if (!solve(state, waypoints, in.volume, p, now, &r)) return;
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      if (in_.goal_version == in.goal_version) {  // a new goal that came in meanwhile wins
        in_.goal_next = in.goal_next + static_cast<size_t>(std::max(0, r.waypoint_index));
        if (r.status == MppiStatus::kGoalReached) in_.goal_reached = true;  // latched: no circling back
      }
      in_.waypoint_total = in.goal_next + in.goals.size();
    }
    if (r.stop) return stop(glue::solveStopVerdict(r.status), now);
    // A goal cancelled during the solve has had its zero command already: this one is not sent.
    if (!publishCommandIfGoal(r.command, now)) return stop({DiagnosticStatus::OK, "no_goal", "idle: no goal"}, now);
    ctl_.verdict = glue::drivingVerdict(!lethalFrom().empty());
    publishPlan(state, in.costmap_frame, now);
    maybeSnapshotRollouts(state, in.volume, in.costmap_frame, now);
  }

  // The vehicle state in the costmap frame from the odometry ("" or why there is none).
  std::string vehicleState(const nav_msgs::Odometry& odom, const std::string& frame, VehicleState* state) {
    geometry_msgs::TransformStamped tf;
    std::string err;
    if (!lookup(frame, odom.header.frame_id, tf, err)) return err;
    geometry_msgs::Pose pose;
    tf2::doTransform(odom.pose.pose, pose, tf);
    const glue::Pose2D pose2d = glue::toPose2D(pose);
    ctl_.last_pose.header.stamp = odom.header.stamp;
    ctl_.last_pose.header.frame_id = frame;
    ctl_.last_pose.pose = pose;
    ctl_.have_pose = true;
    state->x = pose2d.x;
    state->y = pose2d.y;
    state->theta = pose2d.yaw;
    state->v = odom.twist.twist.linear.x;  // twist is in the child (body) frame, REP 105
    state->delta = glue::estimateSteering(state->v, odom.twist.twist.angular.z, vehicle_, ctl_.model_steering,
                                          start_.steering_min_speed);
    return "";
  }

  // The remaining waypoints in the costmap frame, re-transformed every step so a goal in a global
  // frame follows the odom drift; the solver's own waypoint switching then runs on this list and
  // its index is carried back. "" or why a goal's frame cannot be transformed.
  std::string goalWaypoints(const std::vector<geometry_msgs::PoseStamped>& goals, const std::string& frame,
                            std::vector<Eigen::Vector2d>* waypoints) {
    std::map<std::string, geometry_msgs::TransformStamped> tfs;
    for (const geometry_msgs::PoseStamped& g : goals) {
      auto it = tfs.find(g.header.frame_id);
      if (it == tfs.end()) {
        geometry_msgs::TransformStamped tf;
        std::string err;
        if (!lookup(frame, g.header.frame_id, tf, err)) return err;
        it = tfs.emplace(g.header.frame_id, tf).first;
      }
      geometry_msgs::Point q;
      tf2::doTransform(g.pose.position, q, it->second);
      waypoints->emplace_back(q.x, q.y);
    }
    return "";
  }

  // The solve, the deadline's sample count and the staleness check after it; false (with the
  // stop sent) when its command must not be used.
  bool solve(const VehicleState& state, const std::vector<Eigen::Vector2d>& waypoints,
             const std::shared_ptr<const CostVolume>& volume, const hdif::MppiControllerConfig& p, const ros::Time& now,
             MppiResult* r) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      mppi_->setCostVolume(volume);
      mppi_->setWaypoints(waypoints);
      solving_ = true;
      *r = mppi_->solve(state, now.toSec());
      solving_ = false;
    } catch (const std::exception& e) {  // a non-finite waypoint after a bad transform
      solving_ = false;
      stop({DiagnosticStatus::ERROR, "solve", std::string("stopped: ") + e.what()}, now);
      return false;
    }
    ctl_.solve_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ctl_.last_result = *r;
    adaptSamples(p);
    // The inputs may have gone stale during a long solve (the watchdog has stopped the robot
    // then): a command planned on them is not sent.
    const double t_done = ros::Time::now().toSec();
    std::string why;
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      why =
          glue::staleInputs(in_.costmap_received, in_.costmap_stamp, in_.odom != nullptr,
                            in_.odom ? in_.odom->header.stamp.toSec() : 0.0, t_done, p.costmap_timeout, p.odom_timeout);
    }
    if (why.empty()) return true;
    stop({DiagnosticStatus::ERROR, "stale_after_solve", "stopped: " + why}, now);
    return false;
  }

  Control lastCommand() {
    std::lock_guard<std::mutex> lock(command_mutex_);
    return last_command_;
  }

  // The watchdog (own thread): when the costmap or odometry is stale and the last command moves,
  // publish the stop now instead of after the solve in progress. The control thread stops too on
  // its next step; this only makes the stop independent of how long that step takes.
  void onWatchdog(const ros::TimerEvent&) {
    hdif::MppiControllerConfig p;
    if (!params(p)) return;
    const ros::Time now = ros::Time::now();
    bool seen;
    std::string why;
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      seen = in_.costmap_received && in_.odom;
      if (seen)
        why = glue::staleInputs(true, in_.costmap_stamp, true, in_.odom->header.stamp.toSec(), now.toSec(),
                                p.costmap_timeout, p.odom_timeout);
    }
    const Control last = lastCommand();
    const glue::WatchdogTick tick =
        glue::watchdogTick(seen, why, std::abs(last.v_des) > 0.0, solving_, watchdog_stopping_);
    watchdog_stopping_ = tick.stopping;
    if (tick.publish_stop) publishCommand(stopCommand(last), now);
    if (tick.count_stop) {
      ++watchdog_stops_;
      NODELET_WARN_STREAM_THROTTLE(1.0, "MppiController: watchdog stop (" << why << ")");
    }
    // The control thread's diagnostics wait for its solve: say why now.
    if (tick.announce)
      pubs_.watchdog_diagnostics.publish(boost::make_shared<diagnostic_msgs::DiagnosticArray>(
          glue::watchdogDiagnostic(getName(), start_.base_frame, why, now)));
  }

  // The solve deadline (mppi_watchdog.hpp): a change of K rebuilds the solver; the horizon is kept.
  void adaptSamples(const hdif::MppiControllerConfig& p) {
    if (!(start_.solve_deadline > 0.0) || !mppi_ || !std::isfinite(ctl_.solve_ms)) return;
    const double deadline_ms = 1000.0 * start_.solve_deadline / start_.control_rate;
    const int k = mppi_->config().samples;
    const glue::SamplesStep step = glue::adaptSamples(k, p.samples, ctl_.solve_ms, deadline_ms);
    if (step.samples == k) return;
    samples_cap_ = step.cap;
    ctl_.samples_cap_note = step.note;
    try {
      mppi_ = std::make_unique<Mppi>(glue::solverConfig(p, solverContext()));
    } catch (const std::invalid_argument& e) {
      ctl_.solver_problem = std::string("MPPI parameters rejected: ") + e.what();
    }
  }

  std::string lethalFrom() {
    std::lock_guard<std::mutex> lock(input_mutex_);
    return in_.lethal_from;
  }

  void publishPlan(const VehicleState& state, const std::string& frame, const ros::Time& now) {
    if (pubs_.plan.getNumSubscribers() == 0) return;
    pubs_.plan.publish(boost::make_shared<nav_msgs::Path>(glue::planPath(mppi_->plan(state), frame, now)));
  }

  // ---------------------------------------------------------------------------------------------
  // Visualisation (throttled, own thread)

  struct VisSnapshot {
    std::vector<std::vector<VehicleState>> rollouts;
    std::shared_ptr<const CostVolume> volume;
    std::string frame;
    ros::Time stamp;
  };

  void maybeSnapshotRollouts(const VehicleState& state, const std::shared_ptr<const CostVolume>& volume,
                             const std::string& frame, const ros::Time& now) {
    const double rate = start_.rollouts_rate;
    if (start_.rollouts_shown == 0 || !(rate > 0.0) || pubs_.rollouts.getNumSubscribers() == 0) return;
    if ((now - ctl_.last_vis).toSec() < 1.0 / rate && now >= ctl_.last_vis) return;
    ctl_.last_vis = now;
    // Only the state sequences are computed here (a few dozen model steps each); markers are
    // built and published by the visualisation thread.
    VisSnapshot snap;
    for (int k : glue::shownRollouts(start_.rollouts_shown, mppi_->config().samples))
      snap.rollouts.push_back(mppi_->sampleRollout(k, state));
    snap.volume = volume;
    snap.frame = frame;
    snap.stamp = now;
    {
      std::lock_guard<std::mutex> lock(vis_.mutex);
      vis_.snapshot = std::make_unique<VisSnapshot>(std::move(snap));
    }
    vis_.cv.notify_one();
  }

  void visualizationLoop() {
    while (true) {
      std::unique_ptr<VisSnapshot> snap;
      {
        std::unique_lock<std::mutex> lock(vis_.mutex);
        vis_.cv.wait(lock, [&] { return vis_.quit || vis_.snapshot; });
        if (vis_.quit) return;
        snap = std::move(vis_.snapshot);
      }
      pubs_.rollouts.publish(boost::make_shared<visualization_msgs::MarkerArray>(
          glue::rolloutMarkers(snap->rollouts, snap->volume.get(), snap->frame, snap->stamp, start_.rollouts_rate)));
    }
  }

  // ---------------------------------------------------------------------------------------------
  // Diagnostics (called from the control thread by update / force_update)

  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat) {
    // The verdict first, then whatever else is true and worth a WARN (mergeSummary would drop the
    // verdict's text when the level rises).
    int8_t level = ctl_.verdict.level;
    std::string message = ctl_.verdict.message;
    const auto note = [&](const std::string& text) {
      if (text.empty()) return;
      level = std::max<int8_t>(level, DiagnosticStatus::WARN);
      message += "; " + text;
    };
    {
      std::lock_guard<std::mutex> lock(params_mutex_);
      note(reconfigure_problem_);
    }
    note(ctl_.samples_cap_note);
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      note(in_.odom_child_note);
    }
    stat.summary(level, message);
    stat.add("watchdog stops", watchdog_stops_.load());
    stat.add("lock-step odometry waits given up", odom_waits_given_up_.load());
    const Control last = lastCommand();
    std::lock_guard<std::mutex> lock(input_mutex_);
    stat.add("odometry quaternions normalised", in_.odom_normalised);
    stat.add("learned cells infinite (lethal)", in_.infinite_cells);
    stat.add("cells unknown by uncertainty", in_.uncertain_cells);
    stat.add("uncertainty cells not finite (unknown)", in_.uncertainty_nonfinite_cells);
    stat.add("costmap age [s]", ctl_.costmap_age);
    stat.add("odometry age [s]", ctl_.odom_age);
    stat.add("costmaps used", in_.costmaps_used);
    stat.add("costmaps rejected", in_.costmaps_rejected);
    stat.add("odometry messages rejected", in_.odom_rejected);
    stat.add("lethal layer from", in_.lethal_from.empty() ? std::string("none") : in_.lethal_from);
    if (!in_.lethal_note.empty()) stat.add("lethal layer note", in_.lethal_note);
    if (!in_.external_note.empty()) stat.add("external costmap", in_.external_note);
    stat.add("fusion time [ms]", in_.fuse_ms);
    stat.add("solve time [ms]", ctl_.solve_ms);
    stat.add("waypoint", in_.waypoint_total
                             ? std::to_string(in_.goal_next + 1) + " of " + std::to_string(in_.waypoint_total)
                             : std::string("none"));
    stat.add("distance to go [m]", ctl_.distance_to_go);
    stat.add("best rollout cost", ctl_.last_result.min_cost);
    stat.add("blocked rollouts", ctl_.last_result.blocked_samples);
    stat.add("effective samples", ctl_.last_result.effective_samples);
    stat.add("goal weight", ctl_.last_result.goal_weight);
    stat.add("unavoidable map cost [1/m]", ctl_.last_result.unavoidable_cost_per_m);
    stat.add("command speed [m/s]", last.v_des);
    stat.add("command steering [rad]", last.delta_des);
    if (!ctl_.solver_problem.empty()) stat.add("solver", ctl_.solver_problem);
  }

  // ---------------------------------------------------------------------------------------------
  // State

  // Fixed at start
  glue::StartupParams start_;
  BicycleParams vehicle_;

  std::vector<ros::Subscriber> subs_;
  struct Publishers {
    ros::Publisher fused, cmd, ackermann, plan, rollouts, watchdog_diagnostics;
  } pubs_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<diagnostic_updater::Updater> diagnostics_;
  boost::recursive_mutex reconfigure_mutex_;
  std::unique_ptr<dynamic_reconfigure::Server<hdif::MppiControllerConfig>> reconfigure_;

  // Reconfigurable parameters (params_mutex_)
  std::mutex params_mutex_;
  hdif::MppiControllerConfig params_;
  bool have_params_ = false;
  bool solver_dirty_ = false;
  std::string reconfigure_problem_;  // the last refused change, until one is accepted

  // Inputs and what they became (input_mutex_)
  std::mutex input_mutex_;
  struct Inputs {
    nav_msgs::Odometry::ConstPtr odom;
    bool odom_received = false;
    std::string odom_problem, odom_child_note;
    std::shared_ptr<const CostVolume> volume;
    bool costmap_received = false;
    double costmap_stamp = 0.0;
    std::string costmap_frame, costmap_problem, lethal_from, lethal_note, external_note;
    hdif::GridMap::ConstPtr local_map_msg;
    nav_msgs::OccupancyGrid::ConstPtr external_msg;
    std::vector<geometry_msgs::PoseStamped> goal_poses;
    std::string goal_problem;
    size_t goal_next = 0, waypoint_total = 0;
    bool goal_reached = false;
    uint64_t goal_version = 0;
    int costmaps_used = 0, costmaps_rejected = 0, odom_rejected = 0, odom_normalised = 0, infinite_cells = 0;
    int uncertain_cells = 0, uncertainty_nonfinite_cells = 0;
    double fuse_ms = NAN;
  } in_;

  // move_base action (action_mutex_, taken after the server's own lock)
  std::unique_ptr<MoveBaseServer> action_server_;
  std::mutex action_mutex_;
  glue::GoalActionTracker action_{3.0};
  MoveBaseServer::GoalHandle action_goal_;

  // Commands: published by the control thread and the watchdog (command_mutex_)
  std::mutex command_mutex_;
  Control last_command_;

  // Watchdog thread
  TimerThread watchdog_;
  std::atomic<int> watchdog_stops_{0};
  std::atomic<int> odom_waits_given_up_{0};  // lock-step ticks whose odometry wait ran out
  std::atomic<bool> solving_{false};         // the control thread is inside Mppi::solve
  bool watchdog_stopping_ = false;           // watchdog thread only: inside one stale episode

  // The solve deadline's cap on K (also read by solverContext on the reconfigure thread)
  std::atomic<int> samples_cap_{0};

  // Control thread only
  TimerThread control_;
  std::unique_ptr<Mppi> mppi_;
  struct ControlState {
    std::string solver_problem = "MPPI solver not built yet (no parameters)";
    MppiResult last_result;
    Verdict verdict{DiagnosticStatus::WARN, "starting", "starting"};
    std::string published_key;
    std::string samples_cap_note;
    double last_tick = 0.0, model_steering = 0.0, solve_ms = NAN, costmap_age = NAN, odom_age = NAN;
    bool have_last_tick = false;
    uint64_t step_goal_version = 0;        // the goal the last step planned to
    geometry_msgs::PoseStamped last_pose;  // the vehicle in the planning frame, for action feedback
    bool have_pose = false;
    double distance_to_go = NAN;  // along the remaining waypoints, at the last step that had a goal
    ros::Time last_vis;
  } ctl_;

  // Visualisation thread
  struct Visualisation {
    std::mutex mutex;
    std::condition_variable cv;
    std::unique_ptr<VisSnapshot> snapshot;
    bool quit = false;
    std::thread thread;
  } vis_;
};

}  // namespace hdif

PLUGINLIB_EXPORT_CLASS(hdif::MppiControllerNodelet, nodelet::Nodelet)
