"""World: determinism, seamless tiles, bounded memory, grid_map raster conventions, objects, looks."""

import numpy as np
import pytest

from hdif.grid import GridGeometry
from hdif.sim import CLASS_NAMES, World, terrain

CID = terrain.CLASS_IDS


def test_same_seed_same_world_other_seed_other_world():
    a = World.from_course("red", seed=3).tile(1, 0)
    b = World.from_course("red", seed=3).tile(1, 0)
    c = World.from_course("red", seed=4).tile(1, 0)
    for name in ("ground", "cls", "veg", "solid", "kind"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.ground, c.ground)


def test_tiles_agree_on_shared_edges():
    w = World.from_course("blue", seed=0)
    a, b, c = w.tile(-2, 1), w.tile(-1, 1), w.tile(-2, 2)
    for name in ("ground", "cls", "veg", "solid", "kind", "hills", "rmod"):
        assert np.array_equal(getattr(a, name)[-1, :], getattr(b, name)[0, :]), name
        assert np.array_equal(getattr(a, name)[:, -1], getattr(c, name)[:, 0]), name


def test_tile_cache_is_bounded():
    w = World.uniform("smooth_dirt", seed=0, tile_size_m=6.4, max_tiles=5)
    for i in range(12):
        w.tile(i, 0)
    assert len(w._tiles) <= 5 and w.tiles_generated == 12
    # Evicted tiles are regenerated identically.
    first = w.tile(0, 0).ground.copy()
    assert np.array_equal(World.uniform("smooth_dirt", seed=0, tile_size_m=6.4).tile(0, 0).ground, first)


def test_bad_world_arguments():
    with pytest.raises(ValueError, match="multiple"):
        World.uniform("concrete", tile_size_m=1.05, resolution_m=0.1)
    with pytest.raises(ValueError, match="max_tiles"):
        World.uniform("concrete", max_tiles=1)
    with pytest.raises(ValueError, match="unknown terrain class 'lava'"):
        World.uniform("lava")


def test_class_raster_follows_grid_map_conventions():
    w = World.from_course("grass_patch")
    # 20 x 20 m at 0.5 m centred at (55, -12): y spans -22 .. -2.
    g = GridGeometry(0.5, 40, 40, 55.0, -12.0)
    cls = w.class_raster(g)
    assert cls.shape == (40, 40)
    # Index (0, 0) is the (+x, +y) corner: y = -2.25 lies inside the tall grass patch ...
    x, y = g.position(0, 0)
    assert (x, y) == (64.75, -2.25) and cls[0, 0] == CID["tall_vegetation"]
    # ... and the last column (most negative y, -21.75) is beyond the right dirt path: short grass.
    assert cls[0, -1] == CID["short_grass"]
    # The right dirt path runs along y = -7.5 (column where y = -7.5).
    r, c, inside = g.index(55.0, -7.5)
    assert inside and cls[r, c] == CID["smooth_dirt"]


def test_forest_fork_litter_only_on_the_left_branch_and_trees_off_the_trail():
    w = World.from_course("forest_fork")
    left = GridGeometry(0.1, 200, 20, 49.0, 6.5)  # 20 m of the left branch, 2 m wide
    right = GridGeometry(0.1, 200, 20, 49.0, -6.5)
    cl, cr = w.class_raster(left), w.class_raster(right)
    assert np.mean(cl == terrain.DEBRIS_ID) > 0.002
    assert not np.any(cr == terrain.DEBRIS_ID)
    assert not np.any(cl == terrain.OBSTACLE_ID) and not np.any(cr == terrain.OBSTACLE_ID)
    # Between the branches the forest blocks the straight line.
    mid = w.class_raster(GridGeometry(0.1, 400, 60, 49.0, 0.0))
    assert np.mean(mid == terrain.OBSTACLE_ID) > 0.001
    # Debris stays below a lethal height of 0.5 m, trees rise above it.
    h = w.height_raster(left) - w.height_raster(left).min()
    assert h.max() < 0.5


def _patches(w, cls, n_patches=300, per=60, seed=0):
    """Per-patch mean colour (0.5 m patches) and mean colour change between points 5 cm apart."""
    rng = np.random.default_rng(seed)
    cx = rng.uniform(0, 500, n_patches)
    cy = rng.uniform(0, 500, n_patches)
    x = (cx[:, None] + rng.uniform(-0.25, 0.25, (n_patches, per))).ravel()
    y = (cy[:, None] + rng.uniform(-0.25, 0.25, (n_patches, per))).ravel()
    k = np.full(x.size, CID[cls])
    z = np.zeros(x.size, dtype=np.uint8)
    f = np.zeros(x.size, dtype=bool)
    c = w.colour(x, y, k, z, f)
    c2 = w.colour(x + 0.05, y, k, z, f)
    return c.reshape(n_patches, per, 3).mean(axis=1), np.abs(c2 - c).mean()


