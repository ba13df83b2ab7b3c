#include <algorithm>
#include <cmath>
#include <cstdio>
#include <hdif/quaternion.hpp>
#include <hdif/ros/mppi_glue.hpp>
#include <limits>
#include <stdexcept>

namespace hdif {
namespace glue {

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

std::string seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", s);
  return buf;
}

std::string layerList(const Grid& grid) {
  std::string out = "[";
  for (size_t i = 0; i < grid.layers().size(); ++i) out += (i ? ", " : "") + grid.layers()[i];
  return out + "]";
}

bool sameGeometry(const GridGeometry& a, const GridGeometry& b) {
  const double tol = 1e-6 * a.resolution;
  return a.rows == b.rows && a.cols == b.cols && std::abs(a.resolution - b.resolution) <= 1e-9 &&
         std::abs(a.center.x() - b.center.x()) <= tol && std::abs(a.center.y() - b.center.y()) <= tol;
}

}  // namespace

double yawOf(const geometry_msgs::Quaternion& q) {
  const UnitQuaternion u = unitQuaternion(q.x, q.y, q.z, q.w);
  return u.valid ? yawOfUnit(u) : std::numeric_limits<double>::quiet_NaN();
}

bool quaternionNormalised(const geometry_msgs::Quaternion& q) {
  const UnitQuaternion u = unitQuaternion(q.x, q.y, q.z, q.w);
  return u.valid && u.normalised;
}

std::string normalizeFrameId(const std::string& frame_id) {
  const size_t first = frame_id.find_first_not_of('/');
  return first == std::string::npos ? std::string() : frame_id.substr(first);
}

std::string waypointProblem(const std::vector<Eigen::Vector2d>& waypoints, double x, double y) {
  for (size_t i = 0; i < waypoints.size(); ++i) {
    const double d = std::hypot(waypoints[i].x() - x, waypoints[i].y() - y);
    if (!std::isfinite(d) || d > kMaxGoalDistance) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), "%s %zu is %.3g m away (beyond %.0f m: not a reachable goal)",
                    waypoints.size() > 1 ? "waypoint" : "goal", i, d, kMaxGoalDistance);
      return buf;
    }
  }
  return "";
}

Pose2D toPose2D(const geometry_msgs::Pose& pose) {
  return Pose2D{pose.position.x, pose.position.y, yawOf(pose.orientation)};
}

std::string staleReason(const std::string& name, bool received, double stamp, double now, double timeout) {
  if (!received) return "no " + name + " received yet";
  const double age = now - stamp;
  if (!std::isfinite(age)) return name + " stamp is not finite";
  if (age > timeout) return name + " is " + seconds(age) + " s old (timeout " + seconds(timeout) + " s)";
  if (age < -timeout) return name + " is stamped " + seconds(-age) + " s in the future";
  return "";
}

std::string odometryProblem(const nav_msgs::Odometry& odom) {
  const auto& p = odom.pose.pose.position;
  if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) return "odometry position is not finite";
  if (!std::isfinite(yawOf(odom.pose.pose.orientation))) return "odometry orientation is not a valid quaternion";
  const auto& t = odom.twist.twist;
  if (!std::isfinite(t.linear.x) || !std::isfinite(t.angular.z)) return "odometry twist is not finite";
  return "";
}

double estimateSteering(double speed, double yaw_rate, const BicycleParams& vehicle, double model_estimate,
                        double min_speed) {
  double delta = std::isfinite(model_estimate) ? model_estimate : 0.0;
  if (std::isfinite(speed) && std::isfinite(yaw_rate) && std::abs(speed) >= min_speed && std::abs(speed) > 0.0)
    delta = std::atan(vehicle.wheelbase * yaw_rate / speed);
  return std::min(std::max(delta, -vehicle.delta_max), vehicle.delta_max);
}

double lagSteering(double current, double commanded, double k_delta, double elapsed, double delta_max) {
  double d = std::isfinite(current) ? current : 0.0;
  if (std::isfinite(elapsed) && elapsed > 0.0 && std::isfinite(commanded))
    d = commanded + (d - commanded) * std::exp(-k_delta * elapsed);
  return std::min(std::max(d, -delta_max), delta_max);
}

OccupancyGrid occupancyFromMessage(const nav_msgs::OccupancyGrid& msg, const Pose2D& origin_in_map) {
  OccupancyGrid grid;
  grid.resolution = msg.info.resolution;
  grid.width = static_cast<int>(std::min<uint32_t>(msg.info.width, 1u << 30));
  grid.height = static_cast<int>(std::min<uint32_t>(msg.info.height, 1u << 30));
  grid.origin_x = origin_in_map.x;
  grid.origin_y = origin_in_map.y;
  grid.origin_yaw = origin_in_map.yaw;
  grid.data = msg.data;
  try {
    grid.validate();
  } catch (const std::invalid_argument& e) {
    throw MessageFormatError(std::string("external costmap: ") + e.what());
  }
  return grid;
}

