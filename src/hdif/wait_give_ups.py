"""Waits the stack's nodes gave up, read from their diagnostics, for a trial's result.

A lock-step trial repeats exactly only when no node's bounded wall-time wait runs out: sim_node's
own waits (``pace_timeouts``, ``command_timeouts``) are in its result already; costmap_node's wait
for odometry to cover a cloud and for tf, and the MPPI nodelet's wait for the tick's odometry, are
counted by those nodes in their ``/diagnostics`` and copied here. Duck-typed on
diagnostic_msgs/DiagnosticStatus (``name``, ``values`` of ``key``/``value``), so it has no ROS import.

The nodes publish diagnostics once a second (ROS time), so a give-up in a trial's last second may be
missing from its result.
"""

from __future__ import annotations

import threading

# (part of the status name, counter key, label in the result). Status names: costmap_node's
# "hdif: costmap_node"; the nodelet's diagnostic_updater names it "<nodelet name>: MPPI controller".
WATCHED = (
    ("costmap_node", "odometry waits given up", "costmap_node odometry"),
    ("costmap_node", "tf waits given up", "costmap_node tf"),
    ("MPPI controller", "lock-step odometry waits given up", "mppi odometry"),
)


class WaitGiveUps:
    """The latest value of each watched counter, per status name (a node's counters only grow)."""

    def __init__(self):
        self._latest: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()  # updated on a subscriber's thread, read when the result is written

    def update(self, statuses) -> None:
        """Take the counters from an iterable of DiagnosticStatus-like objects; values that are
        not integers are ignored (a node's bug must not end the trial's record)."""
        for st in statuses:
            name = str(getattr(st, "name", ""))
            values = {str(kv.key): kv.value for kv in getattr(st, "values", ())}
            for part, key, label in WATCHED:
                if part in name and key in values:
                    try:
                        n = int(str(values[key]).strip())
                    except ValueError:
                        continue
                    if n >= 0:
                        with self._lock:
                            self._latest[(name, label)] = max(n, self._latest.get((name, label), 0))

    def as_dict(self) -> dict[str, int]:
        """{label: count} summed over the nodes that reported it; every label present (0 if none)."""
        out = {label: 0 for _, _, label in WATCHED}
        with self._lock:
            latest = dict(self._latest)
        for (_, label), n in latest.items():
            out[label] += n
        return out
