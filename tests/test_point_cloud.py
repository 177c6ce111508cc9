"""The shared depth -> cloud function (gym_cyclemanip/point_cloud.py) on frames the real renderer draws, checked
against geometry we know and against MuJoCo's own segmentation of the same frame."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import gym_cyclemanip
from gym_cyclemanip.camera import RGBDCamera
from gym_cyclemanip.point_cloud import (
    CloudSpec,
    EmptyCloudError,
    Intrinsics,
    RobotMask,
    depth_to_cloud,
    fit_table_plane,
    unproject,
)
from gym_cyclemanip.scene import HEAD_CAMERA, TABLE_Z, add_free_box, build_scene, robot_geoms
from gym_cyclemanip.workcell import Workcell, home_joint_vector

SIZE = 128
HALF = 0.03
CENTRE = np.array([0.1, 0.05])


@pytest.fixture(scope="module")
def frame():
    """A red 6 cm box on the table in front of the two arms at home, rendered by the head camera, with the
    geom each pixel shows (MuJoCo's segmentation render of the same scene)."""
    def add(spec):
        add_free_box(spec, "probe", [HALF] * 3, 0.2, [0.9, 0.1, 0.1, 1], pos=[*CENTRE, TABLE_Z + HALF])

    model = build_scene(add, SIZE, SIZE)
    wc = Workcell(model)
    wc.set_joint_vector(home_joint_vector())
    mujoco.mj_forward(model, wc.data)
    cam = RGBDCamera(model, HEAD_CAMERA, SIZE, SIZE)
    rgb, depth = cam.render(wc.data)
    with mujoco.Renderer(model, SIZE, SIZE) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(wc.data, HEAD_CAMERA)
        segment = renderer.render()[..., 0]  # object id per pixel (geoms: the object type is mjOBJ_GEOM)
    yield model, wc.data, cam, rgb, depth, segment
    cam.close()


def pixel_geoms(cloud, depth, cam, data, segment, pose=None):
    """The geom each cloud point was unprojected from (points are exact unprojections of pixels, with the camera's
    true pose or with `pose`)."""
    xyz, pix = unproject(depth, cam.intrinsics, cam.cam_to_world(data) if pose is None else pose)
    nearest = np.argmin(((cloud[:, None, :3] - xyz[None]) ** 2).sum(-1), axis=1)
    return segment.reshape(-1)[pix[nearest]]


def test_the_cloud_keeps_the_object_drops_the_table_and_the_arms(frame):
    model, data, cam, rgb, depth, segment = frame
    mask = RobotMask(model, robot_geoms(model))
    spec = CloudSpec(n_points=128)
    cloud = cam.point_cloud(data, rgb, depth, spec, np.random.default_rng(0), lambda p: mask(p, data))
    assert cloud.shape == (128, 6) and cloud.dtype == np.float32
    xyz, colour = cloud[:, :3], cloud[:, 3:]
    assert xyz[:, 2].min() > TABLE_Z + 0.01  # the table is cropped away
    box = model.geom("probe_geom").id
    robot = set(robot_geoms(model))
    geoms = pixel_geoms(cloud, depth, cam, data, segment)
    assert not robot & set(geoms.tolist())  # no point on an arm, a gripper or a pedestal
    assert np.all(geoms == box)  # so the box is all that is left
    assert np.all(colour[:, 0] > 2 * np.maximum(colour[:, 1], colour[:, 2]))  # red (its faces shaded)
    # the box's top face at TABLE_Z + 2 HALF, centred on CENTRE, and no point outside the box
    assert abs(xyz[:, 2].max() - (TABLE_Z + 2 * HALF)) < 3e-3
    top = xyz[:, 2] > TABLE_Z + 2 * HALF - 3e-3
    np.testing.assert_allclose(xyz[top, :2].mean(axis=0), CENTRE, atol=6e-3)
    assert np.all(np.abs(xyz[:, :2] - CENTRE) < HALF + 3e-3)
    # without the robot mask the arms are most of what is above the table
    with_arms = cam.point_cloud(data, rgb, depth, spec, np.random.default_rng(0))
    assert np.mean(np.isin(pixel_geoms(with_arms, depth, cam, data, segment), list(robot))) > 0.5


def test_sampling_is_deterministic_under_a_seed_and_spreads_the_points(frame):
    model, data, cam, rgb, depth, _ = frame
    pose = cam.cam_to_world(data)
    spec = CloudSpec(n_points=256, color=False)
    a = depth_to_cloud(depth, cam.intrinsics, pose, spec, np.random.default_rng(3))
    b = depth_to_cloud(depth, cam.intrinsics, pose, spec, np.random.default_rng(3))
    c = depth_to_cloud(depth, cam.intrinsics, pose, spec, np.random.default_rng(4))
    assert a.shape == (256, 3) and np.array_equal(a, b) and not np.array_equal(a, c)
    # farthest-point sampling covers the cropped cloud more evenly than uniform sampling: the largest distance
    # from a cropped point to its nearest sample is smaller
    everything = depth_to_cloud(depth, cam.intrinsics, pose, CloudSpec(n_points=4000, color=False, voxel=None),
                                np.random.default_rng(0))
    uniform = depth_to_cloud(depth, cam.intrinsics, pose, CloudSpec(n_points=256, color=False, sampling="uniform"),
                             np.random.default_rng(3))

    def coverage(sample):
        return np.sqrt(((everything[:, None] - sample[None]) ** 2).sum(-1).min(1)).max()

    assert coverage(a) < 0.8 * coverage(uniform)
    # the first k points of a farthest-point cloud are spread too: a policy reading fewer points takes them
    assert coverage(a[:64]) < coverage(uniform[:64])
    # integer depth is millimetres (a RealSense's uint16): the same points to within a millimetre (within the
    # 65 m that uint16 mm can hold: the renderer's far plane lies beyond)
    near = np.where(depth < 5.0, depth, 0.0)
    exact, _ = unproject(near, cam.intrinsics, pose)
    mm, _ = unproject(np.round(near * 1000).astype(np.uint16), cam.intrinsics, pose)
    assert len(exact) > 0.8 * depth.size and exact.shape == mm.shape and np.abs(exact - mm).max() < 2e-3


def test_bad_calibration_and_an_empty_crop_are_clear_errors(frame):
    model, data, cam, rgb, depth, _ = frame
    pose = cam.cam_to_world(data)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="fx must be a positive number"):
        Intrinsics(0.0, 100.0, 64.0, 64.0, SIZE, SIZE)
    with pytest.raises(ValueError, match="lack"):
        Intrinsics.from_dict({"fx": 100.0, "fy": 100.0})
    small = Intrinsics.from_fovy(50, 64, 64)
    with pytest.raises(ValueError, match="the depth frame is 128x128 but the intrinsics are for 64x64"):
        depth_to_cloud(depth, small, pose, CloudSpec(color=False), rng)
    with pytest.raises(ValueError, match="4x4"):
        depth_to_cloud(depth, cam.intrinsics, pose[:3], CloudSpec(color=False), rng)
    with pytest.raises(ValueError, match="no rgb frame"):
        depth_to_cloud(depth, cam.intrinsics, pose, CloudSpec(), rng)
    with pytest.raises(ValueError, match="crop must be"):
        CloudSpec(crop=((0, 1), (1, 0), (0, 1)))
    # a camera pose that is wrong (looking up, away from the table): nothing in the crop
    flipped = pose.copy()
    flipped[:3, :3] = pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    with pytest.raises(EmptyCloudError, match="no point of the depth frame lies inside the crop box"):
        depth_to_cloud(depth, cam.intrinsics, flipped, CloudSpec(color=False), rng)
    zeros = depth_to_cloud(depth, cam.intrinsics, flipped, CloudSpec(color=False), rng, empty="zeros")
    assert zeros.shape == (256, 3) and not zeros.any()


