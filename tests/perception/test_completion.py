"""Amodal centres of objects whose far side is hidden: the half-turn completion on small z-buffered scenes."""

import numpy as np

from md3d.perception.objects import half_turn_box, object_box
from md3d.perception.plane import Plane

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
SHAPE = (240, 320)


def _render(eye: np.ndarray, target: np.ndarray, surfaces: list[np.ndarray]):
    """Depth image (0 = none), the visible points of each surface (world points (N, 3), z up) in the camera
    frame and the table plane there: a z-buffer of dense surface samples seen from `eye` looking at `target`."""
    f = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(f, right), f])  # rows: the camera's x (right), y (down), z (forward)
    depth = np.full(SHAPE, np.inf)
    owner = np.full(SHAPE, -1)
    cam, pix = [], []
    for k, pts in enumerate(surfaces):
        c = (pts - eye) @ R.T
        u = np.round(K[0, 0] * c[:, 0] / c[:, 2] + K[0, 2]).astype(int)
        v = np.round(K[1, 1] * c[:, 1] / c[:, 2] + K[1, 2]).astype(int)
        ok = (u >= 0) & (u < SHAPE[1]) & (v >= 0) & (v < SHAPE[0])
        for i in np.flatnonzero(ok)[np.argsort(-c[ok, 2])]:  # far to near: the nearest sample is written last
            depth[v[i], u[i]], owner[v[i], u[i]] = c[i, 2], k
        cam.append(c)
        pix.append((u, v, ok))
    visible = []
    for k, (c, (u, v, ok)) in enumerate(zip(cam, pix, strict=True)):
        near = ok.copy()
        near[ok] = (owner[v[ok], u[ok]] == k) & (c[ok, 2] <= depth[v[ok], u[ok]] + 1e-4)
        visible.append(c[near])
    plane = Plane(R @ np.array([0.0, 0.0, 1.0]), float(eye[2]))
    return np.where(np.isfinite(depth), depth, 0.0), visible, plane, R


def _table(half: float = 0.4, step: float = 0.002) -> np.ndarray:
    g = np.arange(-half, half, step)
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def _elliptic_cylinder(a: float, b: float, height: float, n: int = 720, rings: int = 150) -> np.ndarray:
    """Side and top of an upright cylinder with semi-axes `a` (world x) and `b` (y) on the table."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0, height, rings)
    side = np.stack([np.repeat(a * np.cos(t)[None], rings, 0), np.repeat(b * np.sin(t)[None], rings, 0),
                     np.repeat(z[:, None], n, 1)], -1).reshape(-1, 3)
    r = np.linspace(0, 1, 40)[:, None]
    top = np.stack([a * r * np.cos(t), b * r * np.sin(t), np.full((40, n), height)], -1).reshape(-1, 3)
    return np.concatenate([side, top])


def _cuboid(sx: float, sy: float, sz: float, step: float = 0.002) -> np.ndarray:
    """The five faces above the table of a box centred over the origin."""
    gx, gy = (np.arange(-s / 2, s / 2 + 1e-9, step) for s in (sx, sy))
    gz = np.arange(0, sz + 1e-9, step)
    X, Y = np.meshgrid(gx, gy)
    faces = [np.stack([X.ravel(), Y.ravel(), np.full(X.size, sz)], 1)]
    for sign in (-1, 1):
        Y, Z = np.meshgrid(gy, gz)
        faces.append(np.stack([np.full(Y.size, sign * sx / 2), Y.ravel(), Z.ravel()], 1))
        X, Z = np.meshgrid(gx, gz)
        faces.append(np.stack([X.ravel(), np.full(X.size, sign * sy / 2), Z.ravel()], 1))
    return np.concatenate(faces)


def _centre_errors(eye: np.ndarray, solid: np.ndarray, centre: np.ndarray) -> tuple[float, float]:
    depth, (_, seen), plane, R = _render(eye, centre, [_table(), solid])
    truth = (centre - eye) @ R.T
    box = object_box(seen, plane)
    turned = half_turn_box(box, seen, plane, depth, K, 0.003 * float(np.median(seen[:, 2])))
    return float(np.linalg.norm(box.centre - truth)), float(np.linalg.norm(turned.centre - truth))


def test_a_bottle_seen_from_the_side_is_centred_behind_its_visible_half():
    # an oval bottle below eye height shows no top: the visible footprint is its near half
    eye = np.array([-0.7, 0.15, 0.10])
    before, after = _centre_errors(eye, _elliptic_cylinder(0.03, 0.05, 0.16), np.array([0.0, 0.0, 0.08]))
    assert before > 0.01  # the footprint's box sits in front, by about half the near half's depth
    assert after < 0.7 * before  # the nearest centre the free space in view allows: a lower bound


def test_a_box_whose_top_shows_its_whole_footprint_stays_where_it_is():
    eye = np.array([-0.5, 0.2, 0.45])
    before, after = _centre_errors(eye, _cuboid(0.16, 0.06, 0.2), np.array([0.0, 0.0, 0.1]))
    assert before < 0.004 and after < before + 0.002

