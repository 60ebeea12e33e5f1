"""MuJoCo geoms as static rerun archetypes.

Layout under a scene root ``<root>`` (e.g. ``episodes/iter60/ep0/world``):

* ``<root>/<body>`` carries the body's world pose as a Transform3D. Bodies that
  can move (a joint on their path to the world body) get one pose per step;
  bodies welded to the world get one static pose. The world body itself is
  ``<root>/world`` with the identity pose.
* ``<root>/<body>/<geom>`` carries a static Transform3D (the geom's pose in its
  body frame, ``geom_pos``/``geom_quat``) and a static shape archetype.

Conventions bridged here:

* MuJoCo quaternions are (w, x, y, z), rerun's are (x, y, z, w).
* A MuJoCo capsule or cylinder is centred on its frame, axis +z, ``size =
  (radius, half-length)``. A rerun ``Capsules3D`` starts at its origin and
  runs ``length`` along +z, so it is shifted by ``-half-length``; a rerun
  ``Cylinders3D`` is centred like MuJoCo's.
* Box, ellipsoid and plane sizes are half-sizes in both. A plane is infinite
  for MuJoCo's collisions, whatever its size: it is drawn at its own size (10 m
  for size 0) or, when the episode's bodies go further from its centre, as far
  as they go and a margin beyond (`log_scene`'s ``reach``), so a runner never
  leaves the floor it runs on. Planes get a line grid, its spacing set by the
  plane's own size, so motion over them is visible.
* Colors follow MuJoCo's rule: a geom's ``rgba`` wins when it differs from the
  default (0.5, 0.5, 0.5, 1); otherwise its material's ``rgba`` is used, tinted
  by the mean color of the material's texture (textures are not drawn).
* Only the geoms MuJoCo shows by default are drawn: groups 0-2, alpha > 0.
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
VISIBLE_GROUPS = 3  # mjv default: geom groups 0, 1, 2 are shown
INFINITE_PLANE_HALF_SIZE = 10.0
G = mujoco.mjtGeom


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternions ``[..., 4]`` to rerun's (x, y, z, w)."""
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _name(model: mujoco.MjModel, kind, i: int, prefix: str) -> str:
    name = mujoco.mj_id2name(model, kind, i)
    return rr.escape_entity_path_part(name) if name else f"{prefix}{i}"


def body_name(model: mujoco.MjModel, b: int) -> str:
    """Entity-path-safe name of body ``b`` (``body<b>`` when unnamed)."""
    return _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")


def geom_name(model: mujoco.MjModel, g: int) -> str:
    """Entity-path-safe name of geom ``g`` (``geom<g>`` when unnamed)."""
    return _name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")


def geom_color(model: mujoco.MjModel, g: int) -> np.ndarray:
    """RGBA in [0, 1] of geom ``g`` (float32 ``[4]``), by MuJoCo's precedence rule; a
    material's texture, not drawn, tints it by its mean color (`texture_mean`)."""
    rgba = np.asarray(model.geom_rgba[g], dtype=np.float32)
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], dtype=np.float32).copy()
        rgba[:3] *= texture_mean(model, mat)
    return np.clip(rgba, 0.0, 1.0)


