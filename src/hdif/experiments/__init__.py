"""The experiment harness: the paper's evaluation rerun in the simulated proving ground.

``registry`` lists every ``hdif experiment NAME`` and dispatches to it. ``learning`` reruns the
learning and transfer tables offline; ``speed`` the speed table (ROS-free). The navigation trials
are cut in three: ``trials`` (a trial's definition, driving it through roslaunch, its cache and
code digest), ``reports`` (rows, intervals, tables, figures) and ``navigation`` (the paper's
navigation experiments and their shared planner settings), with ``tuning`` choosing settings on
seeds no report uses. ``costmap_eval`` checks the online costmap against the proving ground's
ground truth; ``demo`` is ``make demo``.
"""
