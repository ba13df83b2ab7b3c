"""The offline learning pipeline: data sets from bags, shards, checkpoints, training, evaluation.

ROS-free: the bag readers it uses live in :mod:`hdif.ros.bags` and are imported only by the
functions that read bags.
"""
