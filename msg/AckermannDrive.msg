# Wire-compatible with ackermann_msgs/AckermannDrive.
# Desired virtual steering angle [rad] (positive to the left).
float32 steering_angle
# Desired steering angle velocity [rad/s]; 0 means as fast as possible.
float32 steering_angle_velocity
# Desired forward speed [m/s].
float32 speed
# Desired acceleration [m/s^2]; 0 means as fast as possible.
float32 acceleration
# Desired jerk [m/s^3]; 0 means as fast as possible.
float32 jerk
