"""hdif/costmap_grid's cells: what costmap_2d's StaticLayer reads (docs/integration.md)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

costmap_node = pytest.importorskip("hdif.ros.costmap_node", reason="needs ROS (source tools/env.sh)")


@given(
    st.integers(1, 6).flatmap(
        lambda r: st.integers(1, 6).flatmap(
            lambda c: st.tuples(
                arrays(np.float32, (r, c), elements=st.floats(-1, 2, width=32) | st.just(np.nan)),
                arrays(np.float32, (r, c), elements=st.sampled_from([0.0, 1.0])),
            )
        )
    )
)
def test_values_and_cell_order(grid):
    cost, unknown = grid
    rows, cols = cost.shape
    data = costmap_node.occupancy_from_cost(cost, unknown).ravel()  # as OccupancyGrid.data
    width = rows  # OccupancyGrid x runs along the map's x, i.e. across grid_map rows
    assert data.size == rows * cols and data.dtype == np.int8
    for iy in range(cols):
        for ix in range(width):
            # OccupancyGrid (ix, iy) from the -x, -y corner is grid_map (rows-1-ix, cols-1-iy).
            r, c = rows - 1 - ix, cols - 1 - iy
            v = data[iy * width + ix]
            if unknown[r, c] > 0.5:
                assert v == -1
            else:
                want = 50 if np.isnan(cost[r, c]) else int(np.clip(np.rint(cost[r, c] * 100.0), 0, 100))
                assert v == want