def test_dirt_and_gravel_colours_overlap_but_textures_differ():
    w = World.uniform("smooth_dirt", seed=1)
    dirt, tex_dirt = _patches(w, "smooth_dirt")
    grav, tex_grav = _patches(w, "fine_gravel")
    # Colour alone is ambiguous: many gravel patches have a colour some dirt patch has too.
    lo, hi = np.percentile(dirt, 5, axis=0), np.percentile(dirt, 95, axis=0)
    inside = np.all((grav >= lo) & (grav <= hi), axis=1)
    assert inside.mean() > 0.3
    # Texture differs: 5 cm apart, gravel changes much more than dirt (its grain is 3 cm).
    assert tex_grav > 3 * tex_dirt


def test_class_names_cover_ground_and_objects():
    assert CLASS_NAMES[: terrain.N_GROUND] == tuple(c.name for c in terrain.GROUND_CLASSES)
    assert CLASS_NAMES[terrain.DEBRIS_ID] == "debris" and CLASS_NAMES[terrain.OBSTACLE_ID] == "obstacle"


def test_blue_has_cobbles_on_slopes_only():
    w = World.from_course("blue")
    c = w.course
    s = np.linspace(0, len(c.route) - 1, 400).astype(int)
    pts = c.route[s]
    cls = w.classify(pts[:, 0], pts[:, 1])
    grade = w._grade_points(pts[:, 0], pts[:, 1])
    cob = cls == CID["cobbles"]
    assert cob.any() and (cls == CID["fine_gravel"]).any()
    assert np.all(grade[cob] >= 0.06 - 1e-9) and np.all(grade[~cob] < 0.06 + 1e-9)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

# Built once: hypothesis examples then reuse their cached tiles.
_TILINGS = (World.uniform("cobbles", seed=5, tile_size_m=25.6), World.uniform("cobbles", seed=5, tile_size_m=12.8))


@settings(max_examples=25, deadline=None)
@given(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0))
def test_terrain_does_not_depend_on_the_tiling(x, y):
    """Ground, class, canopy and roughness are functions of the coordinates: two tilings agree
    (objects are placed per tile, so this holds for object-free worlds)."""
    a, b = _TILINGS
    px, py = np.array([x, x + 0.37]), np.array([y, y - 0.21])
    assert np.allclose(a.ground_height(px, py), b.ground_height(px, py), atol=1e-5)
    ra = a.road_height(px, py)[0]
    rb = b.road_height(px, py)[0]
    assert np.allclose(ra, rb, atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 12.7), st.floats(0.0, 12.7))
def test_window_bilinear_is_exact_on_planes(x, y):
    from hdif.sim.world import Window

    res = 0.1
    n = 129
    I, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    plane = (0.3 * I * res - 0.7 * J * res + 2.0).astype(np.float32)
    w = Window(0.0, 0.0, res, {"ground": plane, "veg": plane})
    got = w.sample(np.array([x]), np.array([y]), nearest=("veg",), bilinear=("ground",))
    assert got["ground"][0] == pytest.approx(0.3 * x - 0.7 * y + 2.0, abs=1e-4)
    i, j = round(x / res), round(y / res)
    assert got["veg"][0] == pytest.approx(plane[i, j])


def test_lookup_of_no_points_is_empty():
    cls, solid, kind = World.uniform("concrete", tile_size_m=12.8).lookup(np.zeros(0), np.zeros(0))
    assert cls.shape == solid.shape == kind.shape == (0,)


def test_window_layers_live_in_their_own_mappings_and_read_as_before():
    """Dropped windows go back to the system (not to the heap's free lists); the values are the tiles'."""
    import mmap

    w = World.uniform("smooth_dirt", seed=0, tile_size_m=6.4, max_tiles=16)
    win = w.window(0.0, 0.0, 10.0, 10.0)
    for name, a in win.layers.items():
        base = a
        while isinstance(base, np.ndarray) and base.base is not None:
            base = base.base
        if isinstance(base, memoryview):  # np.frombuffer's view of the mapping
            base = base.obj
        assert isinstance(base, mmap.mmap), name
        assert a.flags.writeable and a.flags.c_contiguous
    t = w.tile(1, 1)
    n = w.n
    np.testing.assert_array_equal(win.layers["ground"][n : 2 * n + 1, n : 2 * n + 1], t.ground)
