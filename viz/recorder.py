"""Write evaluation episodes to a rerun ``.rrd`` file.

Per episode ``e``: ``episodes/<e>/world/<body>`` body poses, and
``episodes/<e>/cost``, ``episodes/<e>/cumulative_cost`` and
``episodes/<e>/action/<i>`` scalar series, on a ``step`` timeline and a
``sim_time`` timeline. Everything per step is sent in columns
(``rr.send_columns``), not one call per value.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr

from viz.scene import body_name, log_scene, xyzw


def body_poses(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``[T, nbody, 3]`` and wxyz quaternions ``[T, nbody, 4]``.

    ``qpos`` is ``[T, nq]``.
    """
    data = mujoco.MjData(model)
    T = qpos.shape[0]
    xpos = np.zeros((T, model.nbody, 3))
    xquat = np.zeros((T, model.nbody, 4))
    for t in range(T):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        xpos[t], xquat[t] = data.xpos, data.xquat
    return xpos, xquat


def record_trajectories(path: str | Path, task, traj, iteration: int = 0,
                        application_id: str = "mjrl") -> Path:
    """Record every episode of ``traj`` (a `Trajectories`) into ``path``."""
    path = Path(path)
    rec = rr.RecordingStream(application_id)
    rec.save(str(path))
    model = task.model
    H = traj.horizon
    costs = (traj.cost * traj.mask).numpy()
    acts = traj.act.numpy()
    for e in range(traj.n):
        root = f"episodes/{e}"
        total = float(costs[:, e].sum())
        rec.log(root, rr.TextDocument(
            f"task {task.name}, iteration {iteration}, episode {e}, total cost {total:.3f}"),
            static=True)
        bodies = log_scene(model, f"{root}/world", rec)
        xpos, xquat = body_poses(model, traj.qpos[:, e])
        steps = np.arange(H + 1)
        times = rr.TimeColumn("step", sequence=steps)
        sim_time = rr.TimeColumn("sim_time", duration=traj.time[:, e])
        for b in bodies:
            rec.send_columns(
                f"{root}/world/{body_name(model, b)}", indexes=[times, sim_time],
                columns=rr.Transform3D.columns(translation=xpos[:, b],
                                               quaternion=xyzw(xquat[:, b])),
            )
        step_idx = [rr.TimeColumn("step", sequence=steps[:H]),
                    rr.TimeColumn("sim_time", duration=traj.time[:H, e])]
        rec.send_columns(f"{root}/cost", indexes=step_idx,
                         columns=rr.Scalars.columns(scalars=costs[:, e]))
        rec.send_columns(f"{root}/cumulative_cost", indexes=step_idx,
                         columns=rr.Scalars.columns(scalars=np.cumsum(costs[:, e])))
        for i in range(acts.shape[-1]):
            rec.send_columns(f"{root}/action/{i}", indexes=step_idx,
                             columns=rr.Scalars.columns(scalars=acts[:, e, i]))
    rec.flush()
    rec.disconnect()
    return path