LethalSource parseLethalSource(const std::string& name) {
  if (name == "auto") return LethalSource::kAuto;
  if (name == "costmap") return LethalSource::kCostmap;
  if (name == "local_map") return LethalSource::kLocalMap;
  if (name == "none") return LethalSource::kNone;
  throw std::invalid_argument("lethal_source must be one of auto, costmap, local_map, none; got '" + name + "'");
}

void CostmapPipelineConfig::validate() const {
  fusion.validate();
  lethal.validate();
  if (!(min_confidence >= 0.0 && min_confidence <= 1.0))
    throw std::invalid_argument("min_confidence must be in [0, 1]");
}

Grid::Layer resampleNearest(const Grid& src, const Grid::Layer& layer, const GridGeometry& target) {
  if (layer.rows() != src.rows() || layer.cols() != src.cols())
    throw std::invalid_argument("resampleNearest: layer is not the source grid's size");
  Grid tgt(target);
  Grid::Layer out(target.rows, target.cols);
  for (int c = 0; c < target.cols; ++c)
    for (int r = 0; r < target.rows; ++r) {
      const Eigen::Vector2d p = tgt.position(r, c);
      int sr, sc;
      out(r, c) = src.index(p.x(), p.y(), sr, sc) ? layer(sr, sc) : kNaN;
    }
  return out;
}

const char* toString(LethalFrom from) {
  if (from == LethalFrom::kCostmap) return "costmap";
  if (from == LethalFrom::kLocalMap) return "local_map";
  return "";
}

bool hasHeightLayers(const Grid& grid, const LethalConfig& lethal) {
  return grid.has(lethal.height_max_layer) && grid.has(lethal.ground_layer);
}

LethalDecision decideLethalSource(LethalSource source, bool costmap_heights, const LocalMapStatus& local_map,
                                  const LethalConfig& lethal) {
  const std::string heights = "'" + lethal.height_max_layer + "' and '" + lethal.ground_layer + "'";
  const bool from_costmap = source == LethalSource::kAuto || source == LethalSource::kCostmap;
  if (from_costmap && costmap_heights) return {LethalFrom::kCostmap, ""};
  if (source == LethalSource::kCostmap) return {LethalFrom::kNone, "costmap has no " + heights + " layers"};
  if (source == LethalSource::kNone) return {LethalFrom::kNone, "lethal_source is 'none'"};
  // auto without height layers in the costmap, or local_map.
  if (!local_map.received)
    return {LethalFrom::kNone,
            std::string(source == LethalSource::kAuto ? "costmap has no " + heights + " layers and " : "") +
                "no local map received"};
  if (!local_map.problem.empty()) return {LethalFrom::kNone, local_map.problem};
  return {LethalFrom::kLocalMap, ""};
}

bool lethalWantsLocalMap(LethalSource source, bool costmap_heights) {
  return decideLethalSource(source, costmap_heights, {true, ""}, LethalConfig()).from == LethalFrom::kLocalMap;
}

std::string localMapProblem(const Grid& local_map, const std::string& costmap_frame, const LethalConfig& lethal) {
  if (local_map.geometry().frame_id != costmap_frame)
    return "local map is in frame '" + local_map.geometry().frame_id + "', costmap in '" + costmap_frame + "'";
  if (!hasHeightLayers(local_map, lethal))
    return "local map has no '" + lethal.height_max_layer + "' and '" + lethal.ground_layer + "' layers";
  return "";
}

