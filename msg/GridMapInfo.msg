# Wire-compatible with grid_map_msgs/GridMapInfo (same fields, same MD5).
# Header (time and frame).
Header header

# Resolution of the grid [m/cell].
float64 resolution

# Length in x-direction [m].
float64 length_x

# Length in y-direction [m].
float64 length_y

# Pose of the grid map centre in the frame defined in `header` [m]. Orientation is identity.
geometry_msgs/Pose pose
