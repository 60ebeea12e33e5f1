"""The built-in task suite, one module per domain with its MJCF beside it.

Registered through the ``mjrl.tasks`` entry point (``builtin =
"mjrl.tasks:builtin_tasks"``), exactly as a third-party plugin is.
"""

from mjrl.tasks.acrobot import AcrobotSwingup
from mjrl.tasks.cartpole import CartpoleBalance, CartpoleSwingup
from mjrl.tasks.dmc import DMC_MIRRORS
from mjrl.tasks.gym_ant_humanoid import GYM_BODY_MIRRORS
from mjrl.tasks.gym_arms import GYM_ARM_MIRRORS
from mjrl.tasks.gym_locomotion import GYM_MIRRORS
from mjrl.tasks.gym_pendulums import GYM_PENDULUM_MIRRORS
from mjrl.tasks.pendulum import PendulumSwingup
from mjrl.tasks.pointmass import PointMassReach
from mjrl.tasks.reacher import Reacher

SMOOTH_COST_TASKS = [PendulumSwingup, CartpoleBalance, CartpoleSwingup, AcrobotSwingup,
                     PointMassReach, Reacher]


def builtin_tasks():
    """Every built-in Task subclass."""
    return [*SMOOTH_COST_TASKS, *GYM_MIRRORS, *GYM_BODY_MIRRORS, *GYM_PENDULUM_MIRRORS,
            *GYM_ARM_MIRRORS, *DMC_MIRRORS]
