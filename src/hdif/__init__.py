"""hdif: self-supervised, speed-aware traversability costmaps for off-road vehicles.

The package's core modules are ROS-free; ROS glue lives in :mod:`hdif.ros`.
"""

__version__ = "0.1.0"
