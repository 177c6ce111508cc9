"""One AgileX Piper arm built from primitive shapes on the published kinematics.

The kinematic tree, joint ranges and inertias come from `assets/piper/piper_grav_comp.xml`, vendored
unchanged from the MIT-licensed `piper-control` package (notice in `assets/piper/LICENSE`). That file has
no geometry and no actuators; this module adds capsules and boxes for collision and rendering, a `tcp`
site between the finger pads, position actuators and gravity compensation. Meshes are not used on
purpose: they are not available offline and render ~20x slower (notes/mujoco-sim.md §1).

Frames (verified in tests/test_scene.py): at q = 0 the arm is folded and the gripper points along the
base's +x; the gripper frame's +z is the approach axis, finger0 closes along -y and finger1 along +y.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

ASSET = Path(__file__).parent / "assets" / "piper" / "piper_grav_comp.xml"

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 7))
FINGER_JOINTS = ("joint7", "joint8")
# Position-actuator stiffness per joint; the wrist joints carry little load (notes/mujoco-sim.md A.4).
JOINT_KP = (400.0, 400.0, 400.0, 100.0, 100.0, 50.0)
GRIPPER_KP = 1500.0  # a weaker grip lets the hammer rotate out of the fingers (§4.3 item 5)
GRIPPER_FORCE = 25.0
GRIPPER_MAX = 0.04  # finger travel in metres; 0 = closed, 0.04 = fully open (8 cm between pads)
TCP_Z = 0.11  # the pads' centre along the gripper's approach axis

ARM_RGBA = (0.85, 0.85, 0.88, 1.0)
DARK_RGBA = (0.15, 0.15, 0.18, 1.0)

# Collision groups: arm geoms touch the world and objects but never each other (primitive capsules of
# non-adjacent links overlap at home, notes/mujoco-sim.md §4.3 item 3).
ARM_CONTYPE, ARM_CONAFFINITY = 2, 0
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3


def _capsule(body: mujoco.MjsBody, start, end, radius: float, rgba=ARM_RGBA) -> None:
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*start, *end],
        size=[radius, 0, 0],
        rgba=rgba,
        contype=ARM_CONTYPE,
        conaffinity=ARM_CONAFFINITY,
        group=1,
    )


def build_piper_arm() -> mujoco.MjSpec:
    """Return an MjSpec holding one Piper arm with geometry, a `tcp` site and 8 position actuators.

    Actuators are named like their joints; the two finger slides have separate actuators so that the
    caller can drive them with one gripper command.
    """
    spec = mujoco.MjSpec.from_file(str(ASSET))
    body = spec.body

    base = body("arm_base_link")
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, 0.05], size=[0.05, 0.05, 0],
                  rgba=DARK_RGBA, contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY, group=1)
    # link1 rotates about the base's vertical axis; a sphere covers the shoulder.
    body("link1").add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.045, 0, 0], rgba=ARM_RGBA,
                           contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY, group=1)
    # Each capsule runs from a link's origin to the origin of its child (offsets from the kinematics).
    _capsule(body("link2"), [0, 0, 0], [0.28358, 0.028726, 0], 0.035)
    _capsule(body("link3"), [0, 0, 0], [-0.24221, 0.068514, 0], 0.03)
    body("link4").add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], rgba=ARM_RGBA,
                           contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY, group=1)
    _capsule(body("link5"), [0, 0, 0], [0, 0.091, 0.0014], 0.028)

    gripper = body("gripper")
    gripper.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, 0.04], size=[0.025, 0.05, 0.03],
                     rgba=DARK_RGBA, contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY, group=1)
    gripper.add_site(name="tcp", pos=[0, 0, TCP_Z], size=[0.005, 0, 0], rgba=(1, 0, 0, 0.5), group=4)

    # Pads: finger0's local y is the gripper's +z, finger1's local y is the gripper's -z, so the same
    # pad centre needs opposite local offsets (the mirrored-frame pitfall, notes §4.3 item 2).
    for finger, sign in (("finger0", -1.0), ("finger1", 1.0)):
        body(finger).add_geom(
            name=f"{finger}_pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[0, sign * (0.135 - TCP_Z), -0.006],
            size=[0.012, 0.03, 0.005],
            rgba=DARK_RGBA,
            friction=[1.5, 0.02, 0.001],
            condim=6,
            solref=[0.01, 1],
            contype=ARM_CONTYPE,
            conaffinity=ARM_CONAFFINITY,
            group=1,
        )

    for name in ("link1", "link2", "link3", "link4", "link5", "link6", "gripper_link", "gripper",
                 "finger0", "finger1"):
        body(name).gravcomp = 1.0

    for joint, kp in zip(ARM_JOINTS, JOINT_KP):
        act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=0.1 * np.sqrt(kp))
        jnt = spec.joint(joint)
        act.ctrlrange = jnt.range
        act.ctrllimited = True
    for joint in FINGER_JOINTS:
        act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=GRIPPER_KP)
        act.ctrlrange = [0.0, GRIPPER_MAX]
        act.ctrllimited = True
        act.forcerange = [-GRIPPER_FORCE, GRIPPER_FORCE]
        act.forcelimited = True
        spec.joint(joint).actfrcrange = [-GRIPPER_FORCE, GRIPPER_FORCE]
    return spec
