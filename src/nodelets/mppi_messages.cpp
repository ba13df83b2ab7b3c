#include <cmath>
#include <hdif/ros/mppi_glue.hpp>
#include <hdif/ros/mppi_messages.hpp>

namespace hdif {
namespace glue {

geometry_msgs::Quaternion yawQuaternion(double yaw) {
  geometry_msgs::Quaternion q;
  q.z = std::sin(0.5 * yaw);
  q.w = std::cos(0.5 * yaw);
  return q;
}

nav_msgs::Path planPath(const std::vector<VehicleState>& states, const std::string& frame, const ros::Time& stamp) {
  nav_msgs::Path path;
  path.header.stamp = stamp;
  path.header.frame_id = frame;
  for (const VehicleState& s : states) {
    geometry_msgs::PoseStamped ps;
    ps.header = path.header;
    ps.pose.position.x = s.x;
    ps.pose.position.y = s.y;
    ps.pose.orientation = yawQuaternion(s.theta);
    path.poses.push_back(ps);
  }
  return path;
}

std::vector<int> shownRollouts(int shown, int samples) {
  std::vector<int> out;
  const int n = std::min(shown, samples);
  for (int i = 0; i < n; ++i) out.push_back(static_cast<int>(static_cast<long>(i) * samples / n));
  return out;
}

visualization_msgs::MarkerArray rolloutMarkers(const std::vector<std::vector<VehicleState>>& rollouts,
                                               const CostVolume* volume, const std::string& frame,
                                               const ros::Time& stamp, double rollouts_rate) {
  visualization_msgs::MarkerArray markers;
  const ros::Duration lifetime(rollouts_rate > 0.0 ? 2.0 / rollouts_rate : 1.0);
  for (size_t i = 0; i < rollouts.size(); ++i) {
    visualization_msgs::Marker m;
    m.header.frame_id = frame;
    m.header.stamp = stamp;
    m.ns = "rollouts";
    m.id = static_cast<int>(i);
    m.type = visualization_msgs::Marker::LINE_STRIP;
    m.action = visualization_msgs::Marker::ADD;
    m.pose.orientation.w = 1.0;
    m.scale.x = 0.04;
    m.lifetime = lifetime;
    bool blocked = false;
    for (const VehicleState& s : rollouts[i]) {
      geometry_msgs::Point q;
      q.x = s.x;
      q.y = s.y;
      m.points.push_back(q);
      if (volume && volume->lethalAt(s.x, s.y)) blocked = true;
    }
    // Blocked rollouts red, free ones green; sample 0 (the warm-started nominal) brighter.
    m.color.r = blocked ? 1.0f : 0.1f;
    m.color.g = blocked ? 0.1f : 0.8f;
    m.color.b = 0.1f;
    m.color.a = i == 0 ? 1.0f : 0.5f;
    markers.markers.push_back(m);
  }
  return markers;
}

diagnostic_msgs::DiagnosticArray watchdogDiagnostic(const std::string& node_name, const std::string& hardware_id,
                                                    const std::string& why, const ros::Time& stamp) {
  diagnostic_msgs::DiagnosticArray arr;
  arr.header.stamp = stamp;
  diagnostic_msgs::DiagnosticStatus st;
  st.level = diagnostic_msgs::DiagnosticStatus::ERROR;
  st.name = normalizeFrameId(node_name) + ": MPPI controller";
  st.hardware_id = hardware_id;
  st.message = "stopped by the watchdog during a solve: " + why;
  arr.status.push_back(st);
  return arr;
}

std::vector<std::string> fusedLayersToPublish(const Grid& fused, bool speed_layers) {
  std::vector<std::string> layers;
  for (const char* name : {"learned", "lethal", "external", "fused"})
    if (fused.has(name)) layers.push_back(name);
  if (speed_layers)
    for (const std::string& name : fused.layers())
      if (name.rfind("fused_v", 0) == 0) layers.push_back(name);
  return layers;
}

}  // namespace glue
}  // namespace hdif
