"""The layout saved into every recording (an embedded rerun blueprint).

Top-level tabs, one per recorded iteration (the latest one active), and a
``training curves`` tab. An iteration's tab holds one tab per episode: the 3D
view of the episode next to time series of its cost (instantaneous and
cumulative), its actions and its observations. The time panel starts on the
``step`` timeline; the training curves are on the ``iteration`` timeline (pick
it in the time panel; rerun plots every view against the selected timeline).
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun.blueprint as rrb

from mjrl.viz.episodes import Episode, body_poses
from mjrl.viz.scene import body_name, geom_name, is_visible, moving_bodies

TRAINING_TAB = "training curves"


def geom_bounds(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (low ``[3]``, high ``[3]``) around the drawn geoms (planes
    excluded) over the configurations ``qpos [T, nq]``, from each geom's bounding sphere."""
    geoms = [g for g in range(model.ngeom)
             if is_visible(model, g) and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    if not geoms:
        return np.full(3, -1.0), np.full(3, 1.0)
    data = mujoco.MjData(model)
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        r = model.geom_rbound[geoms][:, None]
        low = np.minimum(low, (data.geom_xpos[geoms] - r).min(0))
        high = np.maximum(high, (data.geom_xpos[geoms] + r).max(0))
    return low, high


def _tracked_geom(model: mujoco.MjModel, ep: Episode, body: int) -> str:
    """The first drawn geom of ``body``: the viewer tracks an entity by its drawn extent."""
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and is_visible(model, g)]
    path = f"/{ep.path}/world/{body_name(model, body)}"
    return f"{path}/{geom_name(model, geoms[0])}" if geoms else path


def moves_in_xy_plane(model: mujoco.MjModel) -> bool:
    """Whether every joint moves the model parallel to the floor (the reachers, the
    swimmers, the point mass): hinges about z and slides along x-y only, no free
    or ball joint. Such a model lies flat, so a side view shows only its edge."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    types = model.jnt_type
    if model.njnt == 0 or np.any((types == mujoco.mjtJoint.mjJNT_FREE)
                                 | (types == mujoco.mjtJoint.mjJNT_BALL)):
        return False
    z = np.abs(data.xaxis[:, 2])
    hinge, slide = types == mujoco.mjtJoint.mjJNT_HINGE, types == mujoco.mjtJoint.mjJNT_SLIDE
    return bool(np.all(z[hinge] > 0.99) and np.all(z[slide] < 0.01))


def camera(model: mujoco.MjModel, ep: Episode | None = None) -> rrb.EyeControls3D:
    """An eye looking at the model from the -y side (MuJoCo's planar models move in
    x-z), or from above, tilted towards -y, for a model that moves in the x-y
    plane (`moves_in_xy_plane`).

    It frames the space the model's geoms sweep during the episode. When the
    root body travels further than the model's own size (a runner), the eye
    frames the model at rest instead and follows the root body.
    """
    qpos = np.asarray(ep.qpos if ep is not None else model.qpos0[None])
    low0, high0 = geom_bounds(model, qpos[:1])
    size0 = float(np.max(high0 - low0)) / 2
    bodies = moving_bodies(model)
    kw = {}
    low, high = geom_bounds(model, qpos[:: max(1, len(qpos) // 50)])
    if bodies and ep is not None:
        xpos, _ = body_poses(model, qpos, bodies[:1])
        if np.abs(xpos[:, 0, :2] - xpos[0, 0, :2]).max() > size0:
            kw["tracking_entity"] = _tracked_geom(model, ep, bodies[0])
            low, high = low0, high0
    center = (low + high) / 2
    half = max(float(np.max(high - low)) / 2, 0.1)
    direction = [0.0, -0.8, 1.9] if moves_in_xy_plane(model) else [0.5, -2.4, 0.45]
    eye = center + half * np.array(direction)
    return rrb.EyeControls3D(position=eye, look_target=center, eye_up=(0, 0, 1), **kw)


def episode_tab(model: mujoco.MjModel, ep: Episode) -> rrb.Horizontal:
    root = f"/{ep.path}"
    return rrb.Horizontal(
        rrb.Spatial3DView(name=f"episode {ep.index} (iteration {ep.iteration})",
                          origin=f"{root}/world", eye_controls=camera(model, ep),
                          line_grid=rrb.LineGrid3D(visible=False)),  # the floor has its own
        rrb.Vertical(
            rrb.TimeSeriesView(name="cost", origin=f"{root}/cost"),
            rrb.TimeSeriesView(name="cumulative cost", origin=f"{root}/cumulative_cost"),
            rrb.TimeSeriesView(name="action", origin=f"{root}/action"),
            rrb.TimeSeriesView(name="observation", origin=f"{root}/observation"),
        ),
        column_shares=[3, 2],
        name=f"ep {ep.index}: cost {ep.total_cost:.1f}",
    )


def training_tab(curves: dict[str, str]) -> rrb.Grid:
    """Time series of the training curves (``curves``: metrics key -> entity path)."""
    entities = set(curves.values())
    views = []
    if any(e.startswith("training/episode_cost/") for e in entities):
        views.append(rrb.TimeSeriesView(name="episode cost (mean, min, max)",
                                        origin="/training/episode_cost"))
    if any(e.startswith("training/score/") for e in entities):
        views.append(rrb.TimeSeriesView(name="benchmark score", origin="/training/score"))
    for entity, title in [("training/grad_norm", "gradient norm"),
                          ("training/log_std", "policy log-std"),
                          ("training/explained_variance", "baseline explained variance"),
                          ("training/env_steps", "env steps"),
                          ("training/wall_seconds", "wall-clock seconds")]:
        if entity in entities:
            views.append(rrb.TimeSeriesView(name=title, origin=f"/{entity}"))
    return rrb.Grid(*views, grid_columns=3 if len(views) > 4 else 2, name=TRAINING_TAB)


def build_blueprint(model: mujoco.MjModel, episodes: list[Episode],
                    curves: dict[str, str]) -> rrb.Blueprint:
    """The whole layout for ``episodes`` (any iterations) and the logged ``curves``."""
    tabs = []
    for it in sorted({ep.iteration for ep in episodes}):
        eps = sorted((ep for ep in episodes if ep.iteration == it), key=lambda e: e.index)
        tabs.append(rrb.Tabs(*[episode_tab(model, ep) for ep in eps], name=f"iteration {it}"))
    active = len(tabs) - 1 if tabs else 0
    if curves:
        tabs.append(training_tab(curves))
    timeline = "step" if episodes else "iteration"
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=active),
        rrb.TimePanel(timeline=timeline, play_state="paused", state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )
