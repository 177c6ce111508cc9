"""Depth frame -> the policy's point cloud: the one function the env, `cyclemanip generate` and the robot side share.

    cloud = depth_to_cloud(depth, intrinsics, cam_to_world, spec, rng, rgb=rgb, exclude=robot_mask)

1. unproject every valid pixel (depth > 0 and finite) with the pinhole intrinsics into the camera frame
   (OpenCV convention, as a RealSense reports it: x right, y down, z forward), then into the world / robot-base
   frame with the 4x4 `cam_to_world` pose (the hand-eye calibration on a real rig);
2. crop to the workspace box (`spec.crop`, world frame): on the env's table that is the space from 1 cm above
   the table top, so the table is gone and arms, grippers and objects stay. With `spec.table_fit` the box's
   floor is instead 1 cm above the table plane fitted to this frame's own points (`fit_table_plane`): a
   calibration error of a degree tilts the table by about a centimetre across the workcell, which lifts it
   into a fixed box (the depth-noise study in docs/results.md); the fitted plane tilts with it;
3. drop the robot's own points (`exclude`: a function of the world points, e.g. `RobotMask` below, which needs
   nothing but the arm's model and its joint readings, so a real rig can do the same);
4. a voxel grid (`spec.voxel` metres; one point per voxel) makes the density even: near surfaces no longer
   outweigh far ones;
5. farthest-point sampling to `spec.n_points` points (or uniform sampling, cheaper and worse; see
   docs/tasks.md for both costs): the output is in sampling order, so its first k points are themselves a
   farthest-point sample of k, which is how a policy that reads fewer points takes them.

Depth is metres along the optical axis as a float array, or millimetres as an integer array (LeRobot's
convention for depth frames: RealSense gives uint16 mm). Fewer cropped points than `n_points` are repeated
(drawn again at random); none at all raises `EmptyCloudError` unless `empty="zeros"` asks for an all-zero cloud.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gym_cyclemanip.scene import TABLE_Z

SAMPLINGS = ("fps", "uniform")
# The env's workspace in its world frame: the table's extent, from 1 cm above its top (the table itself goes:
# 72% of an uncropped cloud was table, ../shared/notes/point-clouds.md) to 80 cm above it.
TABLE_CLEARANCE = 0.01  # m: the crop's floor above the table (top of the table, or the fitted plane)
WORKCELL_CROP = ((-0.6, 0.6), (-0.45, 0.45), (TABLE_Z + TABLE_CLEARANCE, TABLE_Z + 0.8))


class EmptyCloudError(ValueError):
    """No pixel of the depth frame lands inside the crop box (after removing the robot)."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, for frames of `width` x `height` (OpenCV's K = [[fx, 0, cx], [0, fy, cy]])."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        for name in ("fx", "fy", "width", "height"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"camera intrinsics: {name} must be a positive number, got {value!r}; "
                                 "fx, fy are focal lengths in pixels (K[0][0], K[1][1]) and width, height the "
                                 "frame size the intrinsics were calibrated for")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"camera intrinsics: {name} must be finite, got {getattr(self, name)!r}")

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> "Intrinsics":
        """A centred pinhole with square pixels and vertical field of view `fovy_deg` (MuJoCo's camera model)."""
        f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
        return cls(f, f, width / 2, height / 2, width, height)

    @classmethod
    def from_dict(cls, d: dict) -> "Intrinsics":
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
        if missing:
            raise ValueError(f"camera intrinsics lack {missing}; need fx, fy, cx, cy (pixels), width and height")
        return cls(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]), int(d["width"]), int(d["height"]))

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}


@dataclass(frozen=True)
class CloudSpec:
    """How a depth frame becomes the policy's cloud. The crop box is in the world (robot base) frame, metres."""

    n_points: int = 256
    crop: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = WORKCELL_CROP
    voxel: float | None = 0.005  # metres; None: no voxel grid
    sampling: str = "fps"
    color: bool = True  # xyz + rgb in [0, 1] (6 channels); False: xyz only
    # the floor follows the table plane fitted to each frame (its nominal height: the crop's floor minus
    # TABLE_CLEARANCE); off: the crop's flat floor, exact where the calibration is
    table_fit: bool = True

    def __post_init__(self):
        if self.n_points < 1:
            raise ValueError(f"n_points must be >= 1, got {self.n_points}")
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"cloud sampling {self.sampling!r}: choose one of {SAMPLINGS}")
        if self.voxel is not None and not self.voxel > 0:
            raise ValueError(f"voxel must be > 0 metres or None, got {self.voxel}")
        crop = np.asarray(self.crop, dtype=float)
        if crop.shape != (3, 2) or not np.all(crop[:, 0] < crop[:, 1]):
            raise ValueError(f"crop must be ((xmin, xmax), (ymin, ymax), (zmin, zmax)) with min < max, got {self.crop}")

    @property
    def channels(self) -> int:
        return 6 if self.color else 3


