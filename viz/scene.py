"""MuJoCo geoms as static rerun archetypes.

Each body becomes an entity ``world/<body>`` whose Transform3D is its world
pose per step (MuJoCo ``xpos``, ``xquat``); each geom is a static child
``world/<body>/<geom>`` with its pose in the body frame. Conventions:
MuJoCo quaternions are (w, x, y, z), rerun's are (x, y, z, w); a MuJoCo
capsule or cylinder is centred on its frame with half-length ``size[1]``,
a rerun capsule starts at its origin and extends ``length`` along +z.
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternions to rerun's (x, y, z, w)."""
    wxyz = np.asarray(wxyz)
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def body_name(model: mujoco.MjModel, b: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"


def geom_name(model: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"


def geom_archetype(model: mujoco.MjModel, g: int):
    """The rerun archetype drawing geom ``g`` in its own frame, or None."""
    t = model.geom_type[g]
    size = model.geom_size[g]
    color = [np.clip(model.geom_rgba[g], 0, 1)]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if t == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if t == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if t == G.mjGEOM_CAPSULE:
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]],
                             translations=[[0, 0, -size[1]]], colors=color)
    if t == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color,
                              fill_mode="solid")
    if t == G.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else 10.0
        hy = size[1] if size[1] > 0 else 10.0
        return rr.Boxes3D(half_sizes=[[hx, hy, 1e-3]], colors=color, fill_mode="solid")
    return None


def log_scene(model: mujoco.MjModel, root: str, recording: rr.RecordingStream) -> list[int]:
    """Log every drawable geom once, as static data. Returns the body ids logged."""
    bodies = set()
    for g in range(model.ngeom):
        arch = geom_archetype(model, g)
        if arch is None or model.geom_rgba[g, 3] == 0:
            continue
        b = int(model.geom_bodyid[g])
        bodies.add(b)
        path = f"{root}/{body_name(model, b)}/{geom_name(model, g)}"
        recording.log(path, rr.Transform3D(translation=model.geom_pos[g],
                                           quaternion=rr.Quaternion(xyzw=xyzw(model.geom_quat[g]))),
                      static=True)
        recording.log(path, arch, static=True)
    return sorted(bodies)
