"""Multi-resolution map: Kalman fusion, level of detail, layer sums, rolling buffer, state.

Map: 3 layers (cells 0.4, 0.2, 0.1 m), 64 finest cells per side; the window starts at world
(0, 0), so at start the memory layout equals the world order.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from navcore.config import MapConfig
from navcore.geometry import nadir_pose
from navcore.mapping import MultiResolutionMap
from navcore.types import PoseStamped, RangeImage

CFG = MapConfig(layers=3, resolution=0.1, size=64)
A = (1.05, 2.35)          # centre of finest cell row 23, col 10
A_CELL = {2: (23, 10), 1: (11, 5), 0: (5, 2)}


def fuse(m, xyz, var, footprint=0.05):
    xyz = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
    n = len(xyz)
    return m.fuse_points(xyz, np.broadcast_to(np.asarray(var, float), (n,)).copy(),
                         np.broadcast_to(np.asarray(footprint, float), (n,)).copy())


def at(view, x, y):
    """Value of a view's elevation at world (x, y) (NaN outside the view)."""
    c = int(np.floor((x - view.origin[0]) / view.resolution + 0.5))
    r = int(np.floor((y - view.origin[1]) / view.resolution + 0.5))
    n = view.elevation.shape[0]
    return view.elevation[r, c] if 0 <= r < n and 0 <= c < n else np.nan


# --------------------------------------------------------------------------- geometry
def test_layers_origin_and_cell_of_a_point():
    m = MultiResolutionMap(CFG)
    assert [layer.resolution for layer in m.layers] == pytest.approx([0.4, 0.2, 0.1])
    assert [layer.size for layer in m.layers] == [16, 32, 64]
    assert m.origin(2) == pytest.approx((0.05, 0.05))
    assert m.origin(1) == pytest.approx((0.1, 0.1))
    assert m.origin(0) == pytest.approx((0.2, 0.2))
    assert m.center() == pytest.approx((3.2, 3.2))
    assert fuse(m, [[*A, 2.0]], 0.01) == 1
    for k, (r, c) in A_CELL.items():
        v = m.view(k)
        assert v.count[r, c] == 1 and v.count.sum() == 1
        assert v.elevation[r, c] == pytest.approx(2.0)
        assert at(v, *A) == pytest.approx(2.0)


# --------------------------------------------------------------------------- fusion
@pytest.mark.parametrize("n", [1, 4, 25])
def test_n_equal_measurements_give_mean_and_var_over_n(n):
    m = MultiResolutionMap(CFG)
    assert fuse(m, np.tile([*A, 2.0], (n, 1)), 0.01) == n
    for k, (r, c) in A_CELL.items():
        v = m.view(k)
        assert v.elevation[r, c] == pytest.approx(2.0, abs=1e-6)
        assert v.variance[r, c] == pytest.approx(0.01 / n, rel=1e-5)
        assert v.count[r, c] == n
    assert m.points_fused == n and m.points_rejected == 0


def test_two_measurements_give_inverse_variance_weighted_mean():
    # (1 / 0.01 + 2 / 0.04) / (1 / 0.01 + 1 / 0.04) = 150 / 125 = 1.2; variance 1 / 125
    m = MultiResolutionMap(CFG)
    fuse(m, [[*A, 1.0], [*A, 2.0]], [0.01, 0.04])
    v = m.view()
    r, c = A_CELL[2]
    assert v.elevation[r, c] == pytest.approx(1.2, abs=1e-6)
    assert v.variance[r, c] == pytest.approx(0.008, rel=1e-5)
    assert m.view(0).elevation[A_CELL[0]] == pytest.approx(1.2, abs=1e-6)


def test_sequential_kalman_updates_of_the_base_equal_one_batch():
    rng = np.random.default_rng(3)
    z = rng.normal(5.0, 0.1, 9)
    var = rng.uniform(0.001, 0.05, 9)
    seq = MultiResolutionMap(CFG)
    for zi, vi in zip(z, var):
        fuse(seq, [[*A, zi]], vi)
    expect = np.sum(z / var) / np.sum(1 / var)
    assert seq.view(0).elevation[A_CELL[0]] == pytest.approx(expect, abs=1e-5)
    for k, rc in A_CELL.items():
        assert seq.view(k).variance[rc] == pytest.approx(1 / np.sum(1 / var), rel=1e-4)
        assert seq.view(k).count[rc] == 9


