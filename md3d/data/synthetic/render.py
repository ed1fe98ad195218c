"""CPU ray-cast rendering of synthetic scenes (Open3D RaycastingScene): RGB, metric depth, instance ids."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from md3d.data.synthetic.scene_gen import Primitive, Scene

NO_HIT_ID = 0
GRIPPER_ID = 255
AMBIENT = 0.38
DIFFUSE = 0.62
BACKGROUND_RGB = np.array([200.0, 205.0, 210.0])


def part_instance_id(index: int) -> int:
    """Instance id of scene part `index` in rendered id maps (0 is no hit, 255 the gripper)."""
    return index + 1


@dataclass
class Frame:
    """One rendered view: rgb uint8 (H, W, 3), depth float32 metres along camera z (0 = no hit), ids uint8."""

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


def _merge(shapes: list[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    verts, tris, n = [], [], 0
    for s in shapes:
        v, t = s.mesh()
        verts.append(v)
        tris.append(t + n)
        n += len(v)
    return np.concatenate(verts), np.concatenate(tris)


def _tensor(a: np.ndarray, dtype: str):  # noqa: ANN202 - open3d tensor
    import open3d as o3d

    return o3d.core.Tensor(np.ascontiguousarray(a, dtype=dtype))


class SceneRenderer:
    """Renders a scene with the gripper and the picked object at given camera-frame positions.

    The static geometry (table, wall, target, obstacles, distractors) is ray cast once; each frame only
    casts the moving parts (gripper, picked object) and z-composites them over the cached static hits.
    """

    def __init__(self, scene: Scene, nthreads: int = 0) -> None:
        import open3d as o3d

        self.scene, self.nthreads = scene, nthreads
        cam = scene.camera
        h, w = cam.height, cam.width
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        d = np.stack([(u - cam.K[0, 2]) / cam.K[0, 0], (v - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(u)], -1)
        self.dirs = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
        self.rays = _tensor(np.concatenate([np.zeros_like(self.dirs), self.dirs], 1), "float32")
        self.light = cam.world_dir_to_cam(np.asarray(scene.light_dir))
        self.albedo = np.array([p.rgb for p in scene.parts] + [(0, 0, 0)] * (GRIPPER_ID - 1 - len(scene.parts)) +
                               [scene.gripper.rgb], np.float64)
        self.is_table = np.array([p.kind == "table" for p in scene.parts])

        self.static = o3d.t.geometry.RaycastingScene()
        self.static_ids: list[int] = []
        for i, part in enumerate(scene.parts):
            if i == scene.object_index:
                continue
            v_, t_ = part.shape.mesh()
            self.static.add_triangles(_tensor(cam.world_to_cam(v_), "float32"), _tensor(t_, "uint32"))
            self.static_ids.append(part_instance_id(i))
        self.static_hit = self._cast(self.static, np.array(self.static_ids))
        # Per-pixel terms of the static surfaces that never change: their own shadows and the table texture.
        t_s, inst_s, n_s = self.static_hit
        self.static_pts, self.static_normals = self._surface(t_s, n_s)
        self.static_lit = ~self._occluded(self.static, self.static_pts, self.static_normals)
        self.static_texture = self._table_texture(self.static_pts, inst_s)

        obj_v, self.obj_t = scene.object.shape.mesh()
        self.obj_v = cam.world_to_cam(obj_v)
        self.gripper_mesh = {}
        for closed in (False, True):
            gv, gt = _merge(scene.gripper.parts(closed))
            self.gripper_mesh[closed] = (cam.world_dir_to_cam(gv), gt)

    def _cast(self, rc_scene, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
        out = rc_scene.cast_rays(self.rays, nthreads=self.nthreads)
        t = out["t_hit"].numpy().astype(np.float64)
        geom = out["geometry_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        inst = np.zeros(len(t), np.int64)
        inst[hit] = ids[geom[hit]]
        return t, inst, out["primitive_normals"].numpy().astype(np.float64)

    def render(self, gripper_xyz: np.ndarray | None = None, closed: bool = False,
               object_xyz: np.ndarray | None = None) -> Frame:
        """Render with the gripper's finger midpoint and the object's centre at camera-frame positions."""
        import open3d as o3d

        cam, scene = self.scene.camera, self.scene
        centre0 = cam.world_to_cam(np.asarray(scene.object.shape.centre))
        offset = np.zeros(3) if object_xyz is None else np.asarray(object_xyz, float) - centre0
        dyn = o3d.t.geometry.RaycastingScene()
        dyn.add_triangles(_tensor(self.obj_v + offset, "float32"), _tensor(self.obj_t, "uint32"))
        dyn_ids = [part_instance_id(scene.object_index)]
        if gripper_xyz is not None:
            gv, gt = self.gripper_mesh[bool(closed)]
            dyn.add_triangles(_tensor(gv + np.asarray(gripper_xyz, float), "float32"), _tensor(gt, "uint32"))
            dyn_ids.append(GRIPPER_ID)
        t_d, inst_d, n_d = self._cast(dyn, np.array(dyn_ids))
        t_s, inst_s, _ = self.static_hit
        front = t_d < t_s
        t = np.where(front, t_d, t_s)
        inst = np.where(front, inst_d, inst_s)
        hit = np.isfinite(t)
        pts, normals, lit = self.static_pts.copy(), self.static_normals.copy(), self.static_lit.copy()
        if front.any():  # pixels where a moving part is seen: their surface and static shadows are new
            pts[front], normals[front] = self._surface(t_d[front], n_d[front], front)
            lit[front] = ~self._occluded(self.static, pts[front], normals[front])
        lit[hit] &= ~self._occluded(dyn, pts[hit], normals[hit])  # shadows the moving parts cast

        # Lambertian shading with hard shadows from one directional light.
        shade = AMBIENT + DIFFUSE * np.clip(normals @ self.light, 0.0, 1.0) * lit
        albedo = self.albedo[np.clip(inst - 1, 0, None)]
        albedo[~front] *= self.static_texture[~front, None]
        rgb = np.where(hit[:, None], albedo * shade[:, None], BACKGROUND_RGB)
        h, w = cam.height, cam.width
        return Frame(
            rgb=np.clip(np.rint(rgb), 0, 255).astype(np.uint8).reshape(h, w, 3),
            depth=np.where(hit, t * self.dirs[:, 2], 0.0).astype(np.float32).reshape(h, w),
            instance=np.where(hit, inst, NO_HIT_ID).astype(np.uint8).reshape(h, w),
        )

    def _surface(self, t: np.ndarray, normals: np.ndarray, sel: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Hit points (no hit: the origin) and unit normals turned towards the camera, for rays `sel`."""
        dirs = self.dirs if sel is None else self.dirs[sel]
        n = normals * -np.sign(np.sum(normals * dirs, axis=1, keepdims=True) + 1e-12)
        return dirs * np.where(np.isfinite(t), t, 0.0)[:, None], n

    def _occluded(self, rc_scene, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:  # noqa: ANN001
        """Whether the light is blocked by `rc_scene` for surface points with the given normals."""
        if len(pts) == 0:
            return np.zeros(0, bool)
        rays = np.concatenate([pts + normals * 1e-3, np.broadcast_to(self.light, pts.shape)], 1)
        return rc_scene.test_occlusions(_tensor(rays, "float32"), nthreads=self.nthreads).numpy().astype(bool)

    def _table_texture(self, pts_cam: np.ndarray, inst: np.ndarray) -> np.ndarray:
        """A wood-grain-like albedo factor on the table, from world coordinates (static, view independent)."""
        factor = np.ones(len(inst))
        if self.scene.table_texture <= 0:
            return factor
        table_ids = [part_instance_id(i) for i in np.flatnonzero(self.is_table)]
        on = np.isin(inst, table_ids)
        if np.any(on):
            pw = self.scene.camera.cam_to_world(pts_cam[on])
            phase = self.scene.seed % 97
            grain = np.sin(pw[:, 0] * 55 + 2.5 * np.sin(pw[:, 1] * 7 + phase) + phase)
            fine = np.sin(pw[:, 0] * 310 + pw[:, 1] * 13)
            factor[on] = 1 + self.scene.table_texture * (0.7 * grain + 0.3 * fine)
        return factor


def render_frames(scene: Scene, gripper_xyz: np.ndarray, closed: np.ndarray, object_xyz: np.ndarray,
                  nthreads: int = 0) -> list[Frame]:
    """Render T frames of a scene with camera-frame gripper (T, 3), closed (T,) and object (T, 3) tracks."""
    renderer = SceneRenderer(scene, nthreads=nthreads)
    return [renderer.render(g, bool(c), o) for g, c, o in zip(gripper_xyz, closed, object_xyz, strict=True)]
