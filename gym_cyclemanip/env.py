"""The gymnasium environment shared by all cyclic tasks.

Observations (selected by `obs_type`, like gym-aloha):
    "state":        agent_pos (14), ee_pose (16) and environment_state (16 per key object of the task:
                    pose, z-axis and offsets from both tcps; see gym_cyclemanip/environment_state.py)
    "pixels":       + pixels: {"head": H x W x 3 uint8}
    "point_cloud":  + point_cloud: (n_points, 6) float32, world-frame xyz (m) and rgb in [0, 1], from the head
                    camera's depth by the shared function (point_cloud.py): cropped above the table, the
                    arms' own points removed by their kinematics (cloud_remove_robot), a 5 mm voxel grid
                    (cloud_voxel) and farthest-point sampling (cloud_sampling="fps", or "uniform");
                    depth_noise=True makes the depth a real camera's (depth_noise.py): range-dependent noise,
                    missing pixels at edges, a calibration error of a few mm and a degree per episode;
                    cloud_table_fit (on) crops above the table plane fitted to each frame (point_cloud.py),
                    which a calibration error tilts; on exact frames the clouds are those of the flat crop;
                    cloud_robot_margin (m, 0.01): points this near the arms' model are the arms' own
    "all":          pixels and point_cloud
Every obs_type has agent_pos, ee_pose and environment_state; environment_state_dim(task) gives its size.
Action: 14-D absolute joint targets [left joint1..6, left gripper, right joint1..6, right gripper],
gripper = finger travel in metres (0 closed .. 0.04 open).

`reset(seed=s, options={"target_cycles": N})` commands N cycles (default: drawn from the seed in
1..max_cycles). `step` info has target_cycles, cycles_done (live, from the physical detector),
is_success, and at the end of an episode its `cycle_report`. The episode terminates when the task's end
condition holds; success = end condition AND counted cycles == N AND the object was never dropped.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gym_cyclemanip.camera import RGBDCamera
from gym_cyclemanip.counting import CycleReport
from gym_cyclemanip.depth_noise import DepthNoise
from gym_cyclemanip.environment_state import environment_state, environment_state_dim
from gym_cyclemanip.instructions import make_instruction
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.point_cloud import CloudSpec, RobotMask
from gym_cyclemanip.scene import CONTROL_HZ, HEAD_CAMERA, build_scene, robot_geoms
from gym_cyclemanip.tasks import TASKS
from gym_cyclemanip.workcell import EE_NAMES, JOINT_NAMES, Workcell, home_joint_vector

OBS_TYPES = ("state", "pixels", "point_cloud", "all")


class CycleManipEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(self, task: str, obs_type: str = "state", render_mode: str | None = "rgb_array",
                 image_size: int | tuple[int, int] = 224, n_points: int = 1024, min_cycles: int = 1,
                 max_cycles: int = 8, cloud_sampling: str = "fps", cloud_voxel: float | None = 0.005,
                 cloud_remove_robot: bool = True, depth_noise: bool = False, cloud_table_fit: bool = True,
                 cloud_robot_margin: float = 0.01):
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
        if obs_type not in OBS_TYPES:
            raise ValueError(f"unknown obs_type {obs_type!r}; choose one of {OBS_TYPES}")
        if not 1 <= min_cycles <= max_cycles:
            raise ValueError(f"need 1 <= min_cycles <= max_cycles, got {min_cycles}..{max_cycles}")
        self.task_cls = TASKS[task]
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.width, self.height = (image_size, image_size) if isinstance(image_size, int) else image_size
        self.n_points = n_points
        self.cloud_spec = CloudSpec(n_points=n_points, voxel=cloud_voxel, sampling=cloud_sampling,
                                    table_fit=cloud_table_fit)
        self.cloud_remove_robot = cloud_remove_robot
        self.cloud_robot_margin = cloud_robot_margin
        self._robot_mask: RobotMask | None = None
        self.depth_noise = DepthNoise() if depth_noise else None
        self._calibration: np.ndarray | None = None
        self.min_cycles, self.max_cycles = min_cycles, max_cycles
        self.joint_names, self.ee_names = JOINT_NAMES, EE_NAMES

        low = np.array([-2.687, 0, -3.05, -1.85, -1.3, -1.75, 0.0] * 2, dtype=np.float32)
        high = np.array([2.687, 3.4, 0, 1.85, 1.3, 1.75, GRIPPER_MAX] * 2, dtype=np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        obs = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (14,), np.float64),
            "ee_pose": spaces.Box(-np.inf, np.inf, (16,), np.float64),
            "environment_state": spaces.Box(-np.inf, np.inf, (environment_state_dim(self.task_cls),), np.float64),
        }
        if obs_type in ("pixels", "all"):
            obs["pixels"] = spaces.Dict(
                {"head": spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)})
        if obs_type in ("point_cloud", "all"):
            obs["point_cloud"] = spaces.Box(-np.inf, np.inf, (n_points, 6), np.float32)
        self.observation_space = spaces.Dict(obs)

        self.wc: Workcell | None = None
        self.cyclic_task = None  # the episode's task object (layout, detector, expert)
        self.task = task  # LeRobot reads `task` and `task_description` through env.call
        self._camera: RGBDCamera | None = None
        self.target_cycles = 0
        self.task_description = ""

    # ---- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        n = options.get("target_cycles")
        if n is None:
            n = int(rng.integers(self.min_cycles, self.max_cycles + 1))
        elif isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"target_cycles must be an integer >= 1, got {n!r}")
        limit = getattr(self.task_cls, "max_cycles", None)
        if limit is not None and n > limit:
            raise ValueError(f"{self.task_cls.name} allows at most {limit} cycles ({self.task_cls.max_cycles_reason}); "
                             f"got target_cycles={n}")
        fixed = getattr(self.task_cls, "fixed_cycles", None)
        if fixed is not None:
            # The task defines its own count (MorseTapping: SOS is nine taps). A requested count is
            # validated above, then ignored, so that `generate --task all` can pass one range to all.
            n = fixed
        self.target_cycles = int(n)
        self.cyclic_task = self.task_cls(rng)
        model = build_scene(self.cyclic_task.add_objects, self.width, self.height)
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        self.wc = Workcell(model)
        self._robot_mask = (RobotMask(model, robot_geoms(model), margin=self.cloud_robot_margin)
                            if self.cloud_remove_robot else None)
        self.wc.set_joint_vector(home_joint_vector())
        self.cyclic_task.bind(self.wc)
        self._pc_rng = np.random.default_rng(rng.integers(2**63))
        if self.depth_noise is not None:  # drawn only then, so that a noise-free episode's seed means what it did
            self._noise_rng = np.random.default_rng(rng.integers(2**63))
            self._calibration = None  # the episode's calibration error, drawn at its first frame
        self.task_description = make_instruction(self.cyclic_task.templates, self.target_cycles, rng,
                                                 self.cyclic_task.side)
        self._done = False
        return self._observation(), self._info()

    def step(self, action):
        if self.wc is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (14,):
            raise ValueError(f"action must have 14 values [L6, Lgrip, R6, Rgrip], got shape {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action}")
        self.wc.step(action, self.cyclic_task.substep_hook())
        self.cyclic_task.on_control_step()
        terminated = bool(self.cyclic_task.end_condition_met)
        info = self._info()
        if terminated:
            info["cycle_report"] = self.cycle_report().to_dict()
        return self._observation(), 0.0, terminated, False, info

    def render(self):
        return self._cam().render_rgb(self.wc.data)

    def close(self):
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    # ---- helpers -----------------------------------------------------------------------------
    def cycle_report(self) -> CycleReport:
        """The evaluator's report for the episode so far (final once the episode ended)."""
        return self.cyclic_task.report(self.target_cycles)

    def expert(self):
        """The scripted expert for the current episode (raises ExpertPlanningError if unplannable)."""
        return self.cyclic_task.plan_expert(self.target_cycles)

    def object_pose(self) -> np.ndarray:
        return self.cyclic_task.object_pose()

    def _cam(self) -> RGBDCamera:
        if self._camera is None:
            self._camera = RGBDCamera(self.wc.model, HEAD_CAMERA, self.width, self.height)
        return self._camera

    def _observation(self) -> dict:
        obs = {"agent_pos": self.wc.joint_vector(), "ee_pose": self.wc.ee_pose(),
               "environment_state": environment_state(self.cyclic_task, self.wc)}
        if self.obs_type == "state":
            return obs
        rgb, depth = self._cam().render(self.wc.data)
        if self.obs_type in ("pixels", "all"):
            obs["pixels"] = {"head": rgb}
        if self.obs_type in ("point_cloud", "all"):
            data = self.wc.data
            exclude = (lambda xyz: self._robot_mask(xyz, data)) if self._robot_mask is not None else None
            pose = None
            if self.depth_noise is not None:
                if self._calibration is None:
                    self._calibration = self.depth_noise.calibration(self._cam().cam_to_world(data), self._noise_rng)
                depth, pose = self.depth_noise.frame(depth, self._noise_rng), self._calibration
            obs["point_cloud"] = self._cam().point_cloud(data, rgb, depth, self.cloud_spec, self._pc_rng, exclude,
                                                         cam_to_world=pose)
        return obs

    def _info(self) -> dict:
        done = self.cyclic_task.cycles_done
        return {
            "target_cycles": self.target_cycles,
            "cycles_done": done,
            "is_success": bool(self.cyclic_task.end_condition_met and done == self.target_cycles
                               and not self.cyclic_task.dropped
                               # a task's own further requirement (MorseTapping: the SOS pattern)
                               and getattr(self.cyclic_task, "extra_success", lambda: True)()),
            "task": self.task_description,
        }
