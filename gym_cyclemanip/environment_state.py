"""The observation's `environment_state`: the pose of the task's key objects, straight from the simulator.

Per body of the task's `state_bodies` (key object first), 16 float64 values:
    position xyz (3)                     world frame, m
    orientation quaternion wxyz (4)      w >= 0 (one hemisphere, so that a small motion is a small change)
    z-axis in the world frame (3)        the body frame's third column: which way the object points
    position - left tcp xyz (3)          where the object is relative to each gripper, the quantity a
    position - right tcp xyz (3)         grasp has to bring to zero
The vector is the concatenation over `state_bodies`, so its size is 16 x len(state_bodies).
These are privileged values (a real robot has no such sensor); datasets store them as
`observation.environment_state` so that low-dimensional policies can learn in simulation.
"""

from __future__ import annotations

import numpy as np

from gym_cyclemanip.tasks import TASKS
from gym_cyclemanip.tasks.base import CyclicTask

PER_BODY = 16
_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "zaxis_x", "zaxis_y", "zaxis_z",
           "minus_left_tcp_x", "minus_left_tcp_y", "minus_left_tcp_z",
           "minus_right_tcp_x", "minus_right_tcp_y", "minus_right_tcp_z")


def task_class(task) -> type[CyclicTask]:
    """A task class from itself, a task object, its name ("bottle_shaking") or its gym id
    ("BottleShaking-v0", with or without the "gym_cyclemanip/" prefix)."""
    if isinstance(task, type) and issubclass(task, CyclicTask):
        return task
    if isinstance(task, CyclicTask):
        return type(task)
    if isinstance(task, str):
        if task in TASKS:
            return TASKS[task]
        short = task.removeprefix("gym_cyclemanip/")
        for cls in TASKS.values():
            if cls.gym_id == short:
                return cls
    raise ValueError(f"unknown task {task!r}; give a task name ({', '.join(sorted(TASKS))}) or its gym id "
                     f"({', '.join(sorted(c.gym_id for c in TASKS.values()))})")


def environment_state_dim(task) -> int:
    """Size of the task's environment_state (16 per state body)."""
    return PER_BODY * len(task_class(task).state_bodies)


def environment_state_names(task) -> list[str]:
    """One name per value, e.g. "bottle_x", "bottle_qw", "bottle_zaxis_x", "bottle_minus_left_tcp_x"."""
    return [f"{body}_{f}" for body in task_class(task).state_bodies for f in _FIELDS]


def environment_state(task: CyclicTask, wc) -> np.ndarray:
    """The environment_state of a bound task in its workcell `wc`, as float64 (see the module docstring)."""
    d, model = wc.data, wc.model
    left, right = wc.tcp("left"), wc.tcp("right")
    out = np.empty(PER_BODY * len(task.state_bodies))
    for k, name in enumerate(task.state_bodies):
        b = model.body(name).id
        pos, quat = d.xpos[b], d.xquat[b]
        v = out[PER_BODY * k: PER_BODY * (k + 1)]
        v[0:3] = pos
        v[3:7] = -quat if quat[0] < 0 else quat
        v[7:10] = d.xmat[b].reshape(3, 3)[:, 2]
        v[10:13] = pos - left
        v[13:16] = pos - right
    return out
