"""hdif.wait_give_ups: the nodes' wait give-ups, read from DiagnosticStatus-like messages."""

from types import SimpleNamespace as NS

from hypothesis import given
from hypothesis import strategies as st

from hdif.wait_give_ups import WATCHED, WaitGiveUps


def _status(name, **values):
    return NS(name=name, values=[NS(key=k.replace("_", " "), value=str(v)) for k, v in values.items()])


def test_reads_each_nodes_counter_and_sums_over_nodes():
    w = WaitGiveUps()
    assert w.as_dict() == {label: 0 for _, _, label in WATCHED}
    w.update(
        [
            _status("hdif: costmap_node", odometry_waits_given_up=2, tf_waits_given_up=1, costmaps_published=40),
            _status("mppi_controller: MPPI controller", **{"lock-step odometry waits given up": 4}),
            _status("something else", odometry_waits_given_up=99),
        ]
    )
    assert w.as_dict() == {"costmap_node odometry": 2, "costmap_node tf": 1, "mppi odometry": 4}


def test_garbage_values_are_ignored_not_raised():
    w = WaitGiveUps()
    w.update([_status("hdif: costmap_node", odometry_waits_given_up="n/a", tf_waits_given_up=-3)])
    w.update([NS(name="hdif: costmap_node")])  # no values at all
    assert w.as_dict()["costmap_node odometry"] == 0 and w.as_dict()["costmap_node tf"] == 0


@given(st.lists(st.integers(min_value=0, max_value=10**6), min_size=1, max_size=20))
def test_a_counter_never_goes_down(values):
    """Messages can arrive out of order (several publishers, queues): the record keeps the largest."""
    w = WaitGiveUps()
    for v in values:
        w.update([_status("hdif: costmap_node", tf_waits_given_up=v)])
    assert w.as_dict()["costmap_node tf"] == max(values)