namespace {

// The learned layers the fusion will read (`speeds`: the speed layers among them). Refuses a
// costmap without one, or with one that holds no finite cell.
std::vector<std::string> learnedLayers(const Grid& costmap, const FusionConfig& fusion,
                                       std::vector<SpeedLayer>* speeds) {
  try {
    if (fusion.use_speed_layers) *speeds = findSpeedLayers(costmap, fusion.learned_prefix);
  } catch (const std::invalid_argument& e) {
    throw MessageFormatError(std::string("costmap: ") + e.what());
  }
  std::vector<std::string> learned;
  for (const SpeedLayer& s : *speeds) learned.push_back(s.name);
  if (costmap.has(fusion.learned_fallback)) learned.push_back(fusion.learned_fallback);
  if (!fusion.use_learned) return learned;
  if (learned.empty())
    throw MessageFormatError("costmap has no learned cost layer (neither '" + fusion.learned_prefix + "<speed>' nor '" +
                             fusion.learned_fallback + "') among " + layerList(costmap));
  // A layer without a single valid cell is a broken producer, not an unexplored world (that is
  // what the `unknown` layer says): refuse it rather than plan on the unknown cost everywhere.
  for (const std::string& name : learned)
    if (!costmap.at(name).array().isFinite().any())
      throw MessageFormatError("costmap layer '" + name + "' has no finite cell (all NaN or infinite)");
  return learned;
}

// NaN (unknown to the fusion) in every learned layer where `unknown` holds.
void markUnknown(Grid& costmap, const std::vector<std::string>& learned,
                 const Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic>& unknown) {
  const Grid::Layer nan = Grid::Layer::Constant(costmap.rows(), costmap.cols(), kNaN);
  for (const std::string& name : learned) costmap.at(name) = unknown.select(nan, costmap.at(name));
}

// The producer's unknown mask (its fill value is replaced by this planner's unknown cost) and the
// confidence threshold (NaN compares false, so a NaN confidence is unknown).
void applyUnknownAndConfidence(Grid& costmap, const std::vector<std::string>& learned,
                               const CostmapPipelineConfig& config) {
  if (!config.unknown_layer.empty() && costmap.has(config.unknown_layer))
    markUnknown(costmap, learned, costmap.at(config.unknown_layer).array() >= 0.5f);
  if (config.min_confidence > 0.0 && !config.confidence_layer.empty() && costmap.has(config.confidence_layer))
    markUnknown(costmap, learned,
                !(costmap.at(config.confidence_layer).array() >= static_cast<float>(config.min_confidence)));
}

// The lethal-height layer from the decided source (empty `lethal_from` and a note when none).
Grid::Layer lethalFromSource(const Grid& costmap, const Grid* local_map, const std::string& local_map_problem,
                             const CostmapPipelineConfig& config, FusedCostmap* out) {
  const LethalConfig& lc = config.lethal;
  const GridGeometry geom = costmap.geometry();
  LocalMapStatus local{local_map != nullptr || !local_map_problem.empty(), local_map_problem};
  if (local_map && local.problem.empty()) local.problem = localMapProblem(*local_map, geom.frame_id, lc);
  const LethalDecision decision = decideLethalSource(config.lethal_source, hasHeightLayers(costmap, lc), local, lc);
  out->lethal_from = toString(decision.from);
  out->note = decision.note;
  if (decision.from == LethalFrom::kCostmap) return lethalLayer(costmap, lc);
  if (decision.from != LethalFrom::kLocalMap) return Grid::Layer();
  const Grid::Layer l = lethalLayer(*local_map, lc);
  return sameGeometry(local_map->geometry(), geom) ? l : resampleNearest(*local_map, l, geom);
}

// Infinite learned costs become lethal cells (and unknown learned ones underneath), in every
// speed layer, whichever layer held the infinity. Returns how many cells that was.
int infiniteToLethal(Grid& costmap, const std::vector<std::string>& learned, bool have_lethal, Grid::Layer* lethal) {
  const int rows = costmap.rows(), cols = costmap.cols();
  Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> infinite =
      Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic>::Constant(rows, cols, false);
  for (const std::string& name : learned) infinite = infinite || costmap.at(name).array().isInf();
  const int cells = static_cast<int>(infinite.count());
  if (cells == 0) return 0;
  if (!have_lethal) *lethal = Grid::Layer::Constant(rows, cols, kNaN);
  *lethal = infinite.select(Grid::Layer::Ones(rows, cols), *lethal);
  markUnknown(costmap, learned, infinite);
  return cells;
}

}  // namespace

FusedCostmap fuseCostmap(Grid costmap, const Grid* local_map, const OccupancyGrid* external,
                         const CostmapPipelineConfig& config, const std::string& local_map_problem) {
  config.validate();
  const GridGeometry geom = costmap.geometry();
  if (geom.rows < 2 || geom.cols < 2)
    throw MessageFormatError("costmap is " + std::to_string(geom.rows) + " x " + std::to_string(geom.cols) +
                             " cells; the planner needs at least 2 x 2");
  const FusionConfig& fusion = config.fusion;
  std::vector<SpeedLayer> speeds;
  const std::vector<std::string> learned = learnedLayers(costmap, fusion, &speeds);
  applyUnknownAndConfidence(costmap, learned, config);

  FusedCostmap out;
  Grid::Layer lethal = lethalFromSource(costmap, local_map, local_map_problem, config, &out);
  if (!fusion.use_learned && out.lethal_from.empty() && !external)
    throw MessageFormatError("baseline mode (use_learned_cost false) has nothing to plan on: " + out.note);
  if (fusion.use_learned) out.infinite_cells = infiniteToLethal(costmap, learned, !out.lethal_from.empty(), &lethal);
  const bool have_lethal = !out.lethal_from.empty() || out.infinite_cells > 0;
  if (fusion.masksUncertainty() && costmap.has(fusion.uncertainty_layer)) {
    const Grid::Layer& u = costmap.at(fusion.uncertainty_layer);
    out.uncertain_cells = static_cast<int>(uncertainUnknown(u, fusion.uncertainty_unknown_above).count());
    out.uncertainty_nonfinite_cells = static_cast<int>((!u.array().isFinite()).count());
  }

  try {
    OutsideCosts outside;
    out.grid = fuseCostmaps(geom, &costmap, have_lethal ? &lethal : nullptr, external, fusion, &outside);
    if (!learned.empty())
      out.grid.add("learned",
                   costmap.at(costmap.has(fusion.learned_fallback) ? fusion.learned_fallback : speeds.front().name));
    out.volume = CostVolume::fromFused(out.grid, static_cast<float>(fusion.effectiveUnknownCost()),
                                       fusion.holdsMapEdge(), &outside);
  } catch (const std::invalid_argument& e) {
    throw MessageFormatError(std::string("costmap: ") + e.what());
  }
  return out;
}

