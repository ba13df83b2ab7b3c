"""Top-down pictures of a world and course, with trajectories and interventions (matplotlib, Agg)."""

from __future__ import annotations

import numpy as np

from ..grid import GridGeometry
from . import terrain

# Display colours of the ground-truth classes (terrain.CLASS_NAMES order).
_CLASS_RGB = np.array([c.colour for c in terrain.GROUND_CLASSES] + [(200, 120, 40), (30, 30, 30)]) / 255.0


def course_picture(
    world,
    path,
    trajectories=(),
    interventions=(),
    resolution: float | None = None,
    margin: float = 15.0,
    title: str | None = None,
    max_cells: int = 1600,
    labels=None,
):
    """Write a PNG of the world's ground-truth classes around its course."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    c = world.course
    x0, y0, x1, y1 = c.bounds(margin)
    span = max(x1 - x0, y1 - y0)
    res = resolution or max(span / max_cells, world.res)
    rows = int(np.ceil((x1 - x0) / res))
    cols = int(np.ceil((y1 - y0) / res))
    geom = GridGeometry(res, rows, cols, 0.5 * (x0 + x1), 0.5 * (y0 + y1))
    # Rasterise in blocks so only a few tiles are alive at a time (the world's LRU stays small).
    cls = np.zeros((rows, cols), dtype=np.uint8)
    block = max(int(world.tile_size * 2 / res), 16)
    for r0 in range(0, rows, block):
        for c0 in range(0, cols, block):
            nr, nc = min(block, rows - r0), min(block, cols - c0)
            gx, gy = geom.position(r0 + 0.5 * nr - 0.5, c0 + 0.5 * nc - 0.5)
            sub = GridGeometry(res, nr, nc, float(gx), float(gy))
            cls[r0 : r0 + nr, c0 : c0 + nc] = world.class_raster(sub)
    # grid_map index (0,0) is the (+x,+y) corner: flip both axes so +x is right, +y is up.
    # Image row i (top = highest y) is grid column i; image column j (x growing) is row rows-1-j.
    img = _CLASS_RGB[cls[::-1, :].T]
    ex0, ex1 = geom.center_x - 0.5 * geom.length_x, geom.center_x + 0.5 * geom.length_x
    ey0, ey1 = geom.center_y - 0.5 * geom.length_y, geom.center_y + 0.5 * geom.length_y
    aspect = min(max((y1 - y0) / max(x1 - x0, 1e-6), 0.3), 3.0)
    fig, ax = plt.subplots(figsize=(10, 10 * aspect), dpi=110)
    ax.imshow(img, extent=(ex0, ex1, ey0, ey1), origin="upper", interpolation="nearest")
    ax.plot(c.route[:, 0], c.route[:, 1], "w--", lw=0.8, label="route")
    ax.plot(c.waypoints[:, 0], c.waypoints[:, 1], "wo", ms=3, label="waypoints")
    for i, tr in enumerate(trajectories):
        tr = np.asarray(tr)
        if len(tr):
            ax.plot(
                tr[:, 0],
                tr[:, 1],
                lw=1.2,
                label=labels[i] if labels else (f"trajectory {i}" if len(trajectories) > 1 else "trajectory"),
            )
    if len(interventions):
        ax.plot(
            [iv.x for iv in interventions],
            [iv.y for iv in interventions],
            "r^",
            ms=8,
            label=f"interventions ({len(interventions)})",
        )
    handles = [Patch(color=_CLASS_RGB[i], label=n) for i, n in enumerate(terrain.CLASS_NAMES)]
    leg1 = ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    ax.add_artist(leg1)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"course {c.name} ({c.length:.0f} m)")
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
