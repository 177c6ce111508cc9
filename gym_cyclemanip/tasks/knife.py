"""The kitchen knife shared by the knife tasks (dual-knife chopping, carrot cutting): its shape, the
stand it rests on, where to grasp it, and a per-knife stroke counter on blade contacts.

Knife body frame: origin at the handle's centre, +x along the knife toward the tip, +z up when the knife
stands as it rests (blade vertical, edge down). The blade's spine is flush with the handle's top and its
edge hangs `blade_drop` below the handle's bottom. At rest the handle lies flat on a static stand of
exactly that height while the edge touches the table: the flat handle face keeps the knife from rolling
and the two supports keep it from tipping. The stand ends STAND_GAP short of the blade, so a knife put
back a little off (it slips a few mm along the grasp over many strokes) still lands its handle on the
stand, not its blade (a first version, with a 2 mm gap and the edge hanging free above the table, put
the blade on the stand and the knife fell over in 2 of 200 carrot-cutting episodes).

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

from gym_cyclemanip.counting import ContactOnsetCounter, PeakCounter
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import TABLE_Z

HANDLE_HALF = 0.011  # half width and half height of the square handle
BLADE_HALF_THICK = 0.002
GRASP_ABOVE_CENTRE = 0.022
STAND_BACK = 0.03  # the stand runs from this far behind the handle's centre to STAND_GAP short of the blade
STAND_GAP = 0.012
STAND_HALF_WIDTH = 0.012
# Contact counting (per physics substep, notes A.3): onset after 2 substeps in contact, release after
# 15 without; the blade must rise REARM_HEIGHT above where it touched before the next stroke counts, so
# a blade resting and trembling on the target counts once.
ON_STEPS, OFF_STEPS, REARM_HEIGHT = 2, 15, 0.01
NEAR_MARGIN = 0.02  # within this of the target, contacts are sampled every substep
DIP_PROMINENCE = 0.02  # the height cross-check's threshold (the experts' strokes dip 5-6.4 cm)
# Knife stands lie at y in this range. The palm reaches 5 cm to each side of the tcp along the finger
# axis (~world y for a knife along x), and the pedestals' front faces are at y = -0.24: at y = -0.19 the
# palm hit the pedestal while grasping and the arm missed the stand by 1.5 cm (1 of 200 episodes).
KNIFE_Y_RANGE = (-0.165, -0.14)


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
    """A free knife body `name` with geoms `<name>_handle` and `<name>_blade`.

    condim 3: the grasp's torsional friction comes from the pads (condim 6, the pair's maximum applies);
    resting and striking contacts need none, and fewer constraint rows keep the physics fast."""
    body = spec.worldbody.add_body(name=name, pos=[0, 0, 1])
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=f"{name}_handle", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[shape.handle_half_len, HANDLE_HALF, HANDLE_HALF], mass=shape.handle_mass,
                  rgba=[0.2, 0.15, 0.12, 1], friction=[1.5, 0.02, 0.001], condim=3,
                  contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    body.add_geom(name=f"{name}_blade", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(shape.blade_centre),
                  size=list(shape.blade_half), mass=shape.blade_mass, rgba=[0.78, 0.8, 0.83, 1],
                  friction=[0.6, 0.005, 0.0001], condim=3, contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)


def add_stand(spec: mujoco.MjSpec, name: str, xy, yaw: float, shape: KnifeShape) -> None:
    """A static block under the knife's handle (xy = the handle's centre), as high as the blade hangs below
    the handle, reaching from STAND_BACK behind the centre to STAND_GAP short of the blade."""
    h = shape.blade_drop / 2
    back, front = -STAND_BACK, shape.handle_half_len - STAND_GAP
    centre = np.asarray(xy) + (back + front) / 2 * knife_axis(yaw)
    spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=[*centre, TABLE_Z + h],
                            quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
                            size=[(front - back) / 2, STAND_HALF_WIDTH, h],
                            rgba=[0.1, 0.1, 0.1, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)


def place_knife(model: mujoco.MjModel, data: mujoco.MjData, name: str, xy, yaw: float, shape: KnifeShape) -> None:
    adr = model.jnt_qposadr[model.joint(f"{name}_free").id]
    data.qpos[adr:adr + 3] = [*xy, shape.rest_centre_z]
    data.qpos[adr + 3:adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]


def knife_axis(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw), np.sin(yaw)])


def box_aabb(data: mujoco.MjData, geom: int, half) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounding box of a box geom: its centre and half extents (|R| @ half)."""
    return data.geom_xpos[geom].copy(), np.abs(data.geom_xmat[geom].reshape(3, 3)) @ np.asarray(half)


MAX_REAIM = 0.02  # the experts correct a stroke's depth by at most this much (`stroke_depth_correction`)


def edge_middle_z(data: mujoco.MjData, blade_geom: int, blade_half) -> float:
    """World height of the middle of the blade's edge (the point a carrot cut aims at the carrot's axis)."""
    return float(data.geom_xpos[blade_geom][2] - data.geom_xmat[blade_geom].reshape(3, 3)[2, 2] * blade_half[2])