geometry_msgs::Twist toTwist(const Control& command, double wheelbase) {
  geometry_msgs::Twist t;
  t.linear.x = command.v_des;
  t.angular.z = command.v_des * std::tan(command.delta_des) / wheelbase;
  return t;
}

hdif::AckermannDrive toAckermann(const Control& command) {
  hdif::AckermannDrive d;
  d.speed = static_cast<float>(command.v_des);
  d.steering_angle = static_cast<float>(command.delta_des);
  return d;
}

const std::vector<std::string> kRobotSections = {"name",   "description", "kinematics", "suspension", "lidar",
                                                 "camera", "imu",         "odometry",   "safety"};
const std::vector<std::string> kRobotKinematicsKeys = {
    "wheelbase_m",    "track_m", "max_speed_mps", "max_reverse_mps", "max_steer_rad", "max_steer_rate_radps",
    "max_accel_mps2", "k_v",     "k_steer",       "length_m",        "width_m",       "rear_overhang_m",
    "slope_gain"};

namespace {

bool known(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

double profileNumber(XmlRpc::XmlRpcValue& section, const std::string& key) {
  const std::string where = "robot profile: kinematics." + key;
  if (!section.hasMember(key)) throw std::invalid_argument(where + ": missing");
  XmlRpc::XmlRpcValue& v = section[key];
  double x = 0.0;
  if (v.getType() == XmlRpc::XmlRpcValue::TypeDouble)
    x = static_cast<double>(v);
  else if (v.getType() == XmlRpc::XmlRpcValue::TypeInt)
    x = static_cast<int>(v);
  else
    throw std::invalid_argument(where + ": expected a number");
  if (!std::isfinite(x)) throw std::invalid_argument(where + ": expected a finite number");
  return x;
}

}  // namespace

RobotVehicle vehicleFromRobotProfile(XmlRpc::XmlRpcValue& robot) {
  if (robot.getType() != XmlRpc::XmlRpcValue::TypeStruct)
    throw std::invalid_argument("robot profile: expected a mapping at the top level");
  for (auto it = robot.begin(); it != robot.end(); ++it) {
    if (!known(kRobotSections, it->first)) throw std::invalid_argument("robot profile: unknown key " + it->first);
    const bool text = it->first == "name" || it->first == "description";
    const auto type = it->second.getType();
    if (text && type != XmlRpc::XmlRpcValue::TypeString)
      throw std::invalid_argument("robot profile: " + it->first + ": expected a string");
    if (!text && type != XmlRpc::XmlRpcValue::TypeStruct)
      throw std::invalid_argument("robot profile: " + it->first + ": expected a mapping");
  }
  if (!robot.hasMember("kinematics")) throw std::invalid_argument("robot profile: missing section kinematics");
  XmlRpc::XmlRpcValue& k = robot["kinematics"];
  for (auto it = k.begin(); it != k.end(); ++it) {
    if (!known(kRobotKinematicsKeys, it->first))
      throw std::invalid_argument("robot profile: kinematics: unknown key " + it->first);
    profileNumber(k, it->first);  // every key a number, read or not, as the Python loader requires
  }
  RobotVehicle out;
  BicycleParams& v = out.vehicle;
  v.wheelbase = profileNumber(k, "wheelbase_m");
  v.k_v = profileNumber(k, "k_v");
  v.k_delta = profileNumber(k, "k_steer");
  v.v_min = 0.0;  // forward only, as in the paper: the setpoint noise never reverses
  v.v_max = profileNumber(k, "max_speed_mps");
  v.delta_max = profileNumber(k, "max_steer_rad");
  v.v_des_min = 0.0;
  v.v_des_max = v.v_max;
  v.delta_des_max = v.delta_max;
  out.width_m = profileNumber(k, "width_m");
  v.validate();
  return out;
}

}  // namespace glue
}  // namespace hdif
