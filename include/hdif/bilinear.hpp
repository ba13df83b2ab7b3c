// Bilinear interpolation on a column-major rows x cols float layer at a continuous index
// (cell centres at integer values, as Grid::continuousIndex returns them).
//
// Explicit rules, so callers never get a silent zero:
//  - outside the map (continuous index outside [-0.5, n - 0.5) on either axis): `unknown`;
//  - within the outer half cell the edge cell's value is held (no extrapolation);
//  - a NaN neighbour counts as `unknown` (NaN = invalid cell, the caller says what that costs),
//    blended with the valid neighbours by the usual weights. A neighbour of weight 0 never matters.
#pragma once

#include <algorithm>
#include <cmath>

namespace hdif {

inline bool continuousIndexInside(double r, double c, int rows, int cols) {
  return r >= -0.5 && c >= -0.5 && r < rows - 0.5 && c < cols - 0.5;
}

inline float bilinearAtIndex(const float* data, int rows, int cols, double r, double c, float unknown) {
  if (!continuousIndexInside(r, c, rows, cols)) return unknown;  // also rejects NaN r or c
  r = std::min(std::max(r, 0.0), static_cast<double>(rows - 1));
  c = std::min(std::max(c, 0.0), static_cast<double>(cols - 1));
  const int r0 = std::min(static_cast<int>(r), std::max(rows - 2, 0));
  const int c0 = std::min(static_cast<int>(c), std::max(cols - 2, 0));
  const int r1 = std::min(r0 + 1, rows - 1);
  const int c1 = std::min(c0 + 1, cols - 1);
  const double wr = r - r0, wc = c - c0;
  auto value = [&](int rr, int cc) {
    const float v = data[static_cast<long>(cc) * rows + rr];
    return std::isnan(v) ? static_cast<double>(unknown) : static_cast<double>(v);
  };
  // Skip neighbours of zero weight so a NaN (or inf) there cannot leak in through 0 * inf.
  double acc = 0.0;
  const double w00 = (1.0 - wr) * (1.0 - wc), w10 = wr * (1.0 - wc), w01 = (1.0 - wr) * wc, w11 = wr * wc;
  if (w00 != 0.0) acc += w00 * value(r0, c0);
  if (w10 != 0.0) acc += w10 * value(r1, c0);
  if (w01 != 0.0) acc += w01 * value(r0, c1);
  if (w11 != 0.0) acc += w11 * value(r1, c1);
  return static_cast<float>(acc);
}

}  // namespace hdif
