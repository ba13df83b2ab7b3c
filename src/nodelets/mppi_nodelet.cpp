// hdif/MppiController: fuses the learned costmap with the lethal-height layer (and an optional
// external occupancy grid) and drives to a goal with MPPI over the bicycle model (docs/design.md).
// Topics, parameters, frames and the watchdog are documented in docs/nodelet.md.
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
using MoveBaseServer = actionlib::ActionServer<move_base_msgs::MoveBaseAction>;

// Why the controller is doing what it does; `key` (no numbers in it) decides when a change is
// worth an immediate /diagnostics message.
struct Verdict {
  int8_t level = DiagnosticStatus::OK;
  std::string key;
  std::string message;
};

geometry_msgs::Quaternion yawQuaternion(double yaw) {
  geometry_msgs::Quaternion q;
  q.z = std::sin(0.5 * yaw);
  q.w = std::cos(0.5 * yaw);
  return q;
}

}  // namespace

class MppiControllerNodelet : public nodelet::Nodelet {
 public:
  ~MppiControllerNodelet() override {
    if (watchdog_spinner_) watchdog_spinner_->stop();
    watchdog_timer_.stop();
    if (control_spinner_) control_spinner_->stop();
    control_timer_.stop();
    action_server_.reset();  // after the control thread (it ends goals); no goal callbacks after this
    {
      std::lock_guard<std::mutex> lock(vis_mutex_);
      vis_quit_ = true;
    }
    vis_cv_.notify_all();
    if (vis_thread_.joinable()) vis_thread_.join();
  }

 private:
  // ---------------------------------------------------------------------------------------------
  // Setup

  void onInit() override {
    ros::NodeHandle& nh = getMTNodeHandle();
    ros::NodeHandle& pnh = getPrivateNodeHandle();

    control_rate_ = pnh.param("control_rate", 20.0);
    if (!(control_rate_ > 0.0) || !std::isfinite(control_rate_)) {
      NODELET_ERROR_STREAM("MppiController: ~control_rate must be > 0, got " << control_rate_ << "; using 20");
      control_rate_ = 20.0;
    }
    threads_ = std::max(1, pnh.param("threads", 1));
    seed_ = static_cast<uint64_t>(std::max(0, pnh.param("seed", 1)));
    lockstep_odom_wait_ = std::max(0.0, pnh.param("lockstep_odom_wait", 0.0));
    rollouts_rate_ = pnh.param("rollouts_rate", 2.0);
    rollouts_shown_ = std::max(0, pnh.param("rollouts_shown", 16));
    steering_min_speed_ = pnh.param("steering_min_speed", 0.5);
    base_frame_ = pnh.param<std::string>("base_frame", "base_link");
    publish_speed_layers_ = pnh.param("publish_speed_layers", false);
    base_frame_ = glue::normalizeFrameId(base_frame_);
    // A solve longer than this many control periods shrinks K (0: never); see adaptSamples.
    solve_deadline_ = pnh.param("solve_deadline", 1.0);
    if (!(solve_deadline_ >= 0.0) || !std::isfinite(solve_deadline_)) {
      NODELET_ERROR_STREAM("MppiController: ~solve_deadline must be >= 0, got " << solve_deadline_ << "; using 1");
      solve_deadline_ = 1.0;
    }
    const std::string lethal_source = pnh.param<std::string>("lethal_source", "auto");
    try {
      lethal_source_ = glue::parseLethalSource(lethal_source);
    } catch (const std::invalid_argument& e) {
      NODELET_ERROR_STREAM("MppiController: " << e.what() << "; using auto");
      lethal_source_ = glue::LethalSource::kAuto;
    }
    loadRobotProfile(pnh);
    // rviz's "2D Nav Goal" topic, taken like `goal`; "" = not subscribed.
    const std::string simple_goal_topic = pnh.param<std::string>("move_base_simple_topic", "/move_base_simple/goal");
    // How long every rollout must stay blocked (or a goal's frame untransformable) before the
    // move_base action goal is aborted.
    double stuck_timeout = pnh.param("action_stuck_timeout", 3.0);
    if (!(stuck_timeout >= 0.0) || !std::isfinite(stuck_timeout)) {
      NODELET_ERROR_STREAM("MppiController: ~action_stuck_timeout must be >= 0, got " << stuck_timeout << "; using 3");
      stuck_timeout = 3.0;
    }
    action_ = glue::GoalActionTracker(stuck_timeout);

    tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, nh, true);

    // Parameters first (the server's first callback fills them), so no input finds them missing.
    reconfigure_ = std::make_unique<dynamic_reconfigure::Server<hdif::MppiControllerConfig>>(reconfigure_mutex_, pnh);
    reconfigure_->setCallback([this](hdif::MppiControllerConfig& c, uint32_t level) { onReconfigure(c, level); });

    costmap_sub_ = nh.subscribe("hdif/costmap", 1, &MppiControllerNodelet::onCostmap, this);
    local_map_sub_ = nh.subscribe("hdif/local_map", 1, &MppiControllerNodelet::onLocalMap, this);
    external_sub_ = nh.subscribe("external_costmap", 1, &MppiControllerNodelet::onExternal, this);
    odom_sub_ = nh.subscribe("odom", 5, &MppiControllerNodelet::onOdom, this, ros::TransportHints().tcpNoDelay());
    goal_sub_ = nh.subscribe("goal", 1, &MppiControllerNodelet::onGoal, this);
    waypoints_sub_ = nh.subscribe("waypoints", 1, &MppiControllerNodelet::onWaypoints, this);
    if (!simple_goal_topic.empty())
      simple_goal_sub_ = nh.subscribe(simple_goal_topic, 1, &MppiControllerNodelet::onGoal, this);

