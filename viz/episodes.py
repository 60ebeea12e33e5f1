"""Evaluation episodes as rerun data.

Each episode ``e`` recorded at training iteration ``i`` lives under
``episodes/iter<i>/ep<e>``:

========================  ===================================================
entity                    what
========================  ===================================================
``.../ep<e>``             static label: a TextDocument and AnyValues
                          (``iteration``, ``episode``, ``total_cost``,
                          ``length``, and ``score``: the benchmark return,
                          for tasks that mirror a benchmark)
``.../world/<body>``      Transform3D: the body's world pose (``xpos``,
                          ``xquat``) at steps 0..L, **L + 1 frames**: step h
                          is the state the action of step h was taken in,
                          step L the final state
``.../world/<body>/<g>``  static geometry (see `viz.scene`)
``.../action``            Scalars ``[act_dim]`` at steps 0..L-1 (L frames),
                          the action a_h as sampled (before clipping), one
                          series per actuator, named after it
``.../observation``       Scalars ``[obs_dim]``, raw (unnormalized) o_h, L frames,
                          one series per entry, named as the task declares
                          (``Task.observation_names``; o0, o1, ... otherwise)
``.../cost``              Scalars, c_h, L frames
``.../cumulative_cost``   Scalars, sum_{k<=h} c_k, L frames
========================  ===================================================

L is the episode's length: H for an episode that runs to the horizon, fewer
for one that terminated (or diverged). Every entity has a ``step`` timeline
(control step h) and a ``sim_time`` timeline (simulation seconds). Poses are
stored as float32 and only for moving bodies, all with ``send_columns``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr

from mjrl.viz.scene import body_name, log_scene, moving_bodies, xyzw


@dataclass
class Episode:
    """One recorded episode, ready to log.

    Attributes:
        iteration, index: training iteration of the policy and episode number.
        total_cost: undiscounted sum of the costs, sum_h c_h.
        benchmark_return: the benchmark's return of the episode (for tasks that
            mirror one), or None; recorded as the label's ``score``.
        qpos: generalized positions at steps 0..L, ``[L+1, nq]`` float64.
        sim_time: simulation time at steps 0..L, ``[L+1]`` seconds.
        action: ``[L, act_dim]``; observation: ``[L, obs_dim]``; cost: ``[L]``.
    """

    iteration: int
    index: int
    total_cost: float
    benchmark_return: float | None
    qpos: np.ndarray
    sim_time: np.ndarray
    action: np.ndarray
    observation: np.ndarray
    cost: np.ndarray

    @property
    def length(self) -> int:
        return int(self.cost.shape[0])

    @property
    def path(self) -> str:
        return episode_path(self.iteration, self.index)

    @property
    def label(self) -> str:
        text = (f"iteration {self.iteration}, episode {self.index}: total cost "
                f"{self.total_cost:.3f} over {self.length} steps")
        if self.benchmark_return is not None:
            text += f", benchmark score {self.benchmark_return:.3f}"
        return text


def episode_path(iteration: int, index: int) -> str:
    return f"episodes/iter{iteration}/ep{index}"


def benchmark_returns(task, total_costs: np.ndarray, lengths: np.ndarray) -> np.ndarray | None:
    """Benchmark returns ``[N]`` of tasks that mirror a benchmark, else None.

    Uses ``task.benchmark_return(episode_cost [N], episode_length [N])`` (see
    `mjrl.task.Task`; gymnasium mirrors: -cost, dm_control mirrors: length - cost).
    """
    fn = getattr(task, "benchmark_return", None)
    if not callable(fn):
        return None
    returns = fn(np.asarray(total_costs, dtype=np.float64), np.asarray(lengths))
    if returns is None:
        return None
    returns = np.asarray(returns, dtype=np.float64).reshape(-1)
    return returns if returns.size == len(total_costs) else None


def episodes_from_trajectories(task, traj, iteration: int) -> list[Episode]:
    """Split a `mjrl.trajectories.Trajectories` batch ``[H, N, ...]`` into N `Episode`s."""
    mask = traj.mask.numpy() > 0
    cost = (traj.cost * traj.mask).numpy().astype(np.float64)
    act = traj.act.numpy()
    obs = traj.raw_obs.numpy()
    totals = cost.sum(0)
    returns = benchmark_returns(task, totals, mask.sum(0))
    out = []
    for e in range(traj.n):
        L = int(mask[:, e].sum())
        out.append(Episode(
            iteration=int(iteration), index=e, total_cost=float(totals[e]),
            benchmark_return=None if returns is None else float(returns[e]),
            qpos=np.array(traj.qpos[:L + 1, e]), sim_time=np.array(traj.time[:L + 1, e]),
            action=np.array(act[:L, e]), observation=np.array(obs[:L, e]),
            cost=np.array(cost[:L, e]),
        ))
    return out


def body_poses(model: mujoco.MjModel, qpos: np.ndarray, bodies: list[int]):
    """World poses of ``bodies`` along ``qpos [T, nq]``.

    Returns positions ``[T, B, 3]`` and xyzw quaternions ``[T, B, 4]`` (float32),
    exactly MuJoCo's ``xpos``/``xquat`` after forward kinematics.
    """
    data = mujoco.MjData(model)
    T = qpos.shape[0]
    xpos = np.zeros((T, len(bodies), 3), dtype=np.float32)
    xquat = np.zeros((T, len(bodies), 4), dtype=np.float32)
    for t in range(T):  # recording only, never the training hot path
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        xpos[t] = data.xpos[bodies]
        xquat[t] = xyzw(data.xquat[bodies])
    return xpos, xquat


def _times(steps: np.ndarray, sim_time: np.ndarray) -> list[rr.TimeColumn]:
    ns = np.round(np.asarray(sim_time) * 1e9).astype("timedelta64[ns]")
    return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=ns)]


def log_episode(rec: rr.RecordingStream, model: mujoco.MjModel, ep: Episode,
                action_names: list[str] | None = None,
                observation_names: list[str] | None = None) -> None:
    """Log one episode: static label and scene, then every per-step column. The
    action and observation series are named by ``action_names`` and
    ``observation_names`` (`series_names`)."""
    root = ep.path
    rec.log(root, rr.TextDocument(ep.label), static=True)
    values = {"iteration": ep.iteration, "episode": ep.index, "total_cost": ep.total_cost,
              "length": ep.length}
    if ep.benchmark_return is not None:
        values["score"] = ep.benchmark_return
    rec.log(root, rr.AnyValues(**values), static=True)

    xpos, xquat = body_poses(model, ep.qpos, moving_bodies(model))
    drawn = log_scene(rec, model, f"{root}/world", xpos)
    keep = [j for j, b in enumerate(moving_bodies(model)) if b in drawn]
    bodies, xpos, xquat = drawn, xpos[:, keep], xquat[:, keep]
    pose_times = _times(np.arange(ep.length + 1), ep.sim_time)
    for j, b in enumerate(bodies):
        rec.send_columns(f"{root}/world/{body_name(model, b)}", indexes=pose_times,
                         columns=rr.Transform3D.columns(translation=xpos[:, j],
                                                        quaternion=xquat[:, j]))

    times = _times(np.arange(ep.length), ep.sim_time[:ep.length])
    series = {
        "action": (ep.action, series_names(action_names, ep.action.shape[1], "a")),
        "observation": (ep.observation,
                        series_names(observation_names, ep.observation.shape[1], "o")),
        "cost": (ep.cost, [f"episode {ep.index}"]),
        "cumulative_cost": (np.cumsum(ep.cost), [f"episode {ep.index} cumulative"]),
    }
    for name, (values_, labels) in series.items():
        rec.log(f"{root}/{name}", rr.SeriesLines(names=labels), static=True)
        rec.send_columns(f"{root}/{name}", indexes=times,
                         columns=rr.Scalars.columns(scalars=values_))


def series_names(names: list[str] | None, size: int, prefix: str) -> list[str]:
    """``names`` when there is one per entry, else ``<prefix>0, <prefix>1, ...``."""
    if names is not None and len(names) == size:
        return [str(n) for n in names]
    return [f"{prefix}{j}" for j in range(size)]


def task_names(task) -> tuple[list[str] | None, list[str] | None]:
    """(action names, observation names) a task declares (`mjrl.Task.action_names`,
    `mjrl.Task.observation_names`); None for what it does not declare."""
    def call(name):
        fn = getattr(task, name, None)
        return fn() if callable(fn) else None

    return call("action_names"), call("observation_names")


__all__ = ["Episode", "body_poses", "episode_path", "benchmark_returns",
           "episodes_from_trajectories", "log_episode", "moving_bodies", "series_names",
           "task_names"]
