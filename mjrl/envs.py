"""Tasks as gymnasium and dm_env environments (one episode at a time).

* `GymEnv`: a ``gymnasium.Env``. After ``import mjrl`` every registered task
  is also ``gymnasium.make("mjrl/<task>-v0")``. reward = -cost; an episode
  ends ``terminated`` when ``task.terminal`` says so (or the physics
  diverged) and ``truncated`` after the horizon H.
* `DmEnv`: a ``dm_env.Environment`` with the same reward; discount 0 on
  termination, 1 otherwise (the horizon truncates).

Each steps one episode on the batch engine (`mjrl.engines.BatchEngine`), which
carries the constraint solver's warm start from step to step as a single
``MjData`` stepped by ``mj_step`` does: from the same reset state and actions a
mirror then replays gymnasium's (and dm_control's) episode exactly, however
long. An adapter task (``gym:``, ``dmc:``) steps its own simulator. For a
mirrored benchmark, ``info["benchmark_reward"]`` (gymnasium) is the published
per-step reward (equal to -cost for gymnasium mirrors, 1 - cost for
dm_control ones). The other direction, outside environments as tasks
(``gym:<id>``, ``dmc:<domain>-<task>``), is `mjrl.adapters`.
"""

from __future__ import annotations

import dm_env
import gymnasium
import numpy as np
from dm_env import specs
from gymnasium import spaces

from mjrl import registry
from mjrl.sim import BatchSim
from mjrl.task import Task

GYM_NAMESPACE = "mjrl"


def gym_id(task_name: str) -> str:
    """The gymnasium id of a registered task: ``mjrl/<task>-v0``."""
    return f"{GYM_NAMESPACE}/{task_name}-v0"


def register_gym_envs() -> list[str]:
    """Register every known task with gymnasium (idempotent); returns the ids.

    Called on ``import mjrl``. Call it again after registering tasks later
    (``mjrl.register``) to make them available to ``gymnasium.make`` too. The
    task itself is built only when the environment is made.
    """
    return [register_gym_env(entry.cls) for entry in registry.entries()]


def register_gym_env(cls) -> str:
    """Register one Task subclass with gymnasium as ``mjrl/<name>-v0`` (idempotent)."""
    env_id = gym_id(cls.name)
    if env_id not in gymnasium.registry:
        gymnasium.register(env_id, entry_point="mjrl.envs:GymEnv", kwargs={"task": cls.name},
                           max_episode_steps=cls.horizon)
    return env_id


def _as_task(task: str | Task) -> Task:
    return registry.make(task) if isinstance(task, str) else task


def _single_episode_sim(task: Task):
    """A one-episode simulator on the exact engine (the warm start carried), or the
    adapter task's own simulator."""
    own = getattr(task, "make_sim", None)
    if own is not None:
        return own(1, nthread=1)
    return BatchSim(task, 1, nthread=1, engine="batch")


class _Episode:
    """One episode of a task on a single-episode simulator (N = 1)."""

    def __init__(self, task: Task):
        self.task = task
        self.sim = None
        self.state = None
        self.h = 0

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        if self.sim is None:
            self.sim = _single_episode_sim(self.task)
        self.state = self.sim.reset(rng)
        self.h = 0
        return self.observation()

    def observation(self) -> np.ndarray:
        return np.array(self.task.observe(self.state)[0], dtype=np.float64)

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Returns ``(obs, cost, terminated, truncated, info)``."""
        task = self.task
        a = np.asarray(action, dtype=np.float64)
        if a.size != task.act_dim:
            raise ValueError(f"task {task.name!r} takes actions of size {task.act_dim}, "
                             f"got shape {a.shape}")
        a = a.reshape(1, task.act_dim)
        next_state = self.sim.step(a)
        cost = float(np.asarray(task.transition_cost(self.state, a, next_state))[0])
        done = task.terminal(next_state)
        diverged = bool(self.sim.diverged[0])
        terminated = diverged or (done is not None and bool(np.asarray(done)[0]))
        self.state = next_state
        self.h += 1
        info = {"cost": cost, "diverged": diverged}
        reward = task.benchmark_return(np.array([cost]), np.array([1]))  # of one step
        if reward is not None:
            info["benchmark_reward"] = float(reward[0])
        return self.observation(), cost, terminated, self.h >= task.horizon, info

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None


class GymEnv(gymnasium.Env):
    """A task as a gymnasium environment (one episode at a time).

    Args:
        task: a registered task name or a `Task` instance.

    observation_space: Box(-inf, inf, (obs_dim,), float64); action_space: the
    actuator ctrlrange as a float32 Box (actions outside it are clamped by
    MuJoCo, and the cost sees them unclipped, as in the task).
    reward = -cost(x_h, a_h, x_{h+1}).
    """

    metadata = {"render_modes": []}

    def __init__(self, task: str | Task, render_mode: str | None = None):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported; record episodes "
                             "to rerun with `mjrl train` / mjrl.viz.recorder instead")
        self.task = _as_task(task)
        self._episode = _Episode(self.task)
        low, high = self.task.action_bounds
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                       dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._episode.reset(self.np_random), {}

    def step(self, action):
        if self._episode.state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        obs, cost, terminated, truncated, info = self._episode.step(action)
        return obs, -cost, terminated, truncated, info

    def close(self):
        self._episode.close()


class DmEnv(dm_env.Environment):
    """A task as a ``dm_env.Environment`` (one episode at a time).

    Args:
        task: a registered task name or a `Task` instance.
        seed: seed of the initial states (None: fresh entropy).

    reward = -cost; discount = 0 on termination, else 1; the episode is LAST
    after the horizon H. ``step`` on a fresh env or after LAST starts a new
    episode and ignores the action, as the dm_env contract asks.
    """

    def __init__(self, task: str | Task, seed: int | None = None):
        self.task = _as_task(task)
        self._episode = _Episode(self.task)
        self._rng = np.random.default_rng(seed)
        self._reset_next = True

    def reset(self) -> dm_env.TimeStep:
        self._reset_next = False
        return dm_env.restart(self._episode.reset(self._rng))

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        obs, cost, terminated, truncated, _ = self._episode.step(action)
        if terminated:
            self._reset_next = True
            return dm_env.termination(-cost, obs)
        if truncated:
            self._reset_next = True
            return dm_env.truncation(-cost, obs)
        return dm_env.transition(-cost, obs)

    def observation_spec(self) -> specs.Array:
        return specs.Array((self.task.obs_dim,), np.float64, name="observation")

    def action_spec(self) -> specs.Array:
        low, high = self.task.action_bounds
        if np.isfinite(low).all() and np.isfinite(high).all():
            return specs.BoundedArray((self.task.act_dim,), np.float64, low, high, name="action")
        return specs.Array((self.task.act_dim,), np.float64, name="action")

    def close(self) -> None:
        self._episode.close()
