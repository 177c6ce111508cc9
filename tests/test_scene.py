"""The simulated robot and the head camera, checked against geometry we know."""

import mujoco
import numpy as np

from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.scene import (
    ARMS,
    PHYSICS_DT,
    SUBSTEPS,
    TABLE_Z,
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
