"""The kitchen knife shared by the knife tasks (dual-knife chopping, carrot cutting): its shape, the
stand it rests on, where to grasp it, and a per-knife stroke counter on blade contacts.

Knife body frame: origin at the handle's centre, +x along the knife toward the tip, +z up when the knife
stands as it rests (blade vertical, edge down). The blade's spine is flush with the handle's top and its
edge hangs BLADE_DROP below the handle's bottom, so at rest the handle lies on a static stand of exactly
that height while the edge just touches the table: two supports, so the knife can neither roll nor tip.

Grasp: top-down on the handle, fingers closing across it, between the handle's centre and the blade
(near the centre of mass, so a strike's torque about the finger axis stays small; the hammer's recipe,
notes/mujoco-sim.md §4.3 item 5). The tcp sits GRASP_ABOVE_CENTRE above the handle's centre line: the
pads then end 3 mm above the handle's bottom and never touch the stand.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from gym_cyclemanip.counting import ContactOnsetCounter
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import TABLE_Z

HANDLE_HALF = 0.011  # half width and half height of the square handle
BLADE_HALF_THICK = 0.002
GRASP_ABOVE_CENTRE = 0.022
STAND_HALF = (0.035, 0.012)  # along and across the handle
# Contact counting (per physics substep, notes A.3): onset after 2 substeps in contact, release after
# 15 without; the blade must rise REARM_HEIGHT above where it touched before the next stroke counts, so
# a blade resting and trembling on the target counts once.
ON_STEPS, OFF_STEPS, REARM_HEIGHT = 2, 15, 0.01
NEAR_MARGIN = 0.02  # within this of the target, contacts are sampled every substep


@dataclass(frozen=True)
class KnifeShape:
    handle_half_len: float
    blade_len: float
    blade_height: float
    handle_mass: float
    blade_mass: float

    @classmethod
    def sample(cls, rng: np.random.Generator) -> KnifeShape:
        return cls(handle_half_len=float(rng.uniform(0.045, 0.055)), blade_len=float(rng.uniform(0.11, 0.13)),
                   blade_height=float(rng.uniform(0.04, 0.046)), handle_mass=float(rng.uniform(0.1, 0.13)),
                   blade_mass=float(rng.uniform(0.05, 0.07)))

    @property
    def blade_drop(self) -> float:
        """How far the edge hangs below the handle's bottom (= the stand's height)."""
        return self.blade_height - 2 * HANDLE_HALF

    @property
    def blade_centre(self) -> np.ndarray:
        return np.array([self.handle_half_len + self.blade_len / 2, 0.0, HANDLE_HALF - self.blade_height / 2])

    @property
    def blade_half(self) -> np.ndarray:
        return np.array([self.blade_len / 2, BLADE_HALF_THICK, self.blade_height / 2])

    @property
    def grasp_offset(self) -> float:
        """Grasp point along the knife from the handle's centre: toward the centre of mass, but with the
        2.4 cm-wide pads fully on the handle."""
        com = self.blade_mass * self.blade_centre[0] / (self.handle_mass + self.blade_mass)
        return min(com, self.handle_half_len - 0.014)

    @property
    def rest_centre_z(self) -> float:
        """Handle centre height when the knife rests on its stand (edge on the table)."""
        return TABLE_Z + self.blade_drop + HANDLE_HALF

    @property
    def tcp_above_edge(self) -> float:
        """Vertical distance from the tcp of a top-down grasp down to the blade's edge."""
        return GRASP_ABOVE_CENTRE + HANDLE_HALF + self.blade_drop


def add_knife(spec: mujoco.MjSpec, name: str, shape: KnifeShape) -> None:
    """A free knife body `name` with geoms `<name>_handle` and `<name>_blade`."""
    body = spec.worldbody.add_body(name=name, pos=[0, 0, 1])
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=f"{name}_handle", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[shape.handle_half_len, HANDLE_HALF, HANDLE_HALF], mass=shape.handle_mass,
                  rgba=[0.2, 0.15, 0.12, 1], friction=[1.5, 0.02, 0.001], condim=4,
                  contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    body.add_geom(name=f"{name}_blade", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(shape.blade_centre),
                  size=list(shape.blade_half), mass=shape.blade_mass, rgba=[0.78, 0.8, 0.83, 1],
                  friction=[0.6, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)


def add_stand(spec: mujoco.MjSpec, name: str, xy, yaw: float, shape: KnifeShape) -> None:
    """A static block under the knife's handle, as high as the blade hangs below the handle."""
    h = shape.blade_drop / 2
    spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=[*xy, TABLE_Z + h],
                            quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], size=[*STAND_HALF, h],
                            rgba=[0.1, 0.1, 0.1, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)


def place_knife(model: mujoco.MjModel, data: mujoco.MjData, name: str, xy, yaw: float, shape: KnifeShape) -> None:
    adr = model.jnt_qposadr[model.joint(f"{name}_free").id]
    data.qpos[adr:adr + 3] = [*xy, shape.rest_centre_z]
    data.qpos[adr + 3:adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]


def knife_axis(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw), np.sin(yaw)])


def box_low_z(data: mujoco.MjData, geom: int, half) -> float:
    """Lowest point of a box geom (its extent along z is sum_i |R[2, i]| * half_i)."""
    return float(data.geom_xpos[geom][2] - np.abs(data.geom_xmat[geom][6:9]) @ np.asarray(half))


def box_high_z(data: mujoco.MjData, geom: int, half) -> float:
    return float(data.geom_xpos[geom][2] + np.abs(data.geom_xmat[geom][6:9]) @ np.asarray(half))


class StrokeCounter:
    """Counts one held knife's strokes on a target geom: blade/target contact onsets with hysteresis,
    sampled every physics substep while the blade is near the target, re-armed only after the blade rose
    REARM_HEIGHT (the knife-height cross-check), and only while the knife is held."""

    def __init__(self, wc, blade_geom: int, blade_half, target_geom: int, target_top: Callable[[], float]):
        """`target_top()` gives the target's highest point now (world z); it may move."""
        self.wc = wc
        self.blade_geom, self.blade_half = blade_geom, np.asarray(blade_half)
        self.target_geom, self.target_top = target_geom, target_top
        self.counter = ContactOnsetCounter(on_steps=ON_STEPS, off_steps=OFF_STEPS, rearm_height=REARM_HEIGHT)
        self._last_low: float | None = None
        self.contact_substeps = 0  # substeps with the blade touching the target (for the details)

    @property
    def onsets(self) -> list[int]:
        return self.counter.onsets

    def blade_low(self) -> float:
        return box_low_z(self.wc.data, self.blade_geom, self.blade_half)

    def near(self) -> bool:
        """Could the blade reach the target within the coming control step (at 3x its last speed)?"""
        low = self.blade_low()
        travel = 0.0 if self._last_low is None else abs(low - self._last_low)
        return low <= self.target_top() + NEAR_MARGIN + 3 * travel

    def substep(self, time_index: int, allowed: bool) -> None:
        low = self.blade_low()
        touching = (low <= self.target_top() and self.wc.touching_pair(self.blade_geom, self.target_geom))
        self.contact_substeps += touching
        self.counter.update(touching, time_index, height=low, allowed=allowed)

    def idle(self, n: int) -> None:
        self.counter.idle(n, height=self.blade_low())

    def end_control_step(self) -> None:
        self._last_low = self.blade_low()
