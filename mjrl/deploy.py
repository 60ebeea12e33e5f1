"""A trained policy for use outside training: `load_policy`.

`load_policy(run_dir_or_checkpoint)` rebuilds only what acts, the policy and
the observation normalizer saved in a checkpoint; not the baseline, the
optimizer or a simulator. The `TrainedPolicy` it returns acts on raw
observations as the task (or the gymnasium env it mirrors) gives them::

    policy = mjrl.load_policy("runs/half-cheetah-20260101-120000")
    obs, _ = env.reset(seed=0)
    policy.reset()                      # a new episode: memory and step index cleared
    action = policy.act(obs)            # the mean action mu(o), deterministic

The normalizer is applied inside, with the statistics training ended with, and
the policy computes its action as training's sampler does: given the same batch
of observations, the same actions bit for bit (one observation alone may round
differently from its row inside a larger batch, by float32 rounding: a matrix
product rounds by its shape). A policy with memory
(GRU, LSTM, correlated noise) or a time-varying one (time-varying MLP,
open-loop) counts the steps of the episode itself: call `TrainedPolicy.reset`
at each episode start. Actions are returned as the policy gives them,
unclipped (the simulator clamps them to the actuators' ``ctrlrange``, as in
training). Export to ONNX and TorchScript files is `mjrl.export`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.errors import CheckpointError
from mjrl.learner import config_of, policy_of
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianPolicy


class TrainedPolicy:
    """A trained policy acting on raw observations (normalizer included).

    Attributes:
        policy: the `mjrl.policies.GaussianPolicy` (acting on normalized inputs).
        normalizer: the `mjrl.normalizer.ObsNormalizer` it was trained with.
        config: the run's `TrainConfig`.
        task: the task's name; iteration: the training iteration of the weights.
        obs_dim, act_dim: the sizes of an observation and an action.
    """

    def __init__(self, policy: GaussianPolicy, normalizer: ObsNormalizer, config: TrainConfig,
                 task: str, iteration: int):
        self.policy, self.normalizer, self.config = policy.eval(), normalizer, config
        self.task, self.iteration = task, int(iteration)
        self.obs_dim, self.act_dim = int(policy.obs_dim), int(policy.act_dim)
        self.reset()

    @property
    def sequential(self) -> bool:
        """Whether the action depends on the episode so far (memory or the step index),
        so that `reset` must be called at each episode start."""
        return bool(getattr(self.policy, "sequential", False))

    def reset(self) -> None:
        """Start a new episode: the step index h to 0 and the memory to its initial value."""
        self.step_index = 0
        self._memory = None
        self._rows: int | None = None

    @torch.no_grad()
    def act(self, obs, deterministic: bool = True,
            generator: torch.Generator | None = None) -> np.ndarray:
        """The action for one raw observation ``[obs_dim]`` or a batch ``[N, obs_dim]``
        (N episodes stepped together), as float64 ``[act_dim]`` or ``[N, act_dim]``.

        ``deterministic``: the mean action mu (default), else a sample
        a = mu + sigma eps with eps drawn from ``generator`` (torch's default
        generator when None). Each call is one control step of the episode.
        """
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        rows = x.reshape(1, -1) if single else x
        if rows.ndim != 2 or rows.shape[1] != self.obs_dim:
            raise ValueError(f"policy of task {self.task!r} takes observations of size "
                             f"{self.obs_dim} (or a batch [N, {self.obs_dim}]), got shape "
                             f"{x.shape}")
        if self._rows is None:
            self._rows = len(rows)
        elif len(rows) != self._rows and self.sequential:
            raise ValueError(f"this episode started with a batch of {self._rows} "
                             f"observation(s), got {len(rows)}: call reset() first")
        o = self.normalizer(rows)
        if self.sequential:
            if self.step_index == 0:
                self._memory = self.policy.initial_memory(len(rows))
            a, self._memory = self.policy.step(o, self.step_index, self._memory,
                                               generator=generator,
                                               deterministic=deterministic)
        else:
            a = self.policy.act(o, generator=generator, deterministic=deterministic)
        self.step_index += 1
        out = a.double().numpy()
        return out[0] if single else out

    __call__ = act


def load_policy(path: str | Path) -> TrainedPolicy:
    """The trained policy of a run directory or a ``checkpoint.pt`` file.

    Raises `CheckpointError` for a missing, damaged or incompatible checkpoint.
    """
    payload = checkpoint.load(path)
    origin = str(checkpoint.path_of(path))
    config = config_of(payload, origin=origin)
    try:
        obs_dim, act_dim = int(payload["obs_dim"]), int(payload["act_dim"])
        policy = policy_of(config, obs_dim, act_dim, _horizon(config, payload))
        policy.load_state_dict(payload["policy"])
        normalizer = ObsNormalizer(obs_dim, enabled=config.normalize_obs)
        normalizer.load_state_dict(payload["normalizer"])
        task, iteration = str(payload["task"]), int(payload["iteration"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        what = f"missing {exc}" if isinstance(exc, KeyError) else " ".join(str(exc).split())
        raise CheckpointError(
            f"{origin}: the policy does not fit the checkpoint's config ({what[:200]}); it is "
            "damaged or from an incompatible mjrl: retrain, or use an intact copy") from None
    return TrainedPolicy(policy, normalizer, config, task, iteration)


def _horizon(config: TrainConfig, payload: dict) -> int:
    """The horizon H a time-indexed policy was built with: the run's, else the open-loop
    table's rows, else the task's own (the task is made only then)."""
    if config.horizon:
        return config.horizon
    if config.policy == "open-loop":
        return int(payload["policy"]["mean_table"].shape[0])
    if config.policy != "time-varying":
        return 1  # the other policies do not depend on it
    from mjrl import registry

    return registry.make(config.task, task_file=config.task_file or None,
                         options=config.task_options).horizon


__all__ = ["TrainedPolicy", "load_policy"]
