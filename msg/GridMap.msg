# Wire-compatible with grid_map_msgs/GridMap (MD5 95681e052b1f73bf87b7eb984382b401), so grid_map
# tools subscribe to hdif topics directly. Conventions: docs/design.md (column-major layers, index
# (0,0) at the (+x,+y) corner, NaN = invalid).

# Grid map header.
GridMapInfo info

# Grid map layer names.
string[] layers

# Grid map basic layer names (optional): the layers that must be valid for a cell to be valid.
string[] basic_layers

# Grid map data, one Float32MultiArray per layer, in the order of `layers`.
std_msgs/Float32MultiArray[] data

# Row start index of the circular buffer (hdif publishes 0, accepts any).
uint16 outer_start_index

# Column start index of the circular buffer (hdif publishes 0, accepts any).
uint16 inner_start_index
