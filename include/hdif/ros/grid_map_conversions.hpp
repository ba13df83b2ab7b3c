// hdif/GridMap <-> hdif::Grid, the only place in C++ that knows both (roscpp glue, not core).
//
// Follows grid_map exactly (docs/design.md): column-major layers labelled column_index/row_index,
// index (0,0) at the (+x,+y) corner, circular-buffer start indices honoured on read (the grid is
// unrolled to logical order) and written as zero, NaN = invalid.
#pragma once

#include <hdif/GridMap.h>

#include <hdif/grid.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace hdif {

// A message that cannot be interpreted; what() names the problem.
struct MessageFormatError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Decodes a GridMap. `layers` empty = all layers; otherwise only those (missing ones throw).
// Throws MessageFormatError on inconsistent sizes, labels, repeated names or bad start indices.
Grid fromMessage(const hdif::GridMap& msg, const std::vector<std::string>& layers = {});

// Encodes `grid` (all layers, or the listed ones) with zero start indices.
void toMessage(const Grid& grid, hdif::GridMap& msg, const std::vector<std::string>& layers = {},
               const std::vector<std::string>& basic_layers = {});

}  // namespace hdif