def test_the_env_cloud_is_the_shared_function_of_its_own_frame():
    env = gym.make(gym_cyclemanip.gym_id("block_hammering"), obs_type="all", image_size=SIZE, n_points=128)
    obs, _ = env.reset(seed=5, options={"target_cycles": 2})
    base = env.unwrapped
    assert obs["point_cloud"].shape == (128, 6)
    # the env's cloud is the function of the frame it rendered, with its own seeded sampling
    cam, data = base._cam(), base.wc.data
    rgb, depth = cam.render(data)
    np.testing.assert_array_equal(rgb, obs["pixels"]["head"])
    again = gym.make(gym_cyclemanip.gym_id("block_hammering"), obs_type="all", image_size=SIZE, n_points=128)
    obs2, _ = again.reset(seed=5, options={"target_cycles": 2})
    np.testing.assert_array_equal(obs["point_cloud"], obs2["point_cloud"])  # a seed gives the same cloud
    mask = RobotMask(base.wc.model, robot_geoms(base.wc.model))
    rng = np.random.default_rng(0)
    cloud = depth_to_cloud(depth, cam.intrinsics, cam.cam_to_world(data), base.cloud_spec, rng, rgb=rgb,
                           exclude=lambda p: mask(p, data))
    # the same set of cropped, robot-free points underlies both (the sampling seeds differ)
    xyz, _ = unproject(depth, cam.intrinsics, cam.cam_to_world(data))
    for c in (cloud, obs["point_cloud"]):
        assert np.min(((c[:, None, :3] - xyz[None]) ** 2).sum(-1), axis=1).max() < 1e-10
        assert not mask(c[:, :3], data).any()
    # the hammer and the block are what the cloud shows: every point within 1 cm of one of the task's bodies
    objects = [g for g in range(base.wc.model.ngeom)
               if base.wc.model.geom_bodyid[g] != 0 and g not in set(robot_geoms(base.wc.model))]
    on_objects = RobotMask(base.wc.model, objects, margin=0.01)(obs["point_cloud"][:, :3], data)
    assert on_objects.all()
    env.close()
    again.close()