    fused_pub_ = nh.advertise<hdif::GridMap>("hdif/fused_costmap", 1);
    cmd_pub_ = nh.advertise<geometry_msgs::Twist>("cmd_vel", 1);
    ackermann_pub_ = nh.advertise<hdif::AckermannDriveStamped>("hdif/ackermann_cmd", 1);
    plan_pub_ = nh.advertise<nav_msgs::Path>("hdif/plan", 1);
    rollouts_pub_ = nh.advertise<visualization_msgs::MarkerArray>("hdif/rollouts", 1);
    // move_base's action beside the topics (relative name: a namespace works).
    action_server_ = std::make_unique<MoveBaseServer>(
        nh, "move_base", [this](MoveBaseServer::GoalHandle gh) { onActionGoal(gh); },
        [this](MoveBaseServer::GoalHandle gh) { onActionCancel(gh); }, false);
    action_server_->start();

    diagnostics_ = std::make_unique<diagnostic_updater::Updater>(getNodeHandle(), pnh, getName());
    diagnostics_->setHardwareID(base_frame_);
    diagnostics_->add("MPPI controller", this, &MppiControllerNodelet::diagnose);

    vis_thread_ = std::thread(&MppiControllerNodelet::visualizationLoop, this);

    // The control loop gets its own queue and thread: a costmap being fused on the shared pool
    // must not delay a command (or a watchdog stop).
    ros::NodeHandle control_nh(getNodeHandle());
    control_nh.setCallbackQueue(&control_queue_);
    control_timer_ =
        control_nh.createTimer(ros::Duration(1.0 / control_rate_), &MppiControllerNodelet::onControl, this);
    control_spinner_ = std::make_unique<ros::AsyncSpinner>(1, &control_queue_);
    control_spinner_->start();
    // The watchdog: its own queue and thread, at the control rate but at least 20 Hz.
    ros::NodeHandle watchdog_nh(getNodeHandle());
    watchdog_nh.setCallbackQueue(&watchdog_queue_);
    watchdog_timer_ = watchdog_nh.createTimer(ros::Duration(std::min(1.0 / control_rate_, 0.05)),
                                              &MppiControllerNodelet::onWatchdog, this);
    watchdog_diag_pub_ = nh.advertise<diagnostic_msgs::DiagnosticArray>("/diagnostics", 1);
    watchdog_spinner_ = std::make_unique<ros::AsyncSpinner>(1, &watchdog_queue_);
    watchdog_spinner_->start();
    NODELET_INFO_STREAM("MppiController: " << control_rate_ << " Hz, wheelbase " << vehicle_.wheelbase
                                           << " m, max speed " << vehicle_.v_max << " m/s, lethal source "
                                           << lethal_source);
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
    std::string problem;
    try {
      MppiConfig c = solverConfig(config);
      c.samples = config.samples;
      c.validate();
      pipelineConfig(config).validate();
    } catch (const std::invalid_argument& e) {
      problem = e.what();
    }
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

  MppiConfig solverConfig(const hdif::MppiControllerConfig& p) const {
    MppiConfig c;
    const int cap = samples_cap_.load();
    c.samples = cap > 0 ? std::min(p.samples, cap) : p.samples;
    c.horizon = p.horizon;
    c.dt = p.dt;
    c.temperature = p.temperature;
    c.control_cost_weight = p.control_cost_weight;
    c.sigma_v = p.sigma_v;
    c.sigma_delta = p.sigma_delta;
    c.noise_correlation = p.noise_correlation;
    c.map_weight = p.map_weight;
    c.goal_weight = p.goal_weight;
    c.threads = threads_;
    c.seed = seed_;
    c.smoothing_half_window = p.smoothing_half_window;
    c.smoothing_order = p.smoothing_order;
    c.waypoint_radius = p.waypoint_radius;
    c.footprint_front = p.footprint_front;
    c.vehicle = vehicle_;
    c.vehicle.v_des_max = std::min(std::max(p.target_speed, 0.0), vehicle_.v_max);
    c.map_cost = parseMapCost(p.map_cost);  // a bad name throws: reported like any bad parameter
    // 0 = the speed the vehicle is asked to drive at, so the weights keep their meaning there.
    c.map_cost_reference_speed = p.map_cost_reference_speed > 0.0 ? p.map_cost_reference_speed : c.vehicle.v_des_max;
    return c;
  }

