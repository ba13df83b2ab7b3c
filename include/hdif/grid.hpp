// A ROS-free, Eigen-backed multi-layer grid with grid_map's geometry conventions.
//
// Conventions (identical to grid_map, see docs/design.md):
//  - `center` is the position of the map centre in the map frame; there is no rotation.
//  - rows run along x, columns along y: rows = length_x / resolution, cols = length_y / resolution.
//  - index (0,0) is the (+x,+y) corner; the row index grows toward -x, the column index toward -y.
//  - every layer is an Eigen::MatrixXf of rows x cols (column-major, as grid_map stores it).
//  - NaN marks an invalid cell.
// Circular-buffer start indices only exist on the wire: conversions unroll them, so a Grid is
// always stored with its logical (0,0) at storage (0,0).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

#include "hdif/bilinear.hpp"

namespace hdif {

struct GridGeometry {
  double resolution = 0.1;           // metres per cell
  int rows = 0;                      // cells along x
  int cols = 0;                      // cells along y
  Eigen::Vector2d center{0.0, 0.0};  // map centre in the map frame [m]
  std::string frame_id;

  double lengthX() const { return rows * resolution; }
  double lengthY() const { return cols * resolution; }
};

class Grid {
 public:
  using Layer = Eigen::MatrixXf;

  Grid() = default;
  explicit Grid(const GridGeometry& geometry) : geom_(geometry) {
    if (!(geometry.resolution > 0.0) || !std::isfinite(geometry.resolution))
      throw std::invalid_argument("Grid: resolution must be finite and > 0");
    if (geometry.rows < 0 || geometry.cols < 0) throw std::invalid_argument("Grid: rows and cols must be >= 0");
  }

  const GridGeometry& geometry() const { return geom_; }
  GridGeometry& geometry() { return geom_; }
  int rows() const { return geom_.rows; }
  int cols() const { return geom_.cols; }
  double resolution() const { return geom_.resolution; }

  // Adds (or resets) a layer filled with `value`; returns it.
  Layer& add(const std::string& name, float value = std::numeric_limits<float>::quiet_NaN()) {
    auto it = layers_.find(name);
    if (it == layers_.end()) {
      order_.push_back(name);
      it = layers_.emplace(name, Layer()).first;
    }
    it->second.setConstant(geom_.rows, geom_.cols, value);
    return it->second;
  }

  // Adds a layer from existing data (must be rows x cols).
  Layer& add(const std::string& name, const Layer& data) {
    if (data.rows() != geom_.rows || data.cols() != geom_.cols)
      throw std::invalid_argument("Grid: layer '" + name + "' is " + std::to_string(data.rows()) + "x" +
                                  std::to_string(data.cols()) + ", grid is " + std::to_string(geom_.rows) + "x" +
                                  std::to_string(geom_.cols));
    Layer& l = add(name, 0.0f);
    l = data;
    return l;
  }

  bool has(const std::string& name) const { return layers_.count(name) != 0; }

  const Layer& at(const std::string& name) const {
    auto it = layers_.find(name);
    if (it == layers_.end()) throw std::out_of_range("Grid: no layer named '" + name + "'");
    return it->second;
  }
  Layer& at(const std::string& name) {
    auto it = layers_.find(name);
    if (it == layers_.end()) throw std::out_of_range("Grid: no layer named '" + name + "'");
    return it->second;
  }

  // Layer names in insertion order.
  const std::vector<std::string>& layers() const { return order_; }

  // Position of the centre of cell (row, col).
  Eigen::Vector2d position(int row, int col) const {
    return {geom_.center.x() + 0.5 * geom_.lengthX() - (row + 0.5) * geom_.resolution,
            geom_.center.y() + 0.5 * geom_.lengthY() - (col + 0.5) * geom_.resolution};
  }

  // Continuous index of a position: cell centres sit at integer values.
  // Exposed so hot loops (MPPI rollouts) can do the arithmetic once.
  Eigen::Vector2d continuousIndex(double x, double y) const {
    const double inv = 1.0 / geom_.resolution;
    return {(geom_.center.x() + 0.5 * geom_.lengthX() - x) * inv - 0.5,
            (geom_.center.y() + 0.5 * geom_.lengthY() - y) * inv - 0.5};
  }

  // Cell containing a position; false when outside the map.
  bool index(double x, double y, int& row, int& col) const {
    const double inv = 1.0 / geom_.resolution;
    const double fr = (geom_.center.x() + 0.5 * geom_.lengthX() - x) * inv;
    const double fc = (geom_.center.y() + 0.5 * geom_.lengthY() - y) * inv;
    if (!(fr >= 0.0 && fc >= 0.0 && fr < geom_.rows && fc < geom_.cols)) return false;
    row = static_cast<int>(fr);
    col = static_cast<int>(fc);
    return true;
  }

  bool inside(double x, double y) const {
    int r, c;
    return index(x, y, r, c);
  }

  // Bilinear value of `layer` at position (x, y); `unknown` outside the map and for NaN cells
  // (rules in bilinear.hpp). Throws std::out_of_range for a missing layer.
  float interpolate(const std::string& layer, double x, double y, float unknown) const {
    const Layer& l = at(layer);
    const Eigen::Vector2d ci = continuousIndex(x, y);
    return bilinearAtIndex(l.data(), geom_.rows, geom_.cols, ci.x(), ci.y(), unknown);
  }

 private:
  GridGeometry geom_;
  std::unordered_map<std::string, Layer> layers_;
  std::vector<std::string> order_;
};

}  // namespace hdif
