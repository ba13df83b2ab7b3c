// The MPPI nodelet's outgoing messages besides the commands (mppi_glue.hpp): the plan, the rollout
// markers for rviz, the watchdog's own diagnostic and the layers of the fused costmap it
// publishes. Pure functions of their inputs, so gtests pin each message without a ROS master.
#pragma once

#include <diagnostic_msgs/DiagnosticArray.h>
#include <geometry_msgs/Quaternion.h>
#include <nav_msgs/Path.h>
#include <ros/time.h>
#include <visualization_msgs/MarkerArray.h>

#include <hdif/bicycle.hpp>
#include <hdif/cost_volume.hpp>
#include <hdif/grid.hpp>
#include <string>
#include <vector>

namespace hdif {
namespace glue {

// The rotation about z by `yaw` (a planar heading as a message quaternion).
geometry_msgs::Quaternion yawQuaternion(double yaw);

// The planned states as a path in `frame`, every pose stamped like the path.
nav_msgs::Path planPath(const std::vector<VehicleState>& states, const std::string& frame, const ros::Time& stamp);

// Which of K samples the rviz snapshot shows: `shown` of them (at most K), spread evenly from 0
// (the warm-started nominal) on.
std::vector<int> shownRollouts(int shown, int samples);

// One LINE_STRIP a rollout (namespace "rollouts", id = its index): red where it enters a lethal
// cell of `volume`, green otherwise; rollout 0 opaque, the rest half transparent. The markers live
// two snapshot periods (1 s without a rate), so a stalled snapshot disappears from rviz.
visualization_msgs::MarkerArray rolloutMarkers(const std::vector<std::vector<VehicleState>>& rollouts,
                                               const CostVolume* volume, const std::string& frame,
                                               const ros::Time& stamp, double rollouts_rate);

// The watchdog's ERROR status, published by its own thread while the control thread is in a
// solve. `node_name` is the nodelet's name (leading slashes dropped, as diagnostic_updater does).
diagnostic_msgs::DiagnosticArray watchdogDiagnostic(const std::string& node_name, const std::string& hardware_id,
                                                    const std::string& why, const ros::Time& stamp);

// The layers of hdif/fused_costmap: learned, lethal, external, fused (those present), then the
// per-speed fused_v* layers when `speed_layers`.
std::vector<std::string> fusedLayersToPublish(const Grid& fused, bool speed_layers);

}  // namespace glue
}  // namespace hdif
