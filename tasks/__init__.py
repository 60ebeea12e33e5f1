"""The built-in task suite, one module per domain with its MJCF beside it.

Registered through the ``mjrl.tasks`` entry point (``builtin =
"tasks:builtin_tasks"``), exactly as a third-party plugin is.
"""

from tasks.cartpole import CartpoleSwingup
from tasks.pendulum import PendulumSwingup


def builtin_tasks():
    """Every built-in Task subclass."""
    return [PendulumSwingup, CartpoleSwingup]
