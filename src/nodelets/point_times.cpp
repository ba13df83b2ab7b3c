#include "hdif/ros/point_times.hpp"

#include <cstdint>
#include <cstring>

namespace hdif {
namespace glue {

bool readPointTimes(const sensor_msgs::PointCloud2& m, std::vector<float>* times, std::string* why) {
  const sensor_msgs::PointField* field = nullptr;
  for (const char* name : {"time", "t"}) {
    for (const auto& f : m.fields)
      if (f.name == name) {
        field = &f;
        break;
      }
    if (field) break;
  }
  if (!field) {
    *why = "no per-point time field ('time' or 't')";
    return false;
  }
  std::size_t size = 0;
  switch (field->datatype) {
    case sensor_msgs::PointField::FLOAT32:
    case sensor_msgs::PointField::UINT32:
      size = 4;
      break;
    case sensor_msgs::PointField::FLOAT64:
      size = 8;
      break;
    default:
      *why = "time field '" + field->name + "' has datatype " + std::to_string(field->datatype) +
             " (float32, float64 s or uint32 ns expected)";
      return false;
  }
  if (field->count > 1) {
    *why = "time field '" + field->name + "' has count " + std::to_string(field->count);
    return false;
  }
  if (m.is_bigendian) {
    *why = "big-endian clouds are not supported";
    return false;
  }
  if (static_cast<std::size_t>(field->offset) + size > m.point_step) {
    *why = "time field '" + field->name + "' overruns point_step";
    return false;
  }
  const std::size_t n = static_cast<std::size_t>(m.width) * m.height;
  if (n && (m.row_step < static_cast<std::size_t>(m.width) * m.point_step ||
            m.data.size() < static_cast<std::size_t>(m.row_step) * m.height)) {
    *why = "data size " + std::to_string(m.data.size()) + " disagrees with row_step " + std::to_string(m.row_step) +
           " x height " + std::to_string(m.height);
    return false;
  }
  times->resize(n);
  std::size_t i = 0;
  for (std::uint32_t r = 0; r < m.height; ++r)
    for (std::uint32_t c = 0; c < m.width; ++c, ++i) {
      const std::uint8_t* p = m.data.data() + static_cast<std::size_t>(r) * m.row_step +
                              static_cast<std::size_t>(c) * m.point_step + field->offset;
      if (field->datatype == sensor_msgs::PointField::FLOAT32) {
        std::memcpy(&(*times)[i], p, 4);
      } else if (field->datatype == sensor_msgs::PointField::FLOAT64) {
        double v;
        std::memcpy(&v, p, 8);
        (*times)[i] = static_cast<float>(v);
      } else {
        std::uint32_t ns;
        std::memcpy(&ns, p, 4);
        (*times)[i] = static_cast<float>(ns * 1e-9);
      }
    }
  return true;
}

}  // namespace glue
}  // namespace hdif
