"""The segmenter's fast paths give what the plain rules give: kernels against plain loops, on random inputs,
and clicks with the per-frame caches warm from other frames and settings against a cold cache."""

from __future__ import annotations

import numpy as np
import pytest


def _owner_by_plain_scan(labels, values, pending, clean, foreground, radius, max_dist):  # noqa: ANN001, ANN202
    """nearest_surface_owner's rule, pixel by pixel: per surface its first nearest clean pixel in scan order,
    then the surface of nearest value, ties to the surface met first."""
    h, w = labels.shape
    out = labels.copy()
    for v, u in zip(*np.nonzero(pending), strict=True):
        near: dict[int, tuple[int, int, int]] = {}
        for qv in range(max(v - radius, 0), min(v + radius + 1, h)):
            for qu in range(max(u - radius, 0), min(u + radius + 1, w)):
                lab = int(labels[qv, qu]) if foreground[qv, qu] else -1
                if not clean[qv, qu] or lab == 0:
                    continue
                d2 = (qv - v) ** 2 + (qu - u) ** 2
                if lab not in near and len(near) < 16 or lab in near and d2 < near[lab][0]:
                    near[lab] = (d2, qv, qu)
        best, best_dist = -2, max_dist
        for lab, (_, qv, qu) in near.items():
            dist = float(np.abs(values[qv, qu] - values[v, u]).max())
            if dist < best_dist or (best == -2 and dist <= best_dist):
                best, best_dist = lab, dist
        if best != -2:
            out[v, u] = best
    return out


@pytest.mark.parametrize("seed", range(4))
def test_nearest_surface_owner_follows_the_plain_scan(seed):
    from md3d.perception._kernels import nearest_surface_owner

    rng = np.random.default_rng(seed)
    h, w = 40, 50
    # blocky labels (runs along rows, many surfaces: more than 16 near some pixels) and integer colours (ties)
    labels = np.kron(rng.integers(0, 30, (10, 10)), np.ones((4, 5), dtype=np.int64)).astype(np.int32)
    labels[rng.random((h, w)) < 0.1] = rng.integers(0, 30)
    values = rng.integers(0, 4, (h, w, 3)).astype(np.float32)
    pending = rng.random((h, w)) < 0.3
    clean = ~pending & (rng.random((h, w)) < 0.8)
    foreground = rng.random((h, w)) < 0.7
    for radius, max_dist in ((1, np.inf), (3, 2.0), (9, np.inf)):
        args = (labels, values, pending, clean, foreground, radius, max_dist)
        assert np.array_equal(nearest_surface_owner(*args), _owner_by_plain_scan(*args))


def test_the_square_closing_is_r_closings_by_3x3():
    from scipy.ndimage import binary_closing

    from md3d.perception.segmenters.convexity import close_square

    rng = np.random.default_rng(0)
    for _ in range(50):
        h, w = rng.integers(5, 40, 2)
        r = int(rng.integers(1, 5))
        mask = rng.random((h, w)) < rng.random() * 0.5
        slow = binary_closing(np.pad(mask, r), np.ones((3, 3), bool), iterations=r)[r:-r, r:-r]
        assert np.array_equal(close_square(mask, r), slow)


def test_nearest_seed_is_scipys_dijkstra_on_the_pixel_grid():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from md3d.perception._kernels import nearest_seed

    rng = np.random.default_rng(1)
    for _ in range(10):
        h, w = rng.integers(3, 30, 2)
        inside = rng.random((h, w)) < 0.8
        wu, wv = rng.random((h, w - 1)) + 0.01, rng.random((h - 1, w)) + 0.01
        seeds = rng.choice(np.flatnonzero(inside), size=min(3, int(inside.sum())), replace=False)
        index = np.full(h * w, -1)
        index[inside.ravel()] = np.arange(int(inside.sum()))
        rows, cols, weights = [], [], []
        for a, b, wt in ((inside[:, :-1], inside[:, 1:], wu), (inside[:-1], inside[1:], wv)):
            both = a & b
            first = np.flatnonzero(np.pad(both, ((0, h - both.shape[0]), (0, w - both.shape[1]))).ravel())
            step = 1 if wt is wu else w
            rows.append(index[first])
            cols.append(index[first + step])
            weights.append(wt[both])
        n = int(inside.sum())
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        _, _, sources = dijkstra(graph.tocsr(), directed=False, indices=index[seeds], min_only=True,
                                 return_predecessors=True)
        got = nearest_seed(inside, wu, wv, seeds.astype(np.int64))[inside]
        expected = np.where(sources >= 0, np.flatnonzero(inside)[np.maximum(sources, 0)], -1)
        assert np.array_equal(got, expected)