def texture_mean(model: mujoco.MjModel, mat: int) -> np.ndarray:
    """The mean RGB in [0, 1] of material ``mat``'s color texture (ones without one):
    MuJoCo multiplies the material's rgba by the texture, so a checkered floor
    drawn without its texture takes its average color."""
    tex = int(np.atleast_1d(model.mat_texid[mat])[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
    if tex < 0:
        return np.ones(3, dtype=np.float32)
    channels = int(model.tex_nchannel[tex])
    size = int(model.tex_width[tex]) * int(model.tex_height[tex]) * channels
    adr = int(model.tex_adr[tex])
    data = np.asarray(model.tex_data[adr:adr + size]).reshape(-1, channels)
    if channels < 3:
        return np.full(3, float(data[:, 0].mean()) / 255, dtype=np.float32)
    return (data[:, :3].mean(0) / 255).astype(np.float32)


def is_visible(model: mujoco.MjModel, g: int) -> bool:
    return int(model.geom_group[g]) < VISIBLE_GROUPS and geom_color(model, g)[3] > 0


def moving_bodies(model: mujoco.MjModel) -> list[int]:
    """Bodies whose world pose can change: a joint (or mocap) on their chain to the world."""
    moving = np.zeros(model.nbody, dtype=bool)
    for b in range(1, model.nbody):  # parents come before children in MuJoCo
        moving[b] = (model.body_jntnum[b] > 0 or model.body_mocapid[b] >= 0
                     or moving[model.body_parentid[b]])
    return [int(b) for b in np.flatnonzero(moving)]


def _mesh(model: mujoco.MjModel, g: int, color: np.ndarray) -> rr.Mesh3D:
    mid = int(model.geom_dataid[g])
    va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
    verts = model.mesh_vert[va:va + vn]
    faces = model.mesh_face[fa:fa + fn]  # indices local to this mesh
    # Normals are per face corner (mesh_facenormal indexes mesh_normal), so the
    # mesh is un-indexed: three vertices of its own per triangle.
    normals = model.mesh_normal[model.mesh_normaladr[mid] + model.mesh_facenormal[fa:fa + fn]]
    return rr.Mesh3D(
        vertex_positions=verts[faces].reshape(-1, 3).astype(np.float32),
        triangle_indices=np.arange(3 * fn, dtype=np.uint32).reshape(-1, 3),
        vertex_normals=normals.reshape(-1, 3).astype(np.float32),
        albedo_factor=color,
    )


def _grid(hx: float, hy: float, color: np.ndarray, size: float) -> rr.LineStrips3D:
    """Grid lines on a plane of half-sizes (hx, hy), about 1 mm above it, spaced
    for a plane of half-size ``size`` (the model's own)."""
    spacing = max(0.25, float(np.ceil(size / 40.0 * 4) / 4))
    xs = np.arange(-np.floor(hx / spacing), np.floor(hx / spacing) + 1) * spacing
    ys = np.arange(-np.floor(hy / spacing), np.floor(hy / spacing) + 1) * spacing
    z = 1e-3
    strips = [[[x, -hy, z], [x, hy, z]] for x in xs] + [[[-hx, y, z], [hx, y, z]] for y in ys]
    line = np.clip(color[:3] * 0.6, 0, 1)
    return rr.LineStrips3D(strips, colors=[[*line, 1.0]], radii=0.004 * spacing)


PLANE_MARGIN = 5.0  # metres of floor drawn beyond the furthest a body goes


def geom_archetypes(model: mujoco.MjModel, g: int, reach: float = 0.0) -> list:
    """Rerun archetypes drawing geom ``g`` in its own frame ([] if not drawable). A
    plane is drawn at least ``reach`` + `PLANE_MARGIN` from its centre each way."""
    t, s, c = model.geom_type[g], model.geom_size[g], geom_color(model, g)
    colors = [c]
    if t == G.mjGEOM_PLANE:
        hx = float(s[0]) or INFINITE_PLANE_HALF_SIZE
        hy = float(s[1]) or INFINITE_PLANE_HALF_SIZE
        own = max(hx, hy)
        if reach > 0:
            hx, hy = max(hx, reach + PLANE_MARGIN), max(hy, reach + PLANE_MARGIN)
        return [rr.Boxes3D(half_sizes=[[hx, hy, 0.0]], colors=colors, fill_mode="solid"),
                _grid(hx, hy, c, own)]
    if t == G.mjGEOM_BOX:
        return [rr.Boxes3D(half_sizes=[s], colors=colors, fill_mode="solid")]
    if t == G.mjGEOM_SPHERE:
        return [rr.Ellipsoids3D(half_sizes=[[s[0]] * 3], colors=colors, fill_mode="solid")]
    if t == G.mjGEOM_ELLIPSOID:
        return [rr.Ellipsoids3D(half_sizes=[s], colors=colors, fill_mode="solid")]
    if t == G.mjGEOM_CAPSULE:
        return [rr.Capsules3D(lengths=[2 * s[1]], radii=[s[0]], translations=[[0, 0, -s[1]]],
                              colors=colors, fill_mode="solid")]
    if t == G.mjGEOM_CYLINDER:
        return [rr.Cylinders3D(lengths=[2 * s[1]], radii=[s[0]], colors=colors,
                               fill_mode="solid")]
    if t == G.mjGEOM_MESH:
        return [_mesh(model, g, c)]
    return []  # height fields, SDFs: not drawn


def static_body_poses(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """World poses at ``qpos0``: positions ``[nbody, 3]``, wxyz quaternions ``[nbody, 4]``."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data.xpos.copy(), data.xquat.copy()


def plane_reach(model: mujoco.MjModel, g: int, xpos: np.ndarray | None) -> float:
    """How far from plane ``g``'s centre the bodies at ``xpos [T, B, 3]`` go (0: none)."""
    if xpos is None or not np.size(xpos):
        return 0.0
    xpos_g, _ = static_body_poses(model)
    centre = xpos_g[int(model.geom_bodyid[g])] + model.geom_pos[g]
    return float(np.max(np.linalg.norm(np.asarray(xpos, dtype=np.float64) - centre, axis=-1)))


def log_scene(recording: rr.RecordingStream, model: mujoco.MjModel, root: str,
              trajectory: np.ndarray | None = None) -> list[int]:
    """Log every drawable geom once, as static data, under ``root``.

    Bodies that never move get their static world pose here too. Returns the
    ids of the moving bodies that have something drawn: the caller logs their
    poses per step at ``<root>/<body_name>``. ``trajectory`` (``[T, B, 3]``, the
    moving bodies' positions over the episode) makes the planes reach as far as
    they go.
    """
    recording.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    moving = set(moving_bodies(model))
    xpos, xquat = static_body_poses(model)
    posed, drawn = set(), set()
    for g in range(model.ngeom):
        plane = model.geom_type[g] == G.mjGEOM_PLANE
        reach = plane_reach(model, g, trajectory) if plane else 0.0
        archetypes = geom_archetypes(model, g, reach) if is_visible(model, g) else []
        if not archetypes:
            continue
        b = int(model.geom_bodyid[g])
        body = f"{root}/{body_name(model, b)}"
        drawn.add(b)
        if b not in moving and b not in posed:
            recording.log(body, rr.Transform3D(
                translation=xpos[b], quaternion=rr.Quaternion(xyzw=xyzw(xquat[b]))), static=True)
            posed.add(b)
        path = f"{body}/{geom_name(model, g)}"
        recording.log(path, rr.Transform3D(
            translation=model.geom_pos[g],
            quaternion=rr.Quaternion(xyzw=xyzw(model.geom_quat[g]))), static=True)
        for arch in archetypes:
            recording.log(path, arch, static=True)
    return sorted(moving & drawn)
