"""Head-camera RGB-D in one render pass, and the world-frame point cloud built from it.

Why not `mujoco.Renderer`: it needs two passes for RGB and depth, while one `mjr_render` followed by one
`mjr_readPixels` of both buffers halves the cost (notes/mujoco-sim.md §1, pitfall 2); and it takes its
GL backend from MUJOCO_GL as it was when `mujoco` was first imported, so a user who imported mujoco
before this package would get GLFW and crash without a display. This class opens its own headless
context (EGL unless MUJOCO_GL says osmesa or glfw) whatever the import order.
MuJoCo >= 3 writes a reversed-Z depth buffer, linearised here the way `mujoco.Renderer` does (pitfall 1).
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


def _gl_context(width: int, height: int):
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend in ("glfw", "glx"):
        from mujoco.glfw import GLContext
    else:
        from mujoco.egl import GLContext
    ctx = GLContext(width, height)
    ctx.make_current()
    return ctx


class RGBDCamera:
    """Render RGB and metric depth from one named camera of a model, and unproject to a point cloud."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        self.model = model
        self.width, self.height = width, height
        self.camera_id = model.camera(camera).id
        self._gl = _gl_context(width, height)
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # the reversed-Z mapping below
        self._scene = mujoco.MjvScene(model, maxgeom=1000)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, width, height)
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

    def _draw(self, data: mujoco.MjData) -> None:
        self._gl.make_current()  # several envs (each with a context) may share a process
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._context)

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Return (rgb HxWx3 uint8, depth HxW float32 metres along the optical axis)."""
        self._draw(data)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, self._rect, self._context)
        rgb = np.flipud(self._rgb).copy()
        depth = (self._d / (np.flipud(self._zbuf) + self._c)).astype(np.float32)
        return rgb, depth

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        self._draw(data)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
        return np.flipud(self._rgb).copy()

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
        if self._gl is not None:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
            self._gl = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL library may already be gone
            pass