def _smooth_by_plain_loops(points, valid, radius, max_jump):  # noqa: ANN001, ANN202
    """smooth_points' rule pixel by pixel: the rows' means, then the columns' means of those."""
    out = points.copy()
    for along_rows in (True, False):
        src, out = out, out.copy()
        h, w = valid.shape
        for v, u in zip(*np.nonzero(valid), strict=True):
            c, length = (u, w) if along_rows else (v, h)
            total, n = np.zeros(3), 0
            for k in range(max(0, c - radius), min(length, c + radius + 1)):
                q = (v, k) if along_rows else (k, u)
                if valid[q] and abs(src[q][2] - src[v, u, 2]) <= max_jump * src[v, u, 2] * (abs(k - c) + 1):
                    total += src[q].astype(np.float64)
                    n += 1
            out[v, u] = total / n
    return out


def test_smooth_points_is_the_plain_loop_bitwise():
    from md3d.perception._kernels import smooth_points

    rng = np.random.default_rng(2)
    points = rng.random((20, 30, 3)).astype(np.float32)
    points[..., 2] = 1.0 + 0.05 * rng.random((20, 30)).astype(np.float32)
    valid = rng.random((20, 30)) < 0.8
    for radius in (1, 3):
        fast, slow = smooth_points(points, valid, radius, 0.02), _smooth_by_plain_loops(points, valid, radius, 0.02)
        assert np.array_equal(fast.view(np.uint32), slow.view(np.uint32))


def test_clicks_with_warm_caches_give_the_cold_cache_masks():
    """The per-frame caches (label map and its boxes, measured pixels, support) are keyed by the frame's
    content and the settings: clicks on two frames (with a sensor's holes) with two settings, interleaved,
    give what each gives on its own."""
    from md3d.errors import PerceptionError
    from md3d.perception.benchmark_scenes import cluttered_scene
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.occupancy import GridConfig
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import PointMap
    from md3d.perception.segmenters import ConvexitySegmenter
    from md3d.perception.surface import clear_cache

    frames = []
    for elevation in (45.0, 60.0):
        sc = cluttered_scene(0, elevation, (240, 426), holes=True)
        pm = PointMap.from_depth(sc.depth, sc.K)
        valid = filter_pointmap(pm)
        u, v = sc.objects[0].click
        plane, planes = support_plane(pm, valid, GridConfig.shipped(), above=pm.points[v, u], click=(u, v))
        frames.append((sc, pm, valid, plane, planes))
    segmenters = [ConvexitySegmenter(), ConvexitySegmenter(split_tops=False, fold_deg=30.0, min_height=0.012)]

    def mask(f, s, k):  # noqa: ANN001, ANN202
        sc, pm, valid, plane, planes = frames[f]
        obj = sc.objects[k]
        prompt = [(obj.click[0] + 1, obj.click[1], 0)] if k == 1 else None
        try:
            return segmenters[s](sc.rgb, obj.click, pointmap=pm, valid=valid, plane=plane, planes=planes,
                                 points=prompt)
        except PerceptionError:
            return None

    order = [(f, s, k) for k in range(3) for s in range(2) for f in range(2)]
    cold = {}
    for case in order:
        clear_cache()
        cold[case] = mask(*case)
    clear_cache()
    assert any(not np.array_equal(cold[(0, 0, k)], cold[(0, 1, k)]) for k in range(3))  # the settings matter
    for case in order:
        warm = mask(*case)
        assert (warm is None) == (cold[case] is None) and (warm is None or np.array_equal(warm, cold[case])), case


def test_sampled_normals_are_the_whole_maps_normals_at_those_pixels_bitwise():
    from md3d.perception.surface import sampled_normals, surface_normals

    rng = np.random.default_rng(3)
    h, w = 40, 60
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    z = 1.0 + 0.002 * u + 0.05 * (u > 30) + 0.003 * rng.random((h, w)).astype(np.float32)
    points = np.stack([(u - 30) * z / 50, (v - 20) * z / 50, z], axis=-1).astype(np.float32)
    valid = rng.random((h, w)) < 0.9
    pixels = np.concatenate([np.arange(0, h * w, 7), [0, w - 1, h * w - 1]])
    for step, smooth in ((4, 2), (2, 0), (3, 5)):
        full = surface_normals(points, valid, step, smooth).reshape(-1, 3)[pixels]
        assert np.array_equal(sampled_normals(points, valid, pixels, step, smooth).view(np.uint32), full.view(np.uint32))


def test_plane_distance_of_a_point_map_in_blocks_is_the_plain_product_bitwise():
    from md3d.perception.plane import Plane

    rng = np.random.default_rng(4)
    normal = rng.normal(size=3)
    plane = Plane(normal / np.linalg.norm(normal), 0.37)
    for shape in ((100, 61, 3), (33, 8, 3), (5, 3)):
        points = rng.normal(size=shape).astype(np.float32)
        plain = np.asarray(points, dtype=np.float64) @ plane.normal + plane.offset
        assert np.array_equal(plane.distance(points).view(np.uint64), plain.view(np.uint64))
