"""A depth camera that is not perfect: what a RealSense-class sensor does to the frames the renderer draws.

`DepthNoise` (env option `depth_noise=True`, off by default) applies three errors, sized to the order of
magnitude that Intel's datasheets and the DP3/iDP3 papers report for the D400/L515 cameras at 0.5-1.5 m:

* axial noise that grows with distance: a Gaussian of std `sigma_1m * z^2` per pixel (stereo depth error grows
  with the square of the range; 2 mm at 1 m, 4.5 mm at 1.5 m);
* missing pixels: at depth edges (a jump of more than `edge_jump` to a neighbour), each pixel is lost with
  probability `edge_dropout` (flying pixels and shadows of the projector), and anywhere with `dropout`;
  a lost pixel reads 0, the value a RealSense gives, which the cloud function skips;
* a calibration error: the camera pose the cloud is unprojected with is off by up to `pose_mm` millimetres and
  `pose_deg` degrees, drawn once per episode (a hand-eye calibration is made once and is never exact).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class DepthNoise:
    sigma_1m: float = 0.002  # m, axial noise std at 1 m (grows with z^2)
    edge_jump: float = 0.02  # m, a neighbour this much nearer or farther makes a pixel an edge pixel
    edge_dropout: float = 0.5  # probability that an edge pixel is missing
    dropout: float = 0.005  # probability that any pixel is missing
    pose_mm: float = 3.0  # calibration error: the camera's position, each axis within +-pose_mm
    pose_deg: float = 1.0  # ... and its orientation, a rotation of at most pose_deg about a random axis

    def frame(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of a (H, W) metric depth frame; missing pixels are 0."""
        z = depth.astype(np.float32, copy=True)
        z += rng.standard_normal(z.shape).astype(np.float32) * (self.sigma_1m * z * z)
        jump = np.zeros(z.shape, dtype=bool)
        dz_x, dz_y = np.abs(np.diff(depth, axis=1)) > self.edge_jump, np.abs(np.diff(depth, axis=0)) > self.edge_jump
        jump[:, 1:] |= dz_x
        jump[:, :-1] |= dz_x
        jump[1:] |= dz_y
        jump[:-1] |= dz_y
        lost = (jump & (rng.random(z.shape) < self.edge_dropout)) | (rng.random(z.shape) < self.dropout)
        z[lost] = 0.0
        return z

    def calibration(self, cam_to_world: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The pose a slightly wrong calibration reports for a camera truly at `cam_to_world` (4x4)."""
        axis = rng.standard_normal(3)
        angle = np.deg2rad(self.pose_deg) * rng.uniform(-1, 1)
        wrong = np.array(cam_to_world, dtype=np.float64, copy=True)
        wrong[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() @ wrong[:3, :3]
        wrong[:3, 3] += rng.uniform(-1, 1, 3) * self.pose_mm / 1000.0
        return wrong