  glue::CostmapPipelineConfig pipelineConfig(const hdif::MppiControllerConfig& p) const {
    glue::CostmapPipelineConfig c;
    c.fusion.use_learned = p.use_learned_cost;
    c.fusion.use_speed_layers = p.speed_aware;
    c.fusion.learned_weight = p.learned_weight;
    c.fusion.unknown_cost = p.unknown_cost;
    c.fusion.scale_unknown = p.scale_unknown;
    c.fusion.hold_map_edge = p.hold_map_edge;
    c.fusion.unknown_model = parseUnknownModel(p.unknown_model);  // throws for a bad name: costmap rejected
    c.fusion.unknown_radius = p.unknown_radius;
    c.fusion.unknown_margin = p.unknown_margin;
    c.fusion.learned_floor = parseLearnedFloor(p.learned_floor);  // throws for a bad name: costmap rejected
    c.fusion.learned_floor_quantile = p.learned_floor_quantile;
    c.min_confidence = p.min_confidence;
    c.fusion.external_weight = p.external_weight;
    c.fusion.external_lethal_threshold = p.external_lethal_threshold;
    c.lethal.height_threshold = p.lethal_height;
    c.lethal.inflation_radius = p.lethal_inflation_radius;
    c.lethal.ground_window = p.ground_window;
    c.lethal_source = lethal_source_;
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
      volume_.reset();
      costmap_problem_ = "costmap rejected: " + why;
      ++costmaps_rejected_;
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
      const glue::CostmapPipelineConfig config = pipelineConfig(p);

      // The local map for the lethal layer, when the costmap itself has no height layers.
      hdif::GridMap::ConstPtr local_msg;
      nav_msgs::OccupancyGrid::ConstPtr external_msg;
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        local_msg = local_map_msg_;
        external_msg = external_msg_;
      }
      const bool costmap_heights =
          costmap.has(config.lethal.height_max_layer) && costmap.has(config.lethal.ground_layer);
      std::unique_ptr<Grid> local_map;
      std::string local_note;
      if (local_msg && !costmap_heights && lethal_source_ != glue::LethalSource::kCostmap &&
          lethal_source_ != glue::LethalSource::kNone) {
        const double skew = std::abs((msg->info.header.stamp - local_msg->info.header.stamp).toSec());
        if (skew > p.local_map_timeout) {
          local_note = "local map is " + std::to_string(skew) + " s apart from the costmap";
        } else {
          try {
            local_map = std::make_unique<Grid>(
                fromMessage(*local_msg, {config.lethal.height_max_layer, config.lethal.ground_layer}));
          } catch (const MessageFormatError& e) {
            local_note = std::string("local map unusable: ") + e.what();
          }
        }
      }
      std::string external_note;
      OccupancyGrid external_grid;
      bool have_external = false;
      if (external_msg) {
        const double age = (msg->info.header.stamp - external_msg->header.stamp).toSec();
        if (std::abs(age) > p.external_timeout) {
          external_note = "external costmap is " + std::to_string(age) + " s older than the costmap: ignored";
        } else {
          std::string err;
          geometry_msgs::TransformStamped tf;
          if (!lookup(costmap.geometry().frame_id, external_msg->header.frame_id, tf, err)) {
            external_note = "external costmap ignored: " + err;
          } else {
            geometry_msgs::Pose origin;
            tf2::doTransform(external_msg->info.origin, origin, tf);
            try {
              external_grid = glue::occupancyFromMessage(*external_msg, glue::toPose2D(origin));
              have_external = true;
            } catch (const MessageFormatError& e) {
              external_note = e.what();
            }
          }
        }
      }

