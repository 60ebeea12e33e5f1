"""mjrl: policy gradients on MuJoCo tasks: REINFORCE with a baseline, GAE, the natural gradient.

`mjrl.config.describe_algorithm` names the one a config runs.
"""

from mjrl.errors import MjrlError, interrupted_while_importing

try:  # torch, MuJoCo and the rest take a moment; Ctrl-C meanwhile ends the mjrl command
    # adapters: task names gym:<id> and dmc:<domain>-<task> (registered on import)
    from mjrl import adapters as _adapters  # noqa: F401
    from mjrl import envs as _envs
    from mjrl import registry as _registry
    from mjrl.config import TrainConfig, load_toml
    from mjrl.deploy import TrainedPolicy, load_policy
    from mjrl.registry import make, names, register
    from mjrl.task import State, Task
    from mjrl.task_options import TaskOptions, with_options
    from mjrl.train import TrainResult, train
except KeyboardInterrupt:
    interrupted_while_importing()
    raise

__all__ = [
    "MjrlError", "State", "Task", "TrainConfig", "TrainResult", "TrainedPolicy", "load_policy",
    "load_toml", "make", "names", "register", "train", "TaskOptions", "with_options",
]
__version__ = "0.1.0"

# Every task is also a gymnasium environment, "mjrl/<task>-v0" (built when made).
_registry.on_register(_envs.register_gym_env)  # tasks registered later, too
_registry.on_discovered(_envs.register_gym_envs)  # now, or once the plugins are imported
