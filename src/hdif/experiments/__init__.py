"""The experiment harness: the paper's evaluation rerun in the simulated proving ground.

``learning`` reruns the learning and transfer tables offline; ``closed_loop`` drives navigation
trials through the real ROS stack; ``costmap_eval`` checks the online costmap against the proving
ground's ground truth; ``demo`` is ``make demo``.
"""
