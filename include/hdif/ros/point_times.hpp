// Per-point times of a lidar cloud (sensor_msgs/PointCloud2) for motion compensation: which field
// names and units are accepted, in one place so a gtest pins them.
#pragma once

#include <sensor_msgs/PointCloud2.h>

#include <string>
#include <vector>

namespace hdif {
namespace glue {

// Each point's time relative to the header stamp, in seconds, row by row, from the first field
// named `time` or `t` (Velodyne's and Ouster's drivers): float32 or float64 in seconds, or uint32
// in nanoseconds (Ouster's `t`). False (and why, one line) when there is no such field, it has
// another type or count, the cloud is big-endian, or the layout disagrees with the data.
bool readPointTimes(const sensor_msgs::PointCloud2& m, std::vector<float>* times, std::string* why);

}  // namespace glue
}  // namespace hdif
