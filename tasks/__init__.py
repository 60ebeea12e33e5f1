"""The built-in task suite, one module per domain with its MJCF beside it.

Registered through the ``mjrl.tasks`` entry point (``builtin =
"tasks:builtin_tasks"``), exactly as a third-party plugin is.
"""

from tasks.cartpole import CartpoleSwingup
from tasks.dmc import DMC_MIRRORS
from tasks.gym_locomotion import GYM_MIRRORS
from tasks.pendulum import PendulumSwingup


def builtin_tasks():
    """Every built-in Task subclass."""
    return [PendulumSwingup, CartpoleSwingup, *GYM_MIRRORS, *DMC_MIRRORS]
