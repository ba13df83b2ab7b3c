# Self-supervised traversability cost from the IMU: bandpower of vertical acceleration over a window.
# header.stamp is the end of the window; header.frame_id is the IMU frame.
Header header
# Normalised cost in [0, 1] (statistics of the active cost profile).
float32 cost
# Raw bandpower of z-acceleration over [f_min, f_max] [(m/s^2)^2].
float32 bandpower
# Robot speed (norm of the odometry linear velocity) over the window [m/s].
float32 speed
# Length of the window the cost was computed over [s].
float32 window_length
