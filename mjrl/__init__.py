"""mjrl: policy gradients on MuJoCo tasks: REINFORCE with a baseline, GAE, the natural gradient.

`mjrl.config.describe_algorithm` names the one a config runs.
"""

from mjrl.config import TrainConfig, load_toml
from mjrl.errors import MjrlError
from mjrl.registry import make, names, register
from mjrl.task import State, Task
from mjrl.task_options import TaskOptions, with_options
from mjrl.train import TrainResult, train

__all__ = [
    "MjrlError", "State", "Task", "TrainConfig", "TrainResult", "load_toml", "make",
    "names", "register", "train", "TaskOptions", "with_options",
]
__version__ = "0.1.0"

# Task names gym:<id> and dmc:<domain>-<task> make adapters (registered on import).
from mjrl import adapters as _adapters  # noqa: E402, F401

# Every task is also a gymnasium environment, "mjrl/<task>-v0" (built when made).
from mjrl import envs as _envs  # noqa: E402
from mjrl import registry as _registry  # noqa: E402

_registry.on_register(_envs.register_gym_env)  # tasks registered later, too
_registry.on_discovered(_envs.register_gym_envs)  # now, or once the plugins are imported
