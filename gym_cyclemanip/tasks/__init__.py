"""The cyclic tasks, by CLI name (snake_case). Each module holds one task: layout, expert, detector."""

from gym_cyclemanip.tasks.base import CyclicTask
from gym_cyclemanip.tasks.block_hammering import BlockHammering
from gym_cyclemanip.tasks.bottle_shaking import BottleShaking
from gym_cyclemanip.tasks.carrot_cutting import CarrotCutting
from gym_cyclemanip.tasks.chemical_mixing import ChemicalMixing
from gym_cyclemanip.tasks.dual_knife_chopping import DualKnifeChopping
from gym_cyclemanip.tasks.egg_beating import EggBeating
from gym_cyclemanip.tasks.morse_tapping import MorseTapping
from gym_cyclemanip.tasks.roller_rolling import RollerRolling

TASKS: dict[str, type[CyclicTask]] = {cls.name: cls for cls in (BlockHammering, BottleShaking, MorseTapping,
                                                                 RollerRolling, DualKnifeChopping, CarrotCutting,
                                                                 EggBeating, ChemicalMixing)}