def test_a_camera_that_is_not_perfect():
    clean = gym.make(gym_cyclemanip.gym_id("bottle_shaking"), obs_type="point_cloud", image_size=SIZE, n_points=128)
    noisy = gym.make(gym_cyclemanip.gym_id("bottle_shaking"), obs_type="point_cloud", image_size=SIZE, n_points=128,
                     depth_noise=True)
    a, _ = clean.reset(seed=5, options={"target_cycles": 2})
    b, _ = noisy.reset(seed=5, options={"target_cycles": 2})
    np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])  # the same episode, only the camera differs
    assert b["point_cloud"].shape == (128, 6) and not np.array_equal(a["point_cloud"], b["point_cloud"])
    # not a different scene: the clouds' centres agree to within 4 cm (a degree of calibration error moves a point
    # a metre away by 1.7 cm)
    assert np.linalg.norm(a["point_cloud"][:, :3].mean(0) - b["point_cloud"][:, :3].mean(0)) < 0.04
    base = noisy.unwrapped
    cam, data = base._cam(), base.wc.data
    _, depth = cam.render(data)
    frame = base.depth_noise.frame(depth, np.random.default_rng(0))
    lost = frame == 0
    assert 0.002 < lost.mean() < 0.1  # pixels go missing, mostly at edges
    near = (~lost) & (depth < 2.0)
    error = frame[near] - depth[near]
    assert 0.0005 < error.std() < 0.01 and abs(error.mean()) < 0.001
    far = near & (depth > 1.3)
    close = near & (depth < 1.0)
    assert np.abs(frame[far] - depth[far]).mean() > np.abs(frame[close] - depth[close]).mean()  # grows with range
    # the calibration error is fixed for the episode: a few mm and about a degree
    pose, wrong = cam.cam_to_world(data), base._calibration
    assert 0 < np.abs(wrong[:3, 3] - pose[:3, 3]).max() <= 0.003
    angle = np.degrees(np.arccos(np.clip((np.trace(wrong[:3, :3].T @ pose[:3, :3]) - 1) / 2, -1, 1)))
    assert angle <= 1.0 + 1e-6
    noisy.step(base.wc.joint_vector())
    assert base._calibration is wrong
    clean.close()
    noisy.close()


def test_the_crop_follows_the_table_plane_under_a_calibration_error(frame):
    model, data, cam, rgb, depth, segment = frame
    mask = RobotMask(model, robot_geoms(model))
    true = cam.cam_to_world(data)
    # on the exact frame the fitted plane is the table top, and the cloud is the flat crop's, point for point
    xyz, _ = unproject(depth, cam.intrinsics, true)
    a, b, c = fit_table_plane(xyz, TABLE_Z)
    corners = np.array([[x, y] for x in (-0.6, 0.6) for y in (-0.45, 0.45)])
    np.testing.assert_allclose(corners @ [a, b] + c, TABLE_Z, atol=5e-4)  # within the depth buffer's precision
    clouds = {fit: cam.point_cloud(data, rgb, depth, CloudSpec(n_points=128, table_fit=fit), np.random.default_rng(0),
                                   lambda p: mask(p, data)) for fit in (False, True)}
    np.testing.assert_array_equal(clouds[False], clouds[True])
    assert fit_table_plane(xyz, TABLE_Z + 0.3) is None  # no table at that height: the flat floor is kept
    # a calibration a degree and 3 mm off (a real hand-eye calibration's order): the table, tilted by it, rises into
    # the flat crop; the fitted plane tilts with it and the crop keeps only the box
    wrong = true.copy()
    wrong[:3, :3] = Rotation.from_euler("x", 1.0, degrees=True).as_matrix() @ true[:3, :3]
    wrong[:3, 3] += [0.0, 0.0, 0.003]
    table, rig = model.geom("table").id, robot_geoms(model)
    wider = RobotMask(model, rig, margin=0.02)
    shares = {}
    for fit, m in ((False, mask), (True, mask), (True, wider)):
        cloud = cam.point_cloud(data, rgb, depth, CloudSpec(n_points=128, table_fit=fit), np.random.default_rng(0),
                                lambda p: m(p, data), cam_to_world=wrong)
        geoms = pixel_geoms(cloud, depth, cam, data, segment, pose=wrong)
        shares[fit, m.margin] = (np.mean(geoms == table), np.mean(np.isin(geoms, rig)))
    assert shares[False, 0.01][0] > 0.3 and shares[True, 0.01][0] == 0.0, shares
    # ... and the arms' points, shifted by the error off their kinematic model, pass a 1 cm margin, not a 2 cm one
    assert shares[True, 0.01][1] > 0.1 and shares[True, 0.02] == (0.0, 0.0), shares
