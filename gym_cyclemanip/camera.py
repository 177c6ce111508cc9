"""Head-camera RGB-D in one render pass, and the world-frame point cloud built from it.

`mujoco.Renderer` needs two passes for RGB and depth; rendering once with `mjr_render` and reading both
buffers with `mjr_readPixels` halves the cost (notes/mujoco-sim.md §1, pitfall 2). MuJoCo >= 3 writes a
reversed-Z depth buffer, linearised here the way `mujoco.Renderer` does internally (pitfall 1).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; must precede the first GL context

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

# Workspace crop for the point cloud, relative to the table top (metres). The table itself is kept (a
# thin slab above its surface) so that the policy sees where the objects stand.
CROP_X = (-0.6, 0.6)
CROP_Y = (-0.45, 0.45)
CROP_Z_ABOVE_TABLE = (-0.005, 0.8)


class RGBDCamera:
    """Render RGB and metric depth from one named camera of a model, and unproject to a point cloud."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        self.model = model
        self.width, self.height = width, height
        self.camera_id = model.camera(camera).id
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._zbuf = np.empty((height, width), np.float32)
        extent = model.stat.extent
        near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        # Constants of the reversed-Z depth mapping (same algebra as mujoco.Renderer.render).
        self._c = -0.5 * (-(far + near) / (far - near)) - 0.5
        self._d = -0.5 * (-(2 * far * near) / (far - near))
        fy = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[self.camera_id]) / 2)
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        # Pixel rays in the camera frame (x right, y up, looking along -z), per unit of depth.
        self._rays = np.stack([(u - width / 2) / fy, -(v - height / 2) / fy, -np.ones_like(u)], -1)

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Return (rgb HxWx3 uint8, depth HxW float32 metres along the optical axis)."""
        r = self._renderer
        r.update_scene(data, camera=self.camera_id)
        mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, r._rect, r._mjr_context)
        rgb = np.flipud(self._rgb).copy()
        depth = (self._d / (np.flipud(self._zbuf) + self._c)).astype(np.float32)
        return rgb, depth

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        r = self._renderer
        r.update_scene(data, camera=self.camera_id)
        return r.render()

    def point_cloud(self, data: mujoco.MjData, rgb: np.ndarray, depth: np.ndarray, n_points: int,
                    rng: np.random.Generator, table_z: float) -> np.ndarray:
        """World-frame (n_points, 6) float32 cloud: xyz in metres and rgb in [0, 1], cropped to the
        workspace and uniformly down-sampled (farthest-point sampling costs 100x more, notes §3)."""
        rot, origin = data.cam_xmat[self.camera_id].reshape(3, 3), data.cam_xpos[self.camera_id]
        rays, flat_depth = self._rays.reshape(-1, 3), depth.reshape(-1)
        z0, z1 = table_z + CROP_Z_ABOVE_TABLE[0], table_z + CROP_Z_ABOVE_TABLE[1]

        def unproject(idx):
            return (rays[idx] * flat_depth[idx, None]) @ rot.T + origin

        def inside(xyz):
            return ((xyz[:, 0] > CROP_X[0]) & (xyz[:, 0] < CROP_X[1]) & (xyz[:, 1] > CROP_Y[0])
                    & (xyz[:, 1] < CROP_Y[1]) & (xyz[:, 2] > z0) & (xyz[:, 2] < z1))

        # Rejection sampling: unproject 3N random pixels and keep those inside the crop. That is uniform
        # over the cropped pixels, like sampling the full cropped cloud, at a fraction of the cost of
        # unprojecting all H x W pixels (most of the image shows the workspace).
        idx = rng.integers(flat_depth.size, size=3 * n_points)
        xyz = unproject(idx)
        ok = inside(xyz)
        if ok.sum() >= n_points:
            pick, pts = idx[ok][:n_points], xyz[ok][:n_points]
        else:  # little of the image is inside the workspace: sample from every cropped pixel
            all_xyz = unproject(np.arange(flat_depth.size))
            keep = np.flatnonzero(inside(all_xyz))
            if keep.size == 0:
                return np.zeros((n_points, 6), np.float32)
            pick = rng.choice(keep, size=n_points, replace=keep.size < n_points)
            pts = all_xyz[pick]
        colors = rgb.reshape(-1, 3)[pick].astype(np.float32) / 255.0
        return np.concatenate([pts.astype(np.float32), colors], axis=1)

    def close(self) -> None:
        self._renderer.close()
