"""The bimanual Piper workcell shared by every task: a table, two arms on pedestals, lights, a head camera.

Tasks call `build_scene(add_objects)` with a function that adds their free bodies to the world; the
scene is compiled once per env and randomised in `reset` by writing qpos (not by recompiling).

World frame: the table top is the plane z = TABLE_Z; the arms stand at y = ARM_Y facing +y, the left
arm at negative x. The head camera looks at the workspace from behind and above the arms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from gym_cyclemanip.piper import (
    ARM_JOINTS,
    FINGER_JOINTS,
    WORLD_CONAFFINITY,
    WORLD_CONTYPE,
    build_piper_arm,
)

TABLE_Z = 0.75
ARM_X = 0.3  # each base is this far from the centre line
ARM_Y = -0.3
PEDESTAL_H = 0.15  # the Piper reaches top-down poses only ~0.16 m above its base (notes §4.3 item 1)
PHYSICS_DT = 0.002  # 500 Hz
CONTROL_HZ = 20
SUBSTEPS = round(1.0 / (CONTROL_HZ * PHYSICS_DT))
HEAD_CAMERA = "head"
ARMS = ("left", "right")


@dataclass(frozen=True)
class ArmIndex:
    """Addresses of one arm's joints and actuators in the compiled model."""

    qpos: np.ndarray  # 6 arm joints
    finger_qpos: np.ndarray  # 2 finger slides
    dof: np.ndarray  # 6 arm dofs (for Jacobians)
    ctrl: np.ndarray  # 6 arm actuators
    finger_ctrl: np.ndarray  # 2 finger actuators
    tcp_site: int
    gripper_body: int
    pad_geoms: tuple[int, int]


def build_scene(add_objects: Callable[[mujoco.MjSpec], None] | None = None,
                width: int = 224, height: int = 224) -> mujoco.MjModel:
    """Compile the workcell with the task's objects. `width`/`height` size the offscreen buffer."""
    spec = mujoco.MjSpec()
    spec.option.timestep = PHYSICS_DT
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10  # cuts the slow slide of held objects 2.5x (notes §4.3 item 6)
    spec.visual.quality.shadowsize = 0  # shadows cost 30-70x in render time (notes §1)
    spec.visual.quality.offsamples = 0  # no MSAA: crisp depth edges and 3x faster renders
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.stat.extent = 2.0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.stat.center = [0, 0, TABLE_Z]

    world = spec.worldbody
    world.add_light(pos=[0, -0.6, 2.4], dir=[0, 0.3, -1], diffuse=[0.7, 0.7, 0.7],
                    castshadow=False)
    world.add_light(pos=[0.8, 0.8, 2.0], dir=[-0.4, -0.4, -1], diffuse=[0.3, 0.3, 0.3],
                    castshadow=False)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.05],
                   rgba=[0.35, 0.37, 0.4, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, TABLE_Z - 0.025],
                   size=[0.6, 0.45, 0.025], rgba=[0.62, 0.5, 0.38, 1], friction=[1.0, 0.005, 0.0001],
                   contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    for x, side in ((-ARM_X, "left"), (ARM_X, "right")):
        world.add_geom(name=f"{side}_pedestal", type=mujoco.mjtGeom.mjGEOM_BOX,
                       pos=[x, ARM_Y, TABLE_Z + PEDESTAL_H / 2], size=[0.06, 0.06, PEDESTAL_H / 2],
                       rgba=[0.25, 0.25, 0.28, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        frame = world.add_frame(pos=[x, ARM_Y, TABLE_Z + PEDESTAL_H],
                                quat=[np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # base +x -> world +y
        arm = build_piper_arm()
        frame.attach_body(arm.body("arm_base_link"), f"{side}/", "")

    # Head camera behind and above the arms, looking at the middle of the workspace.
    cam_pos = np.array([0.0, -0.72, TABLE_Z + 0.85])
    target = np.array([0.0, -0.02, TABLE_Z])
    forward = (target - cam_pos) / np.linalg.norm(target - cam_pos)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    world.add_camera(name=HEAD_CAMERA, pos=cam_pos, fovy=50,
                     xyaxes=[*right, *up])  # MuJoCo cameras look along their -z

    if add_objects is not None:
        add_objects(spec)
    return spec.compile()


def arm_index(model: mujoco.MjModel, side: str) -> ArmIndex:
    """Look up one arm's addresses by the `left/` or `right/` prefix."""
    def jid(name):
        return model.joint(f"{side}/{name}").id

    return ArmIndex(
        qpos=np.array([model.jnt_qposadr[jid(j)] for j in ARM_JOINTS]),
        finger_qpos=np.array([model.jnt_qposadr[jid(j)] for j in FINGER_JOINTS]),
        dof=np.array([model.jnt_dofadr[jid(j)] for j in ARM_JOINTS]),
        ctrl=np.array([model.actuator(f"{side}/{j}").id for j in ARM_JOINTS]),
        finger_ctrl=np.array([model.actuator(f"{side}/{j}").id for j in FINGER_JOINTS]),
        tcp_site=model.site(f"{side}/tcp").id,
        gripper_body=model.body(f"{side}/gripper").id,
        pad_geoms=(model.geom(f"{side}/finger0_pad").id, model.geom(f"{side}/finger1_pad").id),
    )


def robot_geoms(model: mujoco.MjModel) -> list[int]:
    """The rig's own geoms: both arms (every body under `left/` or `right/`) and their pedestals. What a real rig
    knows of itself too (its URDF and mounting), so removing their points needs no knowledge of the objects."""
    arm_bodies = {b for b in range(model.nbody) if model.body(b).name.startswith(tuple(f"{a}/" for a in ARMS))}
    pedestals = {model.geom(f"{a}_pedestal").id for a in ARMS}
    return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in arm_bodies or g in pedestals]


def add_free_box(spec: mujoco.MjSpec, name: str, half_size, mass: float, rgba, pos=(0, 0, 1.0),
                 friction=(1.0, 0.005, 0.0001)) -> mujoco.MjsBody:
    """Add a free-floating box body with one geom named `<name>_geom`."""
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=f"{name}_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half_size), mass=mass,
                  rgba=list(rgba), friction=list(friction), condim=4,
                  contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    return body


def add_ring_stand(spec: mujoco.MjSpec, name: str, xy, radius: float, height: float, segments: int,
                   half_thickness: float = 0.002, rgba=(0.35, 0.3, 0.25, 1)) -> mujoco.MjsBody:
    """A static ring of `segments` boxes on the table around `xy` (a dropper's or a whisk's stand): box centres
    at `radius`, each `2 half_thickness` thick, slightly overlapping its neighbours, `height` tall."""
    body = spec.worldbody.add_body(name=name, pos=[*xy, TABLE_Z])
    half_w = radius * np.tan(np.pi / segments) + 0.001
    for k in range(segments):
        ang = 2 * np.pi * k / segments
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[radius * np.cos(ang), radius * np.sin(ang), height / 2],
                      quat=[np.cos(ang / 2), 0, 0, np.sin(ang / 2)], size=[half_thickness, half_w, height / 2],
                      rgba=list(rgba), contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
    return body
