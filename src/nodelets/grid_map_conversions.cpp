#include <cmath>
#include <cstdint>
#include <hdif/ros/grid_map_conversions.hpp>
#include <unordered_set>

namespace hdif {
namespace {

std::string dims(int rows, int cols) { return std::to_string(rows) + " x " + std::to_string(cols); }

}  // namespace

Grid fromMessage(const hdif::GridMap& msg, const std::vector<std::string>& layers) {
  const double res = msg.info.resolution;
  if (!(res > 0.0) || !std::isfinite(res))
    throw MessageFormatError("GridMap resolution must be finite and > 0, got " + std::to_string(res));
  // A length / resolution beyond this is a corrupt header, not a map (and lround of it is undefined).
  constexpr double kMaxCells = 1 << 20;
  const double cells_x = msg.info.length_x / res, cells_y = msg.info.length_y / res;
  if (!(std::abs(cells_x) <= kMaxCells) || !(std::abs(cells_y) <= kMaxCells))
    throw MessageFormatError("GridMap length " + std::to_string(msg.info.length_x) + " x " +
                             std::to_string(msg.info.length_y) + " m at " + std::to_string(res) +
                             " m is not a grid of at most 2^20 cells a side");
  const long rows = std::lround(cells_x);
  const long cols = std::lround(cells_y);
  if (rows < 0 || cols < 0 || std::abs(rows * res - msg.info.length_x) > 1e-6 * std::max(1.0, msg.info.length_x) ||
      std::abs(cols * res - msg.info.length_y) > 1e-6 * std::max(1.0, msg.info.length_y))
    throw MessageFormatError("GridMap length " + std::to_string(msg.info.length_x) + " x " +
                             std::to_string(msg.info.length_y) + " m is not a whole number of cells");
  if (msg.layers.size() != msg.data.size())
    throw MessageFormatError("GridMap has " + std::to_string(msg.layers.size()) + " layer names but " +
                             std::to_string(msg.data.size()) + " data arrays");
  std::unordered_set<std::string> seen;
  for (const auto& n : msg.layers)
    if (!seen.insert(n).second) throw MessageFormatError("GridMap layer name '" + n + "' is repeated");
  // uint32 on the wire: compared as such, so a huge index cannot wrap to a negative int; an empty
  // grid takes only 0 (a block copy with a negative size would read outside the buffer).
  const uint32_t outer_u = msg.outer_start_index, inner_u = msg.inner_start_index;
  if ((outer_u != 0 && outer_u >= static_cast<uint64_t>(rows)) ||
      (inner_u != 0 && inner_u >= static_cast<uint64_t>(cols)))
    throw MessageFormatError("GridMap start index (" + std::to_string(outer_u) + ", " + std::to_string(inner_u) +
                             ") outside the " + dims(rows, cols) + " buffer");
  const int outer = static_cast<int>(outer_u), inner = static_cast<int>(inner_u);

  GridGeometry g;
  g.resolution = res;
  g.rows = static_cast<int>(rows);
  g.cols = static_cast<int>(cols);
  g.center = {msg.info.pose.position.x, msg.info.pose.position.y};
  g.frame_id = msg.info.header.frame_id;
  Grid grid(g);

  std::vector<std::string> wanted = layers.empty() ? msg.layers : layers;
  for (const auto& name : wanted) {
    size_t k = 0;
    while (k < msg.layers.size() && msg.layers[k] != name) ++k;
    if (k == msg.layers.size()) throw MessageFormatError("GridMap has no layer '" + name + "'");
    const auto& arr = msg.data[k];
    const auto& d = arr.layout.dim;
    if (d.size() != 2 || d[0].label != "column_index" || d[1].label != "row_index")
      throw MessageFormatError("GridMap layer '" + name +
                               "' is not column-major (expected dims column_index, row_index)");
    if (static_cast<long>(d[0].size) != cols || static_cast<long>(d[1].size) != rows)
      throw MessageFormatError("GridMap layer '" + name + "' dims " + dims(d[1].size, d[0].size) +
                               " disagree with the info's " + dims(rows, cols));
    const size_t off = arr.layout.data_offset;
    if (arr.data.size() < off || arr.data.size() - off != static_cast<size_t>(rows * cols))
      throw MessageFormatError("GridMap layer '" + name + "' has " +
                               std::to_string(arr.data.size() - std::min(off, arr.data.size())) + " values, dims say " +
                               std::to_string(rows * cols));
    // The wire buffer is column-major like Eigen's default, so with zero start indices it maps
    // directly; otherwise storage (r, c) holds logical ((r - outer) mod rows, (c - inner) mod cols).
    Eigen::Map<const Eigen::MatrixXf> buf(arr.data.data() + off, rows, cols);
    Grid::Layer& out = grid.add(name, 0.0f);
    if (outer == 0 && inner == 0) {
      out = buf;
    } else {
      // Unroll the circular buffer with at most four block copies.
      const int r1 = g.rows - outer, c1 = g.cols - inner;
      out.topLeftCorner(r1, c1) = buf.bottomRightCorner(r1, c1);
      if (outer) out.bottomLeftCorner(outer, c1) = buf.topRightCorner(outer, c1);
      if (inner) out.topRightCorner(r1, inner) = buf.bottomLeftCorner(r1, inner);
      if (outer && inner) out.bottomRightCorner(outer, inner) = buf.topLeftCorner(outer, inner);
    }
  }
  return grid;
}

void toMessage(const Grid& grid, hdif::GridMap& msg, const std::vector<std::string>& layers,
               const std::vector<std::string>& basic_layers) {
  const GridGeometry& g = grid.geometry();
  msg.info.header.frame_id = g.frame_id;
  msg.info.resolution = g.resolution;
  msg.info.length_x = g.lengthX();
  msg.info.length_y = g.lengthY();
  msg.info.pose.position.x = g.center.x();
  msg.info.pose.position.y = g.center.y();
  msg.info.pose.orientation.x = msg.info.pose.orientation.y = msg.info.pose.orientation.z = 0.0;
  msg.info.pose.orientation.w = 1.0;
  msg.layers = layers.empty() ? grid.layers() : layers;
  msg.basic_layers = basic_layers;
  msg.data.resize(msg.layers.size());
  for (size_t k = 0; k < msg.layers.size(); ++k) {
    const Grid::Layer& l = grid.at(msg.layers[k]);
    auto& arr = msg.data[k];
    arr.layout.dim.resize(2);
    arr.layout.dim[0].label = "column_index";
    arr.layout.dim[0].size = g.cols;
    arr.layout.dim[0].stride = g.rows * g.cols;
    arr.layout.dim[1].label = "row_index";
    arr.layout.dim[1].size = g.rows;
    arr.layout.dim[1].stride = g.rows;
    arr.layout.data_offset = 0;
    arr.data.assign(l.data(), l.data() + l.size());
  }
  msg.outer_start_index = 0;
  msg.inner_start_index = 0;
}

}  // namespace hdif