def stroke_depth_correction(tcp_z: float, edge_z: float, shape: KnifeShape) -> float:
    """How far (m, world z; negative: deeper) a stroke's planned tcp target must move so that the edge point
    that strikes (`edge_z` now: the blade's lowest point on a board, its middle over a carrot) goes where the
    plan meant the edge to go, from the tcp and that point now.

    The knife pitches in the grasp: each impact turns it by about a degree (7 degrees at a dual-knife
    expert's first stroke, 11 after four, in a clean episode) and 0.01 rad of joint noise made it 16-19
    degrees, which lifts the blade's lowest point; strokes planned at reset for a level knife then stopped
    1-3 mm short of their target and missed the count. An expert that measures this when each stroke
    starts reaches the target, and its noise-injected demonstrations show strokes that go deeper for a
    pitched knife."""
    return float(np.clip((tcp_z - edge_z) - shape.tcp_above_edge, -MAX_REAIM, MAX_REAIM))


def height_dips(heights: list[float]) -> int:
    """The height cross-check reported beside a contact count: dips of a held blade's lowest point (one
    sample per control step while over the target, `StrokeCounter.over_target`) by at least
    DIP_PROMINENCE, whatever the blade touched."""
    return int(PeakCounter(prominence=DIP_PROMINENCE, min_distance=3).peaks(-np.asarray(heights)).size)


class StrokeCounter:
    """Counts one held knife's strokes on a target geom: blade/target contact onsets with hysteresis,
    sampled every physics substep while the blade is near the target, re-armed only after the blade rose
    REARM_HEIGHT (the knife-height cross-check), and only while the knife is held.

    Per control step: `begin_control_step()` (before the physics: is the blade near the target?), then
    `substep()` after every physics substep if the task runs them, then `end_control_step()`. "Near" is a
    test of world bounding boxes with a margin for the blade's speed (a knife resting on its stand has its
    edge below the target's top, but far from it horizontally); while the blade is not near, its substeps
    are accounted as contact-free in one go. Inside a near step only the blade's height is checked per
    substep (in plain floats: this runs 25 times per control step), and the contact query only when the
    blade is as low as the target's top."""

    def __init__(self, wc, blade_geom: int, blade_half, target_geom: int,
                 target_aabb: Callable[[], tuple[np.ndarray, np.ndarray]], target_static: bool = False):
        """`target_aabb()` gives the target's world bounding box now (centre, half extents); with
        `target_static` it is read once, at the first control step (a geom fixed to the world; its pose is
        known only after the model's first forward pass)."""
        self.wc = wc
        self.blade_geom, self.blade_half = blade_geom, np.asarray(blade_half)
        self._half = [float(v) for v in blade_half]
        self.target_geom, self.target_aabb = target_geom, target_aabb
        self._static = target_static
        self._static_box: tuple[np.ndarray, np.ndarray] | None = None
        self.counter = ContactOnsetCounter(on_steps=ON_STEPS, off_steps=OFF_STEPS, rearm_height=REARM_HEIGHT)
        self._last_centre: np.ndarray | None = None
        self.active = False
        self._top = 0.0
        self.contact_substeps = 0  # substeps with the blade touching the target (for tests and details)

    @property
    def onsets(self) -> list[int]:
        return self.counter.onsets

    def _target_box(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._static:
            return self.target_aabb()
        if self._static_box is None:
            self._static_box = self.target_aabb()
        return self._static_box

    def blade_low(self) -> float:
        d, g, h = self.wc.data, self.blade_geom, self._half
        r = d.geom_xmat[g].tolist()
        return float(d.geom_xpos[g][2]) - (abs(r[6]) * h[0] + abs(r[7]) * h[1] + abs(r[8]) * h[2])

    def over_target(self) -> bool:
        """The blade's horizontal bounding box overlaps the target's (the blade is above or at it)."""
        centre, half = box_aabb(self.wc.data, self.blade_geom, self.blade_half)
        t_centre, t_half = self._target_box()
        return bool(np.all(np.abs(centre[:2] - t_centre[:2]) <= half[:2] + t_half[:2]))

    def begin_control_step(self) -> bool:
        """Could the blade reach the target within the coming control step (at 3x its last speed)?"""
        centre, half = box_aabb(self.wc.data, self.blade_geom, self.blade_half)
        travel = 0.0 if self._last_centre is None else float(np.linalg.norm(centre - self._last_centre))
        t_centre, t_half = self._target_box()
        self.active = bool(np.all(np.abs(centre - t_centre) <= half + t_half + NEAR_MARGIN + 3 * travel))
        if self.active:
            self._top = float(t_centre[2] + t_half[2])
        return self.active

    def substep(self, time_index: int, allowed: bool) -> None:
        if not self.active:
            return
        if not self._static:  # a moving target: its top now
            t_centre, t_half = self.target_aabb()
            self._top = float(t_centre[2] + t_half[2])
        low = self.blade_low()
        touching = low <= self._top and self.wc.touching_pair(self.blade_geom, self.target_geom)
        self.contact_substeps += touching
        self.counter.update(touching, time_index, height=low, allowed=allowed)

    def end_control_step(self, substeps: int) -> None:
        if not self.active:
            self.counter.idle(substeps, height=self.blade_low())
        self._last_centre = self.wc.data.geom_xpos[self.blade_geom].copy()