def depth_in_metres(depth: np.ndarray) -> np.ndarray:
    """Float depth is metres; integer depth is millimetres (LeRobot's and the RealSense's convention)."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[-1] == 1:  # LeRobot's (H, W, 1) depth frames
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise ValueError(f"a depth frame must be (H, W) or (H, W, 1), got shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.integer):
        return depth.astype(np.float32) / 1000.0
    return depth.astype(np.float32, copy=False)


def unproject(depth: np.ndarray, intrinsics: Intrinsics, cam_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame (M, 3) points of the valid pixels of a depth frame, and their flat pixel indices."""
    depth = depth_in_metres(depth)
    h, w = depth.shape
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise ValueError(f"the depth frame is {w}x{h} but the intrinsics are for {intrinsics.width}x"
                         f"{intrinsics.height}; scale fx, fy, cx, cy with the frame (or record at the "
                         "calibrated size)")
    pose = np.asarray(cam_to_world, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError(f"cam_to_world must be a finite 4x4 transform (camera -> world), got shape {pose.shape}")
    flat = depth.reshape(-1)
    pix = np.flatnonzero(np.isfinite(flat) & (flat > 0))
    z = flat[pix]
    u, v = pix % w + 0.5, pix // w + 0.5  # pixel centres
    cam = np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=1)
    return (cam @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32), pix


def voxel_downsample(points: np.ndarray, size: float) -> np.ndarray:
    """Indices of one point per occupied voxel of edge `size` (the first in input order)."""
    cells = np.floor(points / size).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]  # one integer per voxel: a 1-D unique
    _, first = np.unique(keys, return_index=True)
    return np.sort(first)


