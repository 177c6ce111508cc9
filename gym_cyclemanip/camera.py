"""Head-camera RGB-D in one render pass, the camera's intrinsics and pose, and the point cloud built from them
by the shared depth -> cloud function (point_cloud.py).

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

from gym_cyclemanip.point_cloud import CloudSpec, Intrinsics, depth_to_cloud  # noqa: E402

# MuJoCo's camera frame looks along -z with y up; OpenCV's (and a RealSense's) along +z with y down.
_MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])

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
        self.intrinsics = Intrinsics.from_fovy(float(model.cam_fovy[self.camera_id]), width, height)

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

    def cam_to_world(self, data: mujoco.MjData) -> np.ndarray:
        """4x4 pose of the camera in the world, in OpenCV's camera convention (x right, y down, z forward)."""
        pose = np.eye(4)
        pose[:3, :3] = data.cam_xmat[self.camera_id].reshape(3, 3) @ _MUJOCO_TO_OPENCV
        pose[:3, 3] = data.cam_xpos[self.camera_id]
        return pose

    def point_cloud(self, data: mujoco.MjData, rgb: np.ndarray, depth: np.ndarray, spec: CloudSpec,
                    rng: np.random.Generator, exclude=None, cam_to_world: np.ndarray | None = None) -> np.ndarray:
        """The world-frame (n_points, channels) cloud of a rendered frame (point_cloud.depth_to_cloud), unprojected
        with the camera's true pose or with `cam_to_world` (a calibration's). A frame with nothing left in the
        crop (an arm hiding everything) gives an all-zero cloud rather than an error: an episode must go on."""
        pose = self.cam_to_world(data) if cam_to_world is None else cam_to_world
        return depth_to_cloud(depth, self.intrinsics, pose, spec, rng, rgb=rgb, exclude=exclude, empty="zeros")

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
