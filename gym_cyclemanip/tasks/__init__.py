"""The cyclic tasks, by CLI name (snake_case). Each module holds one task: layout, expert, detector."""

from gym_cyclemanip.tasks.base import CyclicTask
from gym_cyclemanip.tasks.block_hammering import BlockHammering
from gym_cyclemanip.tasks.bottle_shaking import BottleShaking

TASKS: dict[str, type[CyclicTask]] = {cls.name: cls for cls in (BlockHammering, BottleShaking)}
