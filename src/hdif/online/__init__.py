"""Online self-supervised adaptation (docs/online.md): samples formed while driving, a bounded
replay buffer mixing them with the prior data set. ROS-free."""