def farthest_point_sampling(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of n points, each the farthest from those already chosen (the first at random).

    Written here rather than imported: the point-cloud libraries that ship one (open3d, pytorch3d, torch-cluster)
    are large or GPU-first, and this loop is O(n M) in numpy, about a millisecond for 256 of 2,000 points."""
    m = len(points)
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = rng.integers(m)
    dist = np.full(m, np.inf, dtype=np.float32)
    for i in range(1, n):
        d = points - points[chosen[i - 1]]
        np.minimum(dist, np.einsum("ij,ij->i", d, d), out=dist)
        chosen[i] = int(np.argmax(dist))
    return chosen


def fit_table_plane(xyz: np.ndarray, z_nominal: float, band: float = 0.03, inlier: float = 0.006,
                    min_points: int = 50, max_tilt_deg: float = 3.0) -> np.ndarray | None:
    """(a, b, c) of the plane z = a x + b y + c through the table's points, or None where the points within `band`
    of the nominal height `z_nominal` are not a table: fewer than `min_points`, less than half of them on one
    plane, or a plane tilted by more than `max_tilt_deg` (no calibration is that wrong; an arm's links are).

    A least-squares fit to the points in the band, refitted twice to those within `inlier` of the plane (so that
    the bottom of an object or a gripper near the table does not pull it): the table is most of the band's points
    (72% of an uncropped cloud, ../shared/notes/point-clouds.md). Not open3d's RANSAC, which would be a large
    dependency for a few lines of numpy."""
    p = xyz[np.abs(xyz[:, 2] - z_nominal) < band]
    if len(p) < min_points:
        return None
    p = p[:: max(1, len(p) // 2000)].astype(np.float64)  # a plane needs few points: every k-th, about 2,000
    band_points = len(p)
    for _ in range(3):
        a = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
        coef = np.linalg.lstsq(a, p[:, 2], rcond=None)[0]
        near = np.abs(p[:, 2] - a @ coef) < inlier
        if near.sum() < max(min_points, band_points // 2):
            return None
        p = p[near]
    if np.hypot(coef[0], coef[1]) > np.tan(np.deg2rad(max_tilt_deg)):
        return None
    return coef


def depth_to_cloud(depth: np.ndarray, intrinsics: Intrinsics, cam_to_world: np.ndarray, spec: CloudSpec,
                   rng: np.random.Generator, rgb: np.ndarray | None = None,
                   exclude: Callable[[np.ndarray], np.ndarray] | None = None, empty: str = "raise") -> np.ndarray:
    """The (spec.n_points, spec.channels) float32 cloud of one depth frame (see the module docstring)."""
    if empty not in ("raise", "zeros"):
        raise ValueError(f"empty must be 'raise' or 'zeros', got {empty!r}")
    if spec.color and rgb is None:
        raise ValueError("the cloud spec asks for colour (color=True) but no rgb frame was given")
    xyz, pix = unproject(depth, intrinsics, cam_to_world)
    (x0, x1), (y0, y1), (z0, z1) = spec.crop
    inside = (xyz[:, 0] > x0) & (xyz[:, 0] < x1) & (xyz[:, 1] > y0) & (xyz[:, 1] < y1)
    plane = fit_table_plane(xyz[inside], z0 - TABLE_CLEARANCE) if spec.table_fit else None
    floor = z0 if plane is None else xyz[:, 0] * plane[0] + xyz[:, 1] * plane[1] + plane[2] + TABLE_CLEARANCE
    inside &= (xyz[:, 2] > floor) & (xyz[:, 2] < z1)
    xyz, pix = xyz[inside], pix[inside]
    cropped = len(xyz)
    if exclude is not None and len(xyz):
        keep = ~np.asarray(exclude(xyz), dtype=bool)
        xyz, pix = xyz[keep], pix[keep]
    if len(xyz) == 0:
        if empty == "zeros":
            return np.zeros((spec.n_points, spec.channels), np.float32)
        raise EmptyCloudError(
            f"no point of the depth frame lies inside the crop box {spec.crop} (world frame, metres): "
            f"{len(pix) if exclude is None else cropped} pixels were inside it"
            + (" before the robot's own points were removed" if exclude is not None else "")
            + ". Check the camera pose (cam_to_world) and the crop box, which are both in the robot base frame")
    if spec.voxel is not None:
        keep = voxel_downsample(xyz, spec.voxel)
        xyz, pix = xyz[keep], pix[keep]
    if len(xyz) < spec.n_points:  # too few: all of them, the rest drawn again
        pick = np.concatenate([rng.permutation(len(xyz)), rng.integers(len(xyz), size=spec.n_points - len(xyz))])
    elif spec.sampling == "fps":
        pick = farthest_point_sampling(xyz, spec.n_points, rng)
    else:
        pick = rng.choice(len(xyz), size=spec.n_points, replace=False)
    out = xyz[pick]
    if spec.color:
        colors = np.asarray(rgb).reshape(-1, 3)[pix[pick]].astype(np.float32) / 255.0
        out = np.concatenate([out, colors], axis=1)
    return np.ascontiguousarray(out, dtype=np.float32)


class RobotMask:
    """Which world points lie on the robot, from its kinematic model and joint readings alone.

    `geoms` are the model's robot geoms (primitives: sphere, capsule, cylinder, box; others by their bounding
    box); a point within `margin` metres of one of them, at the poses the current joint readings give (MuJoCo's
    forward kinematics, or the data of a simulation that already ran it), is the robot's. MuJoCo's Python API
    has no vectorised point-to-geom distance, hence the per-type distances below."""

    def __init__(self, model, geoms: list[int], margin: float = 0.01):
        import mujoco

        self.model, self.margin = model, margin
        self.geoms = np.asarray(sorted(geoms), dtype=np.int64)
        if self.geoms.size == 0:
            raise ValueError("RobotMask needs at least one robot geom")
        self._types = model.geom_type[self.geoms]
        # plain ints: comparing an int array with MuJoCo's enum objects goes element by element in Python
        self._sphere, self._capsule, self._cylinder, self._box = (
            int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                             mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX))

    def __call__(self, points: np.ndarray, data) -> np.ndarray:
        centres = data.geom_xpos[self.geoms]
        # Only points within a geom's bounding sphere can be on it: one (M, G) test, then exact distances for
        # those (point, geom) pairs only, all geoms at once (a loop over geoms cost 3x more at 224 px). The test
        # is |p|^2 - 2 p.c + |c|^2 as one matrix product (3x cheaper than forming all M x G differences), with
        # 1e-6 m^2 of slack for its rounding: it may let a few more pairs through, which the exact distances
        # then reject, so the mask is the same.
        sq = (points * points).sum(1)[:, None] - 2.0 * points @ centres.T + (centres * centres).sum(1)[None]
        pi, gj = np.nonzero(sq < (self.model.geom_rbound[self.geoms] + self.margin) ** 2 + 1e-6)
        if pi.size == 0:
            return np.zeros(len(points), dtype=bool)
        rot = data.geom_xmat[self.geoms].reshape(-1, 3, 3)[gj]
        local = np.einsum("nk,nkj->nj", points[pi] - centres[gj], rot)  # each point in its geom's frame
        size, kind = self.model.geom_size[self.geoms][gj], self._types[gj]
        dist = np.full(len(pi), np.inf)
        sphere = kind == self._sphere
        dist[sphere] = np.sqrt((local[sphere] ** 2).sum(1)) - size[sphere, 0]
        capsule = kind == self._capsule
        c = local[capsule]
        c[:, 2] -= np.clip(c[:, 2], -size[capsule, 1], size[capsule, 1])
        dist[capsule] = np.sqrt((c ** 2).sum(1)) - size[capsule, 0]
        cylinder = kind == self._cylinder
        radial = np.sqrt((local[cylinder, :2] ** 2).sum(1)) - size[cylinder, 0]
        dist[cylinder] = np.maximum(radial, np.abs(local[cylinder, 2]) - size[cylinder, 1])
        boxlike = ~(sphere | capsule | cylinder)  # boxes; meshes and the rest by their local bounding box
        is_box = kind[boxlike] == self._box
        aabb = self.model.geom_aabb[self.geoms][gj[boxlike]]
        centre = np.where(is_box[:, None], 0.0, aabb[:, :3])
        half = np.where(is_box[:, None], size[boxlike], aabb[:, 3:])
        dist[boxlike] = (np.abs(local[boxlike] - centre) - half).max(axis=1)
        on_robot = np.zeros(len(points), dtype=bool)
        on_robot[pi[dist < self.margin]] = True
        return on_robot