      glue::FusedCostmap fused =
          glue::fuseCostmap(std::move(costmap), local_map.get(), have_external ? &external_grid : nullptr, config);
      const double fuse_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        volume_ = fused.volume;
        costmap_received_ = true;
        costmap_stamp_ = msg->info.header.stamp.toSec();
        costmap_frame_ = msg->info.header.frame_id;
        costmap_problem_.clear();
        lethal_from_ = fused.lethal_from;
        lethal_note_ = local_note.empty() ? fused.note : local_note;
        external_note_ = external_note;
        fuse_ms_ = fuse_ms;
        ++costmaps_used_;
      }
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        infinite_cells_ = fused.infinite_cells;
      }
      if (fused.infinite_cells > 0)
        NODELET_WARN_STREAM_THROTTLE(
            5.0,
            "MppiController: " << fused.infinite_cells << " learned costmap cells are infinite: planned as lethal");
      if (fused_pub_.getNumSubscribers() > 0) publishFused(fused.grid, *msg);
    } catch (const MessageFormatError& e) {
      rejectCostmap(e.what());
    } catch (const std::invalid_argument& e) {  // a configuration the core refused
      rejectCostmap(std::string("configuration: ") + e.what());
    }
  }

  void publishFused(const Grid& fused, const hdif::GridMap& in) {
    std::vector<std::string> layers;
    for (const char* name : {"learned", "lethal", "external", "fused"})
      if (fused.has(name)) layers.push_back(name);
    if (publish_speed_layers_)
      for (const std::string& name : fused.layers())
        if (name.rfind("fused_v", 0) == 0) layers.push_back(name);
    hdif::GridMapPtr out = boost::make_shared<hdif::GridMap>();
    toMessage(fused, *out, layers, {"fused"});
    out->info.header = in.info.header;
    out->info.pose.position.z = in.info.pose.position.z;
    fused_pub_.publish(out);
  }

  void onLocalMap(const hdif::GridMap::ConstPtr& msg) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    local_map_msg_ = msg;  // decoded lazily, only when a costmap needs it
  }

  void onExternal(const nav_msgs::OccupancyGrid::ConstPtr& msg) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    external_msg_ = msg;
  }

  void onOdom(const nav_msgs::Odometry::ConstPtr& msg) {
    const std::string problem = glue::odometryProblem(*msg);
    const bool normalised = problem.empty() && glue::quaternionNormalised(msg->pose.pose.orientation);
    const std::string child = glue::normalizeFrameId(msg->child_frame_id);
    std::lock_guard<std::mutex> lock(input_mutex_);
    odom_received_ = true;
    odom_problem_ = problem;
    if (problem.empty()) {
      odom_ = msg;
      if (normalised) ++odom_normalised_;
      // The pose is used as the pose of ~base_frame; another child frame is said so, not hidden.
      odom_child_note_ = (!child.empty() && child != base_frame_)
                             ? "odometry child_frame_id '" + child + "' is not ~base_frame '" + base_frame_ + "'"
                             : std::string();
    } else {
      ++odom_rejected_;
    }
  }

  // Returns the new goal's version.
  uint64_t setGoalPoses(std::vector<geometry_msgs::PoseStamped> poses, const std::string& problem) {
    std::lock_guard<std::mutex> lock(input_mutex_);
    goal_poses_ = problem.empty() ? std::move(poses) : std::vector<geometry_msgs::PoseStamped>();
    goal_problem_ = problem;
    goal_next_ = 0;
    goal_reached_ = false;
    return ++goal_version_;
  }

  // ---------------------------------------------------------------------------------------------
  // move_base action. Callbacks run with the action server's lock held, so action_mutex_ is always
  // taken after it; the control thread ends goals through a handle copied out of action_mutex_.

  void onActionGoal(MoveBaseServer::GoalHandle gh) {
    std::lock_guard<std::mutex> lock(action_mutex_);
    if (action_.active()) action_goal_.setCanceled(move_base_msgs::MoveBaseResult(), "preempted by a new goal");
    action_.clear();
    gh.setAccepted();
    const std::string problem = poseProblem(gh.getGoal()->target_pose, "goal");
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
      Control u;
      u.v_des = 0.0;
      u.delta_des = std::isfinite(last_command_.delta_des) ? last_command_.delta_des : 0.0;
      publishCommandLocked(u, ros::Time::now());
    }
    gh.setCanceled(move_base_msgs::MoveBaseResult(), "cancelled: stopped");
  }

  static glue::StepOutcome stepOutcome(const std::string& verdict_key) {
    if (verdict_key == "goal_reached") return glue::StepOutcome::kReached;
    if (verdict_key == "goal_invalid") return glue::StepOutcome::kGoalRefused;
    if (verdict_key == "goal_tf") return glue::StepOutcome::kNoTransform;
    if (verdict_key == toString(MppiStatus::kAllBlocked)) return glue::StepOutcome::kBlocked;
    if (verdict_key == "driving" || verdict_key == "driving_no_lethal") return glue::StepOutcome::kDriving;
    return glue::StepOutcome::kOther;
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
        current = goal_version_;
      }
      u = action_.update(stepOutcome(verdict_.key), verdict_.message, step_goal_version_, current, now.toSec());
      gh = action_goal_;
    }
    // A goal cancelled or preempted since the lock was released ends once only: actionlib refuses
    // (and logs) a second terminal state.
    std::string to_go;
    if (std::isfinite(distance_to_go_)) {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "; %.1f m to go", distance_to_go_);
      to_go = buf;
    }
    if (u.state == glue::ActionState::kSucceeded) {
      gh.setSucceeded(move_base_msgs::MoveBaseResult(), u.text);
    } else if (u.state == glue::ActionState::kAborted) {
      gh.setAborted(move_base_msgs::MoveBaseResult(), u.text + to_go);
    } else if (have_pose_) {
      move_base_msgs::MoveBaseFeedback fb;
      fb.base_position = last_pose_;
      gh.publishFeedback(fb);
    }
  }

  static std::string poseProblem(const geometry_msgs::PoseStamped& p, const std::string& what) {
    if (!std::isfinite(p.pose.position.x) || !std::isfinite(p.pose.position.y)) return what + " position is not finite";
    if (p.header.frame_id.empty()) return what + " has an empty frame_id";
    return "";
  }

  void onGoal(const geometry_msgs::PoseStamped::ConstPtr& msg) {
    {
      // A goal equal to the final pose of the waypoint list already held is the same destination
      // (a route publisher that latches both): keep the waypoints, whichever arrived last.
      std::lock_guard<std::mutex> lock(input_mutex_);
      if (goal_poses_.size() > 1 && goal_problem_.empty()) {
        const auto& last = goal_poses_.back();
        if (last.header.frame_id == msg->header.frame_id &&
            std::abs(last.pose.position.x - msg->pose.position.x) < 1e-3 &&
            std::abs(last.pose.position.y - msg->pose.position.y) < 1e-3)
          return;
      }
    }
    setGoalPoses({*msg}, poseProblem(*msg, "goal"));
  }

  // An empty path cancels the goal.
  void onWaypoints(const nav_msgs::Path::ConstPtr& msg) {
    std::vector<geometry_msgs::PoseStamped> poses = msg->poses;
    std::string problem;
    for (size_t i = 0; i < poses.size() && problem.empty(); ++i) {
      if (poses[i].header.frame_id.empty()) poses[i].header.frame_id = msg->header.frame_id;
      problem = poseProblem(poses[i], "waypoint " + std::to_string(i));
    }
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
  // Control

  void rebuildSolver(const hdif::MppiControllerConfig& p) {
    try {
      // Weights, noise, temperature: retuned in place, keeping the warm start; the rest rebuilds.
      if (mppi_ && mppi_->retune(solverConfig(p))) {
        solver_problem_.clear();
        return;
      }
      mppi_ = std::make_unique<Mppi>(solverConfig(p));
      solver_problem_.clear();
    } catch (const std::invalid_argument& e) {
      // Keep driving with the previous solver if there is one; say so either way.
      solver_problem_ = std::string("MPPI parameters rejected: ") + e.what();
      NODELET_ERROR_STREAM("MppiController: " << solver_problem_);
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
      if (goal_poses_.empty()) return false;
    }
    publishCommandLocked(u, now);
    return true;
  }

  void publishCommandLocked(const Control& u, const ros::Time& now) {
    cmd_pub_.publish(boost::make_shared<geometry_msgs::Twist>(glue::toTwist(u, vehicle_.wheelbase)));
    hdif::AckermannDriveStampedPtr a = boost::make_shared<hdif::AckermannDriveStamped>();
    a->header.stamp = now;
    a->header.frame_id = base_frame_;
    a->drive = glue::toAckermann(u);
    ackermann_pub_.publish(a);
    last_command_ = u;
  }

  void stop(const Verdict& why, const ros::Time& now) {
    // Zero speed; the steering is held where it is (a stop is not a reason to jerk the wheel).
    Control u;
    u.v_des = 0.0;
    const Control last = lastCommand();
    u.delta_des = std::isfinite(last.delta_des) ? last.delta_des : 0.0;
    publishCommand(u, now);
    if (mppi_) mppi_->reset();
    verdict_ = why;
  }

  void onControl(const ros::TimerEvent&) {
    const ros::Time now = ros::Time::now();
    const double t = now.toSec();
    if (lockstep_odom_wait_ > 0.0) waitForOdometry(now);
    if (have_last_tick_ && t < last_tick_) {
      // Time went backwards (a looping bag in sim time): the warm start is from another timeline.
      if (mppi_) mppi_->reset();
    }
    const double tick_dt = have_last_tick_ ? t - last_tick_ : 0.0;
    last_tick_ = t;
    have_last_tick_ = true;
    model_steering_ =
        glue::lagSteering(model_steering_, lastCommand().delta_des, vehicle_.k_delta, tick_dt, vehicle_.delta_max);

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
      samples_cap_note_.clear();
      rebuildSolver(p);
    }

    controlStep(p, now);
    updateAction(now);
    if (verdict_.key != published_key_) {
      published_key_ = verdict_.key;
      diagnostics_->force_update();  // a new reason to stop (or to go) is news now, not in a second
    } else {
      diagnostics_->update();
    }
  }

  // Lock-step simulation (the simulator holds /clock until it has this tick's command): odometry
  // stamped at the tick is published before the clock but on its own connection, so it may still
  // be in flight; waiting for it (wall time, bounded) makes the tick's input the same on any load.
  void waitForOdometry(const ros::Time& now) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(lockstep_odom_wait_);
    while (ros::ok() && std::chrono::steady_clock::now() < deadline) {
      {
        std::lock_guard<std::mutex> lock(input_mutex_);
        if (odom_ && odom_->header.stamp >= now) return;
      }
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  }

  void controlStep(const hdif::MppiControllerConfig& p, const ros::Time& now) {
    const double t = now.toSec();
    // Snapshot the inputs.
    nav_msgs::Odometry::ConstPtr odom;
    std::shared_ptr<const CostVolume> volume;
    std::vector<geometry_msgs::PoseStamped> goals;
    std::string costmap_problem, odom_problem, goal_problem, costmap_frame;
    bool costmap_received, odom_received, goal_reached;
    double costmap_stamp;
    size_t goal_next;
    uint64_t goal_version;
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      odom = odom_;
      volume = volume_;
      costmap_problem = costmap_problem_;
      odom_problem = odom_problem_;
      costmap_received = costmap_received_;
      odom_received = odom_received_;
      costmap_stamp = costmap_stamp_;
      costmap_frame = costmap_frame_;
      goal_problem = goal_problem_;
      goal_reached = goal_reached_;
      goal_next = goal_next_;
      goal_version = goal_version_;
      step_goal_version_ = goal_version;
      if (!goal_reached && goal_next < goal_poses_.size())
        goals.assign(goal_poses_.begin() + goal_next, goal_poses_.end());
    }
    costmap_age_ = costmap_received ? t - costmap_stamp : NAN;
    odom_age_ = odom ? t - odom->header.stamp.toSec() : NAN;

    // The watchdog: every reason not to drive, most fundamental first.
    if (!mppi_) return stop({DiagnosticStatus::ERROR, "solver", solver_problem_}, now);
    if (!costmap_problem.empty()) return stop({DiagnosticStatus::ERROR, "costmap_rejected", costmap_problem}, now);
    std::string why = glue::staleReason("costmap", costmap_received, costmap_stamp, t, p.costmap_timeout);
    if (!why.empty()) return stop({DiagnosticStatus::ERROR, "costmap_stale", "stopped: " + why}, now);
    if (!odom_problem.empty()) return stop({DiagnosticStatus::ERROR, "odom_invalid", "stopped: " + odom_problem}, now);
    why = glue::staleReason("odometry", odom_received && odom, odom ? odom->header.stamp.toSec() : 0.0, t,
                            p.odom_timeout);
    if (!why.empty()) return stop({DiagnosticStatus::ERROR, "odom_stale", "stopped: " + why}, now);
    if (!goal_problem.empty()) return stop({DiagnosticStatus::ERROR, "goal_invalid", "stopped: " + goal_problem}, now);
    if (goal_reached) return stop({DiagnosticStatus::OK, "goal_reached", "goal reached"}, now);
    if (goals.empty()) return stop({DiagnosticStatus::OK, "no_goal", "idle: no goal"}, now);

    // The vehicle state in the costmap frame.
    geometry_msgs::TransformStamped tf;
    std::string err;
    if (!lookup(costmap_frame, odom->header.frame_id, tf, err))
      return stop({DiagnosticStatus::ERROR, "odom_tf", "stopped: odometry: " + err}, now);
    geometry_msgs::Pose pose;
    tf2::doTransform(odom->pose.pose, pose, tf);
    const glue::Pose2D pose2d = glue::toPose2D(pose);
    last_pose_.header.stamp = odom->header.stamp;
    last_pose_.header.frame_id = costmap_frame;
    last_pose_.pose = pose;
    have_pose_ = true;
    VehicleState state;
    state.x = pose2d.x;
    state.y = pose2d.y;
    state.theta = pose2d.yaw;
    state.v = odom->twist.twist.linear.x;  // twist is in the child (body) frame, REP 105
    state.delta =
        glue::estimateSteering(state.v, odom->twist.twist.angular.z, vehicle_, model_steering_, steering_min_speed_);

    // The remaining waypoints in the costmap frame, re-transformed every step so a goal in a
    // global frame follows the odom drift; the solver's own waypoint switching then runs on
    // this list and its index is carried back.
    std::vector<Eigen::Vector2d> waypoints;
    std::map<std::string, geometry_msgs::TransformStamped> tfs;
    for (const geometry_msgs::PoseStamped& g : goals) {
      auto it = tfs.find(g.header.frame_id);
      if (it == tfs.end()) {
        if (!lookup(costmap_frame, g.header.frame_id, tf, err))
          return stop({DiagnosticStatus::ERROR, "goal_tf", "stopped: goal: " + err}, now);
        it = tfs.emplace(g.header.frame_id, tf).first;
      }
      geometry_msgs::Point q;
      tf2::doTransform(g.pose.position, q, it->second);
      waypoints.emplace_back(q.x, q.y);
    }

    distance_to_go_ = 0.0;
    for (size_t i = 0; i < waypoints.size(); ++i)
      distance_to_go_ += (waypoints[i] - (i ? waypoints[i - 1] : Eigen::Vector2d(state.x, state.y))).norm();
    why = glue::waypointProblem(waypoints, state.x, state.y);
    if (!why.empty()) return stop({DiagnosticStatus::ERROR, "goal_invalid", "stopped: " + why}, now);

    const auto t0 = std::chrono::steady_clock::now();
    MppiResult r;
    try {
      mppi_->setCostVolume(volume);
      mppi_->setWaypoints(waypoints);
      solving_ = true;
      r = mppi_->solve(state, t);
      solving_ = false;
    } catch (const std::exception& e) {  // a non-finite waypoint after a bad transform
      solving_ = false;
      return stop({DiagnosticStatus::ERROR, "solve", std::string("stopped: ") + e.what()}, now);
    }
    solve_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    last_result_ = r;
    adaptSamples(p);
    // The inputs may have gone stale during a long solve (the watchdog has stopped the robot
    // then): a command planned on them is not sent.
    const double t_done = ros::Time::now().toSec();
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      why = glue::staleReason("costmap", costmap_received_, costmap_stamp_, t_done, p.costmap_timeout);
      if (why.empty() && odom_)
        why = glue::staleReason("odometry", true, odom_->header.stamp.toSec(), t_done, p.odom_timeout);
    }
    if (!why.empty()) return stop({DiagnosticStatus::ERROR, "stale_after_solve", "stopped: " + why}, now);
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      if (goal_version_ == goal_version) {  // a new goal that came in meanwhile wins
        goal_next_ = goal_next + static_cast<size_t>(std::max(0, r.waypoint_index));
        if (r.status == MppiStatus::kGoalReached) goal_reached_ = true;  // latched: no circling back
      }
      waypoint_total_ = goal_next + goals.size();
    }
    if (r.stop) {
      const bool reached = r.status == MppiStatus::kGoalReached;
      const int8_t level = reached                               ? DiagnosticStatus::OK
                           : r.status == MppiStatus::kAllBlocked ? DiagnosticStatus::WARN
                                                                 : DiagnosticStatus::ERROR;
      return stop({level, reached ? "goal_reached" : toString(r.status),
                   reached ? "goal reached" : std::string("stopped: ") + toString(r.status)},
                  now);
    }
    // A goal cancelled during the solve has had its zero command already: this one is not sent.
    if (!publishCommandIfGoal(r.command, now)) return stop({DiagnosticStatus::OK, "no_goal", "idle: no goal"}, now);
    verdict_ = {DiagnosticStatus::OK, "driving", "driving"};
    if (lethal_from_snapshot().empty())
      verdict_ = {DiagnosticStatus::WARN, "driving_no_lethal", "driving without a lethal-height layer"};

    publishPlan(state, costmap_frame, now);
    maybeSnapshotRollouts(state, volume, costmap_frame, now);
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
    const double t = now.toSec();
    std::string why;
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      if (!costmap_received_ || !odom_) return;  // nothing ever drove: the control thread idles
      why = glue::staleReason("costmap", true, costmap_stamp_, t, p.costmap_timeout);
      if (why.empty()) why = glue::staleReason("odometry", true, odom_->header.stamp.toSec(), t, p.odom_timeout);
    }
    if (why.empty()) {
      watchdog_stopping_ = false;
      return;
    }
    // Moving, or busy in a solve (the control thread then sends nothing): zero now, every tick.
    const bool moving = std::abs(lastCommand().v_des) > 0.0;
    if (!moving && !solving_) return;
    Control u;
    u.v_des = 0.0;
    u.delta_des = lastCommand().delta_des;
    if (!std::isfinite(u.delta_des)) u.delta_des = 0.0;
    publishCommand(u, now);
    if (moving) {
      ++watchdog_stops_;
      NODELET_WARN_STREAM_THROTTLE(1.0, "MppiController: watchdog stop (" << why << ")");
    }
    if (!watchdog_stopping_) {
      // The control thread's diagnostics wait for its solve: say why now.
      watchdog_stopping_ = true;
      diagnostic_msgs::DiagnosticArrayPtr arr = boost::make_shared<diagnostic_msgs::DiagnosticArray>();
      arr->header.stamp = now;
      diagnostic_msgs::DiagnosticStatus st;
      st.level = DiagnosticStatus::ERROR;
      st.name = glue::normalizeFrameId(getName()) + ": MPPI controller";
      st.hardware_id = base_frame_;
      st.message = "stopped by the watchdog during a solve: " + why;
      arr->status.push_back(st);
      watchdog_diag_pub_.publish(arr);
    }
  }

  // The solve deadline: a solve longer than ~solve_deadline control periods rebuilds the solver
  // with fewer samples (K scaled to fit 80 % of the deadline, at least kMinSamples); once solves
  // take under half of it, K grows back toward the configured value (to fit 80 %, at most 2x per
  // step, so it settles instead of oscillating). The horizon is kept.
  void adaptSamples(const hdif::MppiControllerConfig& p) {
    if (!(solve_deadline_ > 0.0) || !mppi_ || !std::isfinite(solve_ms_)) return;
    constexpr int kMinSamples = 16;
    const double deadline_ms = 1000.0 * solve_deadline_ / control_rate_;
    const int k = mppi_->config().samples;
    int next = k;
    const double fit = k * 0.8 * deadline_ms / std::max(solve_ms_, 1e-3);  // K for 80 % of the deadline
    if (solve_ms_ > deadline_ms && k > kMinSamples)
      next = std::max(kMinSamples, static_cast<int>(fit));
    else if (k < p.samples && solve_ms_ < 0.5 * deadline_ms)
      next = std::min({p.samples, 2 * k, static_cast<int>(fit)});
    if (next == k) return;
    samples_cap_ = next < p.samples ? next : 0;
    char buf[200];
    std::snprintf(buf, sizeof(buf), "samples %d of %d: a solve of %d took %.0f ms, deadline %.0f ms", next, p.samples,
                  k, solve_ms_, deadline_ms);
    samples_cap_note_ = next < p.samples ? buf : "";
    try {
      mppi_ = std::make_unique<Mppi>(solverConfig(p));
    } catch (const std::invalid_argument& e) {
      solver_problem_ = std::string("MPPI parameters rejected: ") + e.what();
    }
  }

  std::string lethal_from_snapshot() {
    std::lock_guard<std::mutex> lock(input_mutex_);
    return lethal_from_;
  }

  void publishPlan(const VehicleState& state, const std::string& frame, const ros::Time& now) {
    if (plan_pub_.getNumSubscribers() == 0) return;
    nav_msgs::PathPtr path = boost::make_shared<nav_msgs::Path>();
    path->header.stamp = now;
    path->header.frame_id = frame;
    for (const VehicleState& s : mppi_->plan(state)) {
      geometry_msgs::PoseStamped ps;
      ps.header = path->header;
      ps.pose.position.x = s.x;
      ps.pose.position.y = s.y;
      ps.pose.orientation = yawQuaternion(s.theta);
      path->poses.push_back(ps);
    }
    plan_pub_.publish(path);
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
    if (rollouts_shown_ == 0 || !(rollouts_rate_ > 0.0) || rollouts_pub_.getNumSubscribers() == 0) return;
    if ((now - last_vis_).toSec() < 1.0 / rollouts_rate_ && now >= last_vis_) return;
    last_vis_ = now;
    // Only the state sequences are computed here (a few dozen model steps each); markers are
    // built and published by the visualisation thread.
    VisSnapshot snap;
    const int K = mppi_->config().samples;
    const int n = std::min(rollouts_shown_, K);
    for (int i = 0; i < n; ++i)
      snap.rollouts.push_back(mppi_->sampleRollout(static_cast<int>(static_cast<long>(i) * K / n), state));
    snap.volume = volume;
    snap.frame = frame;
    snap.stamp = now;
    {
      std::lock_guard<std::mutex> lock(vis_mutex_);
      vis_snapshot_ = std::make_unique<VisSnapshot>(std::move(snap));
    }
    vis_cv_.notify_one();
  }

  void visualizationLoop() {
    while (true) {
      std::unique_ptr<VisSnapshot> snap;
      {
        std::unique_lock<std::mutex> lock(vis_mutex_);
        vis_cv_.wait(lock, [&] { return vis_quit_ || vis_snapshot_; });
        if (vis_quit_) return;
        snap = std::move(vis_snapshot_);
      }
      visualization_msgs::MarkerArrayPtr markers = boost::make_shared<visualization_msgs::MarkerArray>();
      const ros::Duration lifetime(rollouts_rate_ > 0.0 ? 2.0 / rollouts_rate_ : 1.0);
      for (size_t i = 0; i < snap->rollouts.size(); ++i) {
        visualization_msgs::Marker m;
        m.header.frame_id = snap->frame;
        m.header.stamp = snap->stamp;
        m.ns = "rollouts";
        m.id = static_cast<int>(i);
        m.type = visualization_msgs::Marker::LINE_STRIP;
        m.action = visualization_msgs::Marker::ADD;
        m.pose.orientation.w = 1.0;
        m.scale.x = 0.04;
        m.lifetime = lifetime;
        bool blocked = false;
        for (const VehicleState& s : snap->rollouts[i]) {
          geometry_msgs::Point q;
          q.x = s.x;
          q.y = s.y;
          m.points.push_back(q);
          if (snap->volume && snap->volume->lethalAt(s.x, s.y)) blocked = true;
        }
        // Blocked rollouts red, free ones green; sample 0 (the warm-started nominal) brighter.
        m.color.r = blocked ? 1.0f : 0.1f;
        m.color.g = blocked ? 0.1f : 0.8f;
        m.color.b = 0.1f;
        m.color.a = i == 0 ? 1.0f : 0.5f;
        markers->markers.push_back(m);
      }
      rollouts_pub_.publish(markers);
    }
  }

  // ---------------------------------------------------------------------------------------------
  // Diagnostics (called from the control thread by update / force_update)

  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat) {
    // The verdict first, then whatever else is true and worth a WARN (mergeSummary would drop the
    // verdict's text when the level rises).
    int8_t level = verdict_.level;
    std::string message = verdict_.message;
    const auto note = [&](const std::string& text) {
      if (text.empty()) return;
      level = std::max<int8_t>(level, DiagnosticStatus::WARN);
      message += "; " + text;
    };
    {
      std::lock_guard<std::mutex> lock(params_mutex_);
      note(reconfigure_problem_);
    }
    note(samples_cap_note_);
    {
      std::lock_guard<std::mutex> lock(input_mutex_);
      note(odom_child_note_);
    }
    stat.summary(level, message);
    stat.add("watchdog stops", watchdog_stops_.load());
    const Control last = lastCommand();
    std::lock_guard<std::mutex> lock(input_mutex_);
    stat.add("odometry quaternions normalised", odom_normalised_);
    stat.add("learned cells infinite (lethal)", infinite_cells_);
    stat.add("costmap age [s]", costmap_age_);
    stat.add("odometry age [s]", odom_age_);
    stat.add("costmaps used", costmaps_used_);
    stat.add("costmaps rejected", costmaps_rejected_);
    stat.add("odometry messages rejected", odom_rejected_);
    stat.add("lethal layer from", lethal_from_.empty() ? std::string("none") : lethal_from_);
    if (!lethal_note_.empty()) stat.add("lethal layer note", lethal_note_);
    if (!external_note_.empty()) stat.add("external costmap", external_note_);
    stat.add("fusion time [ms]", fuse_ms_);
    stat.add("solve time [ms]", solve_ms_);
    stat.add("waypoint", waypoint_total_ ? std::to_string(goal_next_ + 1) + " of " + std::to_string(waypoint_total_)
                                         : std::string("none"));
    stat.add("distance to go [m]", distance_to_go_);
    stat.add("best rollout cost", last_result_.min_cost);
    stat.add("blocked rollouts", last_result_.blocked_samples);
    stat.add("effective samples", last_result_.effective_samples);
    stat.add("command speed [m/s]", last.v_des);
    stat.add("command steering [rad]", last.delta_des);
    if (!solver_problem_.empty()) stat.add("solver", solver_problem_);
  }

  // ---------------------------------------------------------------------------------------------
  // Fixed at start
  double control_rate_ = 20.0;
  int threads_ = 1;
  uint64_t seed_ = 1;
  double lockstep_odom_wait_ = 0.0;  // wall s a tick waits for odometry stamped at it; 0 = off
  double rollouts_rate_ = 2.0;
  int rollouts_shown_ = 16;
  double steering_min_speed_ = 0.5;
  bool publish_speed_layers_ = false;
  std::string base_frame_;
  glue::LethalSource lethal_source_ = glue::LethalSource::kAuto;
  BicycleParams vehicle_;

  ros::Subscriber costmap_sub_, local_map_sub_, external_sub_, odom_sub_, goal_sub_, waypoints_sub_, simple_goal_sub_;
  ros::Publisher fused_pub_, cmd_pub_, ackermann_pub_, plan_pub_, rollouts_pub_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<diagnostic_updater::Updater> diagnostics_;
  boost::recursive_mutex reconfigure_mutex_;
  std::unique_ptr<dynamic_reconfigure::Server<hdif::MppiControllerConfig>> reconfigure_;

  // Reconfigurable parameters
  std::mutex params_mutex_;
  hdif::MppiControllerConfig params_;
  bool have_params_ = false;
  bool solver_dirty_ = false;
  std::string reconfigure_problem_;  // the last refused change, until one is accepted

  // Inputs and what they became (input_mutex_)
  std::mutex input_mutex_;
  nav_msgs::Odometry::ConstPtr odom_;
  bool odom_received_ = false;
  std::string odom_problem_;
  std::shared_ptr<const CostVolume> volume_;
  bool costmap_received_ = false;
  double costmap_stamp_ = 0.0;
  std::string costmap_frame_, costmap_problem_, lethal_from_, lethal_note_, external_note_;
  hdif::GridMap::ConstPtr local_map_msg_;
  nav_msgs::OccupancyGrid::ConstPtr external_msg_;
  std::vector<geometry_msgs::PoseStamped> goal_poses_;
  std::string goal_problem_;
  size_t goal_next_ = 0, waypoint_total_ = 0;
  bool goal_reached_ = false;
  uint64_t goal_version_ = 0;
  int costmaps_used_ = 0, costmaps_rejected_ = 0, odom_rejected_ = 0, odom_normalised_ = 0, infinite_cells_ = 0;
  std::string odom_child_note_;
  double fuse_ms_ = NAN;

  // move_base action (action_mutex_, taken after the server's own lock)
  std::unique_ptr<MoveBaseServer> action_server_;
  std::mutex action_mutex_;
  glue::GoalActionTracker action_{3.0};
  MoveBaseServer::GoalHandle action_goal_;

  // Commands: published by the control thread and the watchdog (command_mutex_)
  std::mutex command_mutex_;

  // Watchdog thread
  ros::CallbackQueue watchdog_queue_;
  std::unique_ptr<ros::AsyncSpinner> watchdog_spinner_;
  ros::Timer watchdog_timer_;
  std::atomic<int> watchdog_stops_{0};
  std::atomic<bool> solving_{false};  // the control thread is inside Mppi::solve
  bool watchdog_stopping_ = false;    // watchdog thread only: inside one stale episode
  ros::Publisher watchdog_diag_pub_;

  // Solve deadline (samples_cap_ also read by solverConfig on the reconfigure thread)
  double solve_deadline_ = 1.0;
  std::atomic<int> samples_cap_{0};
  std::string samples_cap_note_;  // control thread only

  // Control thread only
  ros::CallbackQueue control_queue_;
  std::unique_ptr<ros::AsyncSpinner> control_spinner_;
  ros::Timer control_timer_;
  std::unique_ptr<Mppi> mppi_;
  std::string solver_problem_ = "MPPI solver not built yet (no parameters)";
  Control last_command_;
  MppiResult last_result_;
  Verdict verdict_{DiagnosticStatus::WARN, "starting", "starting"};
  std::string published_key_;
  double last_tick_ = 0.0, model_steering_ = 0.0, solve_ms_ = NAN, costmap_age_ = NAN, odom_age_ = NAN;
  bool have_last_tick_ = false;
  uint64_t step_goal_version_ = 0;        // the goal the last step planned to
  geometry_msgs::PoseStamped last_pose_;  // the vehicle in the planning frame, for action feedback
  bool have_pose_ = false;
  double distance_to_go_ = NAN;  // along the remaining waypoints, at the last step that had a goal
  ros::Time last_vis_;

  // Visualisation thread
  std::mutex vis_mutex_;
  std::condition_variable vis_cv_;
  std::unique_ptr<VisSnapshot> vis_snapshot_;
  bool vis_quit_ = false;
  std::thread vis_thread_;
};

}  // namespace hdif

PLUGINLIB_EXPORT_CLASS(hdif::MppiControllerNodelet, nodelet::Nodelet)