def test_two_measurements_in_two_frames_give_the_weighted_mean_at_every_layer():
    """The same two measurements as above, one per frame (as a flight delivers them): every
    layer's elevation is still the inverse-variance weighted mean 1.2, as for one batch;
    the order of fusion must not matter."""
    for order in ((0, 1), (1, 0)):
        m = MultiResolutionMap(CFG)
        z, var = (1.0, 2.0), (0.01, 0.04)
        for i in order:
            fuse(m, [[*A, z[i]]], var[i])
        for k, rc in A_CELL.items():
            assert m.view(k).elevation[rc] == pytest.approx(1.2, abs=1e-5), (order, k)


def block_wmean(x, y, z, w, cell, n):
    """Weighted mean of z per world cell of size `cell` in an n x n grid from (0, 0)."""
    idx = np.floor(y / cell).astype(int) * n + np.floor(x / cell).astype(int)
    sw = np.bincount(idx, w, n * n)
    swz = np.bincount(idx, w * z, n * n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (swz / sw).reshape(n, n), sw.reshape(n, n) > 0


def test_layer_elevation_is_weighted_mean_of_its_cell_and_sum_of_layers():
    """One batch of scattered points: the elevation at layer k is each layer-k cell's
    weighted mean (the coarser estimate where the cell itself has no point), and equals the
    sum of the stored layers 0..k."""
    rng = np.random.default_rng(0)
    n_pts = 12000
    x, y = rng.uniform(0, 6.4, n_pts), rng.uniform(0, 6.4, n_pts)
    z = np.sin(x) + 0.3 * y + rng.normal(0, 0.05, n_pts)
    var = rng.uniform(0.001, 0.01, n_pts)
    m = MultiResolutionMap(CFG)
    assert fuse(m, np.c_[x, y, z], var) == n_pts
    expect = None
    for k, (cell, n) in enumerate([(0.4, 16), (0.2, 32), (0.1, 64)]):
        mean, seen = block_wmean(x, y, z, 1 / var, cell, n)
        if expect is None:
            expect = mean
        else:
            up = np.repeat(np.repeat(expect, 2, 0), 2, 1)
            expect = np.where(seen, mean, up)
        v = m.view(k)
        assert (~seen).sum() < n * n  # some finest cells hold no point
        np.testing.assert_array_equal(v.count > 0, seen)
        np.testing.assert_allclose(v.elevation, expect, atol=1e-4)
        # the stored layers are the base and residuals: their sum is the elevation
        total = sum(np.kron(m.layers[j].mean, np.ones((2 ** (k - j),) * 2)) for j in range(k + 1))
        np.testing.assert_allclose(v.elevation, total, atol=1e-5)
    # residual layers are small compared with the base
    assert np.abs(m.layers[2].mean).max() < np.abs(m.layers[0].mean).max()


# --------------------------------------------------------------------------- level of detail
@pytest.mark.parametrize("footprint, finest_layer", [
    (0.05, 2), (0.1, 2), (0.15, 1), (0.2, 1), (0.3, 0), (0.4, 0), (2.0, 0)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_coarse_measurement_updates_only_layers_down_to_its_resolution(
        footprint, finest_layer, dtype):
    m = MultiResolutionMap(CFG)
    pts = np.array([[*A, 3.0]], dtype)
    assert m.fuse_points(pts, np.array([0.01], dtype), np.array([footprint], dtype)) == 1
    for k, layer in enumerate(m.layers):
        expected = 1 if k <= finest_layer else 0
        assert layer.count.sum() == expected, f"layer {k}"
        if not expected:
            assert not layer.mean.any() and not layer.var.any()
    # the finest view still knows the height there, from the coarse layer
    assert at(m.view(2), *A) == pytest.approx(3.0)


def test_coarse_measurement_leaves_finer_layers_untouched():
    m = MultiResolutionMap(CFG)
    fuse(m, np.tile([*A, 1.0], (4, 1)), 0.01, footprint=0.05)
    fine_before = [(m.layers[k].mean.copy(), m.layers[k].var.copy(), m.layers[k].count.copy())
                   for k in (1, 2)]
    fuse(m, [[*A, 2.0]], 0.01, footprint=0.35)   # layer 0 only
    for k, (mean, var, cnt) in zip((1, 2), fine_before):
        np.testing.assert_array_equal(m.layers[k].mean, mean)
        np.testing.assert_array_equal(m.layers[k].var, var)
        np.testing.assert_array_equal(m.layers[k].count, cnt)
    assert m.view(0).count[A_CELL[0]] == 5
    assert m.view(0).elevation[A_CELL[0]] == pytest.approx((4 * 1.0 + 2.0) / 5, abs=1e-6)
    # finest elevation = new base + unchanged (zero) residuals
    assert at(m.view(2), *A) == pytest.approx(1.2, abs=1e-6)


def test_mixed_batch_levels_of_detail():
    m = MultiResolutionMap(CFG)
    b = (4.45, 0.65)                            # another coarse cell
    pts = np.array([[*A, 1.0], [*b, 2.0]])
    m.fuse_points(pts, np.array([0.01, 0.01]), np.array([0.05, 0.3]))
    assert m.view(2).count[A_CELL[2]] == 1
    rb, cb = int(b[1] / 0.1), int(b[0] / 0.1)
    assert m.view(2).count[rb, cb] == 0 and m.view(1).count[rb // 2, cb // 2] == 0
    assert m.view(0).count[rb // 4, cb // 4] == 1
    assert at(m.view(2), *b) == pytest.approx(2.0)


# --------------------------------------------------------------------------- rejection
def test_invalid_points_are_rejected_and_counted():
    good = [1.05, 2.35, 1.0]
    rows = [  # (point, var, footprint)
        (good, 0.01, 0.05),
        ([np.nan, 2.35, 1.0], 0.01, 0.05),
        ([1.05, np.nan, 1.0], 0.01, 0.05),
        ([1.05, 2.35, np.nan], 0.01, 0.05),
        ([1.05, 2.35, np.inf], 0.01, 0.05),
        ([np.inf, 2.35, 1.0], 0.01, 0.05),
        ([1.05, -np.inf, 1.0], 0.01, 0.05),
        (good, 0.0, 0.05),
        (good, -0.01, 0.05),
        (good, np.nan, 0.05),
        (good, np.inf, 0.05),
        (good, 2.0, 0.05),           # above max_height_var 1.0
        (good, 0.01, np.nan),
        ([-0.01, 2.35, 1.0], 0.01, 0.05),   # west of the window
        ([6.4, 2.35, 1.0], 0.01, 0.05),     # first cell east of it
        ([1.05, 6.45, 1.0], 0.01, 0.05),
        ([1.05, -3.0, 1.0], 0.01, 0.05),
        ([1e10, 2.35, 1.0], 0.01, 0.05),
        ([-1e10, -1e10, 1.0], 0.01, 0.05),
    ]
    m = MultiResolutionMap(CFG)
    pts = np.array([r[0] for r in rows], float)
    var = np.array([r[1] for r in rows], float)
    fp = np.array([r[2] for r in rows], float)
    assert m.fuse_points(pts, var, fp) == 1
    assert m.points_rejected == len(rows) - 1 and m.points_fused == 1
    for layer in m.layers:
        for a in (layer.mean, layer.var):
            assert np.isfinite(a).all()
        assert layer.count.sum() == 1
    assert at(m.view(), 1.05, 2.35) == pytest.approx(1.0)
    # nothing at all valid
    assert m.fuse_points(pts[1:], var[1:], fp[1:]) == 0
    assert m.points_rejected == 2 * (len(rows) - 1)


def test_window_edges_are_half_open():
    m = MultiResolutionMap(CFG)
    pts = np.array([[0.0, 0.0, 1.0], [6.3999, 6.3999, 2.0], [6.4, 1.0, 3.0], [1.0, 6.4, 3.0]])
    assert m.fuse_points(pts, np.full(4, 0.01), np.full(4, 0.05)) == 2
    v = m.view()
    assert v.elevation[0, 0] == pytest.approx(1.0)
    assert v.elevation[63, 63] == pytest.approx(2.0)


def test_fuse_range_image_uses_its_arrays():
    m = MultiResolutionMap(CFG)
    pts = np.full((2, 3, 3), np.nan, np.float32)
    pts[0, 0] = (1.05, 2.35, 1.5)
    pts[1, 2] = (3.05, 3.05, 0.5)
    var = np.full((2, 3), 0.01, np.float32)
    fp = np.full((2, 3), 0.05, np.float32)
    img = RangeImage(0, PoseStamped(0, nadir_pose(3, 3, 5)), pts, var, fp)
    assert m.fuse(img) == 2
    assert m.points_rejected == 4
    assert at(m.view(), 1.05, 2.35) == pytest.approx(1.5)
    assert at(m.view(), 3.05, 3.05) == pytest.approx(0.5)


# --------------------------------------------------------------------------- rolling buffer
def surface(x, y):
    return 0.5 * np.sin(0.7 * x) + 0.2 * np.cos(1.3 * y) + 0.05 * x


def fill(m, rng, n=30000):
    res, size = m.resolution, m.cfg.size
    x0, y0 = m.start * res
    x = rng.uniform(x0, x0 + size * res, n)
    y = rng.uniform(y0, y0 + size * res, n)
    return fuse(m, np.c_[x, y, surface(x, y)], rng.uniform(0.001, 0.01, n))


def views(m):
    return [m.view(k) for k in range(m.n_layers)]


def compare_by_world_cell(before, after):
    """For one layer: arrays of (before, after) values on the global cells both windows
    hold, and the after-values on cells only the new window holds."""
    res = before.resolution
    g0 = np.rint(np.array(before.origin) / res - 0.5).astype(int)   # global (col, row) of [0, 0]
    g1 = np.rint(np.array(after.origin) / res - 0.5).astype(int)
    n = before.elevation.shape[0]
    d = g1 - g0
    rows, cols = np.indices((n, n))
    bc, br = cols + d[0], rows + d[1]          # index into `before` of each `after` cell
    both = (bc >= 0) & (bc < n) & (br >= 0) & (br < n)
    return before, after, both, br, bc


def test_move_keeps_every_global_cell_and_empties_entering_cells():
    rng = np.random.default_rng(1)
    m = MultiResolutionMap(CFG)
    fill(m, rng)
    before = views(m)
    assert all(np.isfinite(v.elevation).all() for v in before)
    m.move_to(4.45, 4.05)                      # window start (12, 8) finest cells
    np.testing.assert_array_equal(m.start, [12, 8])
    assert m.center() == pytest.approx((4.4, 4.0))
    after = views(m)
    for k, (b, a) in enumerate(zip(before, after)):
        assert a.origin == pytest.approx((b.origin[0] + 1.2, b.origin[1] + 0.8))
        _, _, both, br, bc = compare_by_world_cell(b, a)
        assert both.sum() == (64 - 12 >> (2 - k)) * (64 - 8 >> (2 - k))
        np.testing.assert_array_equal(a.elevation[both], b.elevation[br[both], bc[both]])
        np.testing.assert_array_equal(a.variance[both], b.variance[br[both], bc[both]])
        np.testing.assert_array_equal(a.count[both], b.count[br[both], bc[both]])
        assert (a.count[~both] == 0).all()
        assert np.isnan(a.elevation[~both]).all()
    # same world points, same values
    for x, y in [(1.27, 0.83), (3.33, 4.44), (6.37, 6.33), (2.01, 5.07)]:
        for k in range(3):
            assert at(after[k], x, y) == at(before[k], x, y)
    # back again: what re-enters is empty, the rest unchanged
    m.move_to(3.25, 3.25)
    np.testing.assert_array_equal(m.start, [0, 0])
    back = views(m)
    for k, (b, c) in enumerate(zip(before, back)):
        s = 2 - k
        kept = np.zeros_like(b.count, bool)
        kept[8 >> s:, 12 >> s:] = True
        np.testing.assert_array_equal(c.elevation[kept], b.elevation[kept])
        assert (c.count[~kept] == 0).all()
        assert np.isnan(c.elevation[~kept]).all()


def test_new_data_after_move_lands_in_its_world_cell():
    m = MultiResolutionMap(CFG)
    m.move_to(-2.0, -3.0)
    np.testing.assert_array_equal(m.start, [-52, -64])
    assert m.origin(2) == pytest.approx((-5.15, -6.35))
    assert fuse(m, [[-1.23, -0.77, 5.0]], 0.01) == 1
    v = m.view()
    assert v.elevation[56, 39] == pytest.approx(5.0)   # global cell (-8, -13)
    assert at(v, -1.25, -0.75) == pytest.approx(5.0)
    assert fuse(m, [[1.25, 0.0, 1.0]], 0.01) == 0       # east of the window [-5.2, 1.2)
    # wrapped memory: move by a non-multiple of the size and fill; every value by world xy
    rng = np.random.default_rng(2)
    m.move_to(10.07, -7.93)
    fill(m, rng, 40000)
    v = m.view()
    xs, ys = np.meshgrid(v.origin[0] + 0.1 * np.arange(64), v.origin[1] + 0.1 * np.arange(64))
    seen = v.count > 0
    assert seen.mean() > 0.99
    np.testing.assert_allclose(v.elevation[seen], surface(xs, ys)[seen], atol=0.06)


def test_move_beyond_window_forgets_everything():
    rng = np.random.default_rng(4)
    m = MultiResolutionMap(CFG)
    fill(m, rng)
    m.move_to(3.25 + 6.5, 3.25)
    assert all((layer.count == 0).all() for layer in m.layers)
    assert all(np.isnan(v.elevation).all() for v in views(m))
    m.move_to(3.25, 3.25)
    assert all(np.isnan(v.elevation).all() for v in views(m))


def test_small_move_within_coarsest_cell_does_nothing():
    rng = np.random.default_rng(5)
    m = MultiResolutionMap(CFG)
    fill(m, rng)
    before = views(m)
    m.move_to(3.25 + 0.15, 3.25 - 0.02)        # target start rounds to the same coarse cell
    np.testing.assert_array_equal(m.start, [0, 0])
    for b, a in zip(before, views(m)):
        np.testing.assert_array_equal(a.elevation, b.elevation)


# --------------------------------------------------------------------------- state
def test_state_round_trip_through_npz():
    rng = np.random.default_rng(6)
    m = MultiResolutionMap(CFG)
    fill(m, rng)
    m.move_to(5.0, 2.0)
    fill(m, rng, 5000)
    m.fuse_points(np.array([[np.nan, 0, 0]]), np.ones(1), np.ones(1))
    buf = io.BytesIO()
    np.savez_compressed(buf, **m.state())
    buf.seek(0)
    with np.load(buf) as state:
        r = MultiResolutionMap.from_state(CFG, dict(state))
    np.testing.assert_array_equal(r.start, m.start)
    assert (r.frames, r.points_fused, r.points_rejected) == (m.frames, m.points_fused,
                                                             m.points_rejected)
    for a, b in zip(views(m), views(r)):
        np.testing.assert_array_equal(a.elevation, b.elevation)
        np.testing.assert_array_equal(a.variance, b.variance)
        np.testing.assert_array_equal(a.count, b.count)
        assert a.origin == b.origin
    # both continue identically
    pts = np.c_[rng.uniform(3, 6, 100), rng.uniform(1, 4, 100), rng.normal(0, 1, 100)]
    for mm in (m, r):
        mm.move_to(5.5, 2.5)
        fuse(mm, pts, 0.01)
    for a, b in zip(views(m), views(r)):
        np.testing.assert_array_equal(a.elevation, b.elevation)
    # the restored map does not share memory with the state it came from
    state = m.state()
    r2 = MultiResolutionMap.from_state(CFG, state)
    fuse(r2, pts, 0.01)
    assert not np.array_equal(r2.layers[2].count, m.layers[2].count)
