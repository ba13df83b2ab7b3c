// The MPPI nodelet's glue between ROS messages and the ROS-free core: conversions, input checks and
// the per-costmap fusion pipeline. Nothing here plans or fuses by itself (that is the core's
// fuseCostmaps / lethalLayer / CostVolume / Mppi); it decides which layers feed them and turns bad
// messages into MessageFormatError with a reason. Kept out of the nodelet class so gtests can pin
// every rule without a ROS master.
#pragma once

#include <geometry_msgs/Pose.h>
#include <geometry_msgs/Quaternion.h>
#include <geometry_msgs/Twist.h>
#include <hdif/AckermannDrive.h>
#include <nav_msgs/OccupancyGrid.h>
#include <nav_msgs/Odometry.h>
#include <xmlrpcpp/XmlRpcValue.h>

#include <hdif/bicycle.hpp>
#include <hdif/cost_volume.hpp>
#include <hdif/fusion.hpp>
#include <hdif/grid.hpp>
#include <hdif/lethal.hpp>
#include <hdif/ros/grid_map_conversions.hpp>
#include <memory>
#include <string>
#include <vector>

namespace hdif {
namespace glue {

// A planar pose (the planner is 2-D: gravity-aligned frames, REP 103/105).
struct Pose2D {
  double x = 0.0, y = 0.0, yaw = 0.0;
};

// Heading (rotation about z) of a quaternion of any norm; NaN when it is not finite or has a norm
// below 1e-6 (an all-zero quaternion is a common uninitialised message, not "no rotation").
double yawOf(const geometry_msgs::Quaternion& q);
// True when q is a valid quaternion that was off unit norm (and so normalised; include/hdif/quaternion.hpp).
bool quaternionNormalised(const geometry_msgs::Quaternion& q);

// A frame id as tf2 accepts it: leading slashes (the tf1 convention) removed; "" stays "" (and
// "/" becomes ""), which callers refuse. The Python nodes keep the same rule (hdif/frames.py).
std::string normalizeFrameId(const std::string& frame_id);

// Beyond this a goal is a corrupt message (1e300 m), not a destination: every rollout's goal cost
// would overflow and the planner would report all rollouts blocked.
constexpr double kMaxGoalDistance = 1e6;  // m
// Why the waypoints (in the costmap frame) cannot be planned to from (x, y) ("" when they can).
std::string waypointProblem(const std::vector<Eigen::Vector2d>& waypoints, double x, double y);
Pose2D toPose2D(const geometry_msgs::Pose& pose);

// Why an input stream is not usable now ("" when it is): never received, older than `timeout`
// by its header stamp, or stamped more than `timeout` in the future (a clock jump or a publisher
// on another clock). Times in seconds of the same clock (ROS time, so sim time works).
std::string staleReason(const std::string& name, bool received, double stamp, double now, double timeout);

// Why an odometry message cannot give a vehicle state ("" when it can): non-finite position,
// orientation or twist, or a degenerate quaternion.
std::string odometryProblem(const nav_msgs::Odometry& odom);

// The steering angle the vehicle has now. Odometry carries no steering, so it is inferred from
// the yaw rate (delta = atan(L * omega / v)) while the speed is at least `min_speed`, where that is
// well conditioned, and otherwise taken from `model_estimate` (the first-order actuator lag driven
// by the commands, see lagSteering). Clamped to the vehicle's |delta| limit.
double estimateSteering(double speed, double yaw_rate, const BicycleParams& vehicle, double model_estimate,
                        double min_speed);

// The actuator lag of the bicycle model (delta' = K_delta (delta_des - delta)) solved exactly over
// `elapsed` seconds, clamped to +-delta_max. Non-positive or non-finite `elapsed` returns `current`.
double lagSteering(double current, double commanded, double k_delta, double elapsed, double delta_max);

// nav_msgs/OccupancyGrid -> core OccupancyGrid whose origin is `origin_in_map` (the message's
// origin already transformed into the costmap frame). Throws MessageFormatError naming the
// problem (size mismatch, values outside 0..100 / -1, bad resolution or origin).
OccupancyGrid occupancyFromMessage(const nav_msgs::OccupancyGrid& msg, const Pose2D& origin_in_map);

// Where the lethal-height layer comes from.
enum class LethalSource {
  kAuto,      // the costmap's own height layers when it has them, else the latest local map
  kCostmap,   // only the costmap's height layers
  kLocalMap,  // only hdif/local_map
  kNone,      // no lethal-height layer (the external layer can still be lethal)
};
// "auto" | "costmap" | "local_map" | "none"; throws std::invalid_argument otherwise.
LethalSource parseLethalSource(const std::string& name);

// The one rule of where a costmap's lethal-height layer comes from, for the nodelet (which decodes
// a local map only when the rule would use it) and for fuseCostmap alike.
enum class LethalFrom { kNone, kCostmap, kLocalMap };
// "costmap", "local_map", or "" for kNone (FusedCostmap::lethal_from, the diagnostics).
const char* toString(LethalFrom from);
// What is known of the local map when the source is decided.
struct LocalMapStatus {
  bool received = false;  // a local map is held (decoded or not)
  std::string problem;    // why the one held cannot be used ("" when it can, or before it is looked at)
};
struct LethalDecision {
  LethalFrom from = LethalFrom::kNone;
  std::string note;  // why there is no lethal-height layer ("" when there is one)
};
// auto: the costmap's height layers when it has them (`costmap_heights`), else a usable local map;
// costmap / local_map: only that one; none: no lethal-height layer.
LethalDecision decideLethalSource(LethalSource source, bool costmap_heights, const LocalMapStatus& local_map,
                                  const LethalConfig& lethal);
// Whether the rule would take a usable local map for this costmap (the nodelet decodes one only then).
bool lethalWantsLocalMap(LethalSource source, bool costmap_heights);
// Both height layers the lethal layer is built from are in `grid`.
bool hasHeightLayers(const Grid& grid, const LethalConfig& lethal);
// Why `local_map` cannot give the lethal layer of a costmap in `costmap_frame` ("" when it can):
// another frame, or no height layers.
std::string localMapProblem(const Grid& local_map, const std::string& costmap_frame, const LethalConfig& lethal);

struct CostmapPipelineConfig {
  FusionConfig fusion;
  LethalConfig lethal;
  LethalSource lethal_source = LethalSource::kAuto;
  std::string unknown_layer = "unknown";  // cells >= 0.5 there get the planner's unknown cost
  // Optional producer layer: 1 = observed, lower = filled from neighbours, NaN/0 = nothing. With
  // min_confidence > 0, cells below it (or NaN) are unknown to the fusion (its unknown model);
  // 0 ignores the layer. A costmap without the layer is used as it is.
  std::string confidence_layer = "confidence";
  double min_confidence = 0.0;  // in [0, 1]
  void validate() const;        // throws std::invalid_argument
};

struct FusedCostmap {
  Grid grid;  // "learned" (copy of the input's cost layer), "lethal", "external", "fused", "fused_v*"
  std::shared_ptr<const CostVolume> volume;  // what MPPI reads
  std::string lethal_from;                   // "costmap", "local_map", or "" when no lethal-height layer was made
  std::string note;                          // why the lethal layer is missing, or a local map was not used
  int infinite_cells = 0;                    // learned cells of +-inf, planned as lethal (not as unknown, as NaN is)
  // With fusion.uncertainty_unknown_above > 0 and an `uncertainty` layer (else both 0): the cells
  // it made unknown (above the threshold or not finite), and among them the non-finite ones (a
  // producer's fault: reported, and priced as unknown).
  int uncertain_cells = 0;
  int uncertainty_nonfinite_cells = 0;
};

// The costmap pipeline: checks the learned layers (used ones must exist and hold a finite cell),
// applies the `unknown` mask and the `confidence` threshold (the `uncertainty` threshold is the
// fusion's own, FusionConfig::uncertainty_unknown_above; counted here), builds the lethal layer from the
// chosen height source (resampled onto the costmap's cells when it comes from a local map of
// another geometry), fuses with the optional external occupancy, and lays out the cost volume
// (with the expected unknown model's costs beyond the map). A learned cell of +-inf (a producer
// that overflowed) is lethal: a cost too large to represent is not "unknown", and the fusion would
// otherwise read every non-finite value as the unknown cost. `local_map` may be null; it is used
// only when it is in the costmap's frame; `local_map_problem` says why a local map that was held
// was not handed over (too far apart in time, undecodable) and becomes the note. The source is
// decided by decideLethalSource. Throws MessageFormatError for a costmap the planner cannot use:
// missing or all-NaN learned layers, bad speed-layer names, baseline mode without any height
// information, a grid too small for the planner.
FusedCostmap fuseCostmap(Grid costmap, const Grid* local_map, const OccupancyGrid* external,
                         const CostmapPipelineConfig& config, const std::string& local_map_problem = "");

// `layer` of `src` sampled at the centre of every cell of `target` (nearest cell; NaN outside
// `src`). The lethal layer is already inflated by the footprint, so a nearest-cell sample loses
// no obstacle as long as the target cells are not coarser than the inflation radius.
Grid::Layer resampleNearest(const Grid& src, const Grid::Layer& layer, const GridGeometry& target);

// Commands: Twist with linear.x = v and angular.z = v tan(delta) / L (the bicycle model's yaw
// rate at the commanded setpoint), and the Ackermann drive (speed, steering_angle).
geometry_msgs::Twist toTwist(const Control& command, double wheelbase);
hdif::AckermannDrive toAckermann(const Control& command);

// The robot profile (config/robots/<name>.yaml, loaded under the nodelet's ~robot) as the
// controller uses it, checked as strictly as hdif/sim/robot.py checks the file: the top level
// holds only the sections that schema names, `kinematics` only its keys, each a number, and the
// keys the controller reads are all there. The other sections belong to the simulator and are
// only checked to be mappings. Throws std::invalid_argument naming the key.
struct RobotVehicle {
  BicycleParams vehicle;  // forward only, setpoint limits = the vehicle's limits
  double width_m = 0.0;   // footprint width, for the default lethal inflation radius
};
// The names the schema in hdif/sim/robot.py allows (a pytest keeps the two lists equal).
extern const std::vector<std::string> kRobotSections;
extern const std::vector<std::string> kRobotKinematicsKeys;
RobotVehicle vehicleFromRobotProfile(XmlRpc::XmlRpcValue& robot);

}  // namespace glue
}  // namespace hdif
