"""The simulated robot and the head camera, checked against geometry we know."""

import mujoco
import numpy as np

from gym_cyclemanip.camera import RGBDCamera
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.scene import (
    ARMS,
    HEAD_CAMERA,
    PHYSICS_DT,
    SUBSTEPS,
    TABLE_Z,
    add_free_box,
    build_scene,
)
from gym_cyclemanip.workcell import Workcell, home_joint_vector, home_tcp


def test_rates_and_dimensions():
    model = build_scene()
    assert PHYSICS_DT == 0.002 and SUBSTEPS == 25  # 500 Hz physics, 20 Hz control
    assert model.nu == 16  # 2 x (6 joints + 2 finger slides)
    wc = Workcell(model)
    wc.set_joint_vector(home_joint_vector())
    assert wc.joint_vector().shape == (14,)
    assert wc.ee_pose().shape == (16,)


def test_home_pose_is_top_down_where_documented():
    wc = Workcell(build_scene())
    wc.set_joint_vector(home_joint_vector())
    mujoco.mj_forward(wc.model, wc.data)
    for side in ARMS:
        np.testing.assert_allclose(wc.tcp(side), home_tcp(side), atol=2e-3)
        approach = wc.data.site_xmat[wc.arms[side].tcp_site].reshape(3, 3)[:, 2]
        assert approach[2] < -0.999  # the gripper points straight down


def test_arms_hold_their_pose_under_gravity_and_grippers_open_and_close():
    wc = Workcell(build_scene())
    q = home_joint_vector()
    wc.set_joint_vector(q)
    for _ in range(20):
        wc.step(q)
    np.testing.assert_allclose(wc.joint_vector(), q, atol=0.02)
    closed = q.copy()
    closed[[6, 13]] = 0.0
    for _ in range(20):
        wc.step(closed)
    assert np.all(wc.joint_vector()[[6, 13]] < 0.002)
    assert GRIPPER_MAX == 0.04


def test_ik_reaches_a_top_down_target():
    wc = Workcell(build_scene())
    target = np.array([-0.25, -0.05, TABLE_Z + 0.12])
    res = wc.ik_top_down("left", target, np.pi / 2)
    assert res.ok
    wc.data.qpos[wc.arms["left"].qpos] = res.q
    mujoco.mj_forward(wc.model, wc.data)
    np.testing.assert_allclose(wc.tcp("left"), target, atol=2e-3)
    rot = wc.data.site_xmat[wc.arms["left"].tcp_site].reshape(3, 3)
    np.testing.assert_allclose(np.abs(rot[:, 2]), np.abs(top_down_rotation(np.pi / 2)[:, 2]), atol=0.02)


def test_point_cloud_recovers_known_object_positions():
    half = 0.03
    centre = np.array([0.1, 0.05])

    def add(spec):
        add_free_box(spec, "probe", [half] * 3, 0.2, [0.9, 0.1, 0.1, 1], pos=[*centre, TABLE_Z + half])

    model = build_scene(add, 224, 224)
    wc = Workcell(model)
    wc.set_joint_vector(home_joint_vector())
    mujoco.mj_forward(model, wc.data)
    cam = RGBDCamera(model, HEAD_CAMERA, 224, 224)
    rgb, depth = cam.render(wc.data)
    assert rgb.shape == (224, 224, 3) and depth.shape == (224, 224)
    cloud = cam.point_cloud(wc.data, rgb, depth, 16384, np.random.default_rng(0), TABLE_Z)
    assert cloud.shape == (16384, 6) and cloud.dtype == np.float32
    xyz, colour = cloud[:, :3], cloud[:, 3:]
    # The table surface is the plane z = TABLE_Z.
    table = (np.abs(xyz[:, 0] - centre[0]) > 0.08) & (xyz[:, 2] < TABLE_Z + 0.01)
    assert abs(np.median(xyz[table, 2]) - TABLE_Z) < 2e-3
    # Red points are the box: its top face at TABLE_Z + 2 * half, centred on `centre`.
    red = (colour[:, 0] > 0.5) & (colour[:, 1] < 0.3)
    assert red.sum() > 20
    assert abs(xyz[red, 2].max() - (TABLE_Z + 2 * half)) < 3e-3
    top = red & (xyz[:, 2] > TABLE_Z + 2 * half - 3e-3)
    np.testing.assert_allclose(xyz[top, :2].mean(axis=0), centre, atol=4e-3)
    assert np.all(np.abs(xyz[red, :2] - centre) < half + 3e-3)
    # More points than cropped pixels: every pixel is used (with repeats), still inside the crop.
    dense = cam.point_cloud(wc.data, rgb, depth, 60_000, np.random.default_rng(0), TABLE_Z)
    assert dense.shape == (60_000, 6) and dense[:, 2].min() > TABLE_Z - 0.006
    cam.close()
