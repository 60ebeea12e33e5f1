"""Rerun recordings: geometry, episodes, training curves, blueprint, replay, screenshots.

Every test reads the written ``.rrd`` back with ``rerun.chunk.RrdReader`` (via
`mjrl.viz.readback`) and checks it with ``rerun rrd verify``.
"""

import inspect
import json
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun as rr

from mjrl import registry
from mjrl.config import TrainConfig
from mjrl.learner import build, evaluate
from mjrl.viz import readback
from mjrl.viz.curves import CURVES
from mjrl.viz.recorder import Recording
from mjrl.viz.scene import log_scene
from mjrl.viz.screenshot import vulkan_icds

ALL_GEOMS = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  0.3 0 0  0 0.3 0  0 0 0.3"/>
    <material name="red" rgba="0.9 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom name="hidden" type="box" size="1 1 1" group="3"/>
    <body name="box" pos="0 0 1"><freejoint/>
      <geom name="box" type="box" size="0.1 0.2 0.3" rgba="0.2 0.4 0.9 1"/></body>
    <body name="ball" pos="0.6 0 1"><freejoint/>
      <geom name="ball" type="sphere" size="0.15" material="red"/></body>
    <body name="pill" pos="-0.6 0 1"><freejoint/>
      <geom name="pill" type="capsule" size="0.08 0.25" euler="90 0 0" rgba="0.1 0.8 0.2 1"/>
    </body>
    <body name="can" pos="0 0.6 1"><freejoint/>
      <geom name="can" type="cylinder" size="0.12 0.2" rgba="0.9 0.7 0.1 1"/></body>
    <body name="egg" pos="0 -0.6 1"><freejoint/>
      <geom name="egg" type="ellipsoid" size="0.1 0.15 0.25" rgba="0.7 0.2 0.8 1"/></body>
    <body name="tet" pos="0.6 0.6 1"><freejoint/>
      <geom name="tet" type="mesh" mesh="tet" rgba="0.2 0.9 0.9 1"/></body>
    <body name="fixed" pos="1 1 0.5">
      <geom name="fixed" type="box" size="0.05 0.05 0.05" rgba="1 1 1 1"/></body>
  </worldbody>
</mujoco>
"""


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """Run ``mjrl ARGS`` in-process in a temp dir (the same code as the command, without
    a fresh interpreter importing torch each time): returns (status, stdout, stderr)."""
    from mjrl.cli import main

    monkeypatch.chdir(tmp_path)

    def run(*args):
        capsys.readouterr()
        status = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return status, out, err

    return run


def rgba_u32(rgba) -> int:
    r, g, b, a = (int(round(float(c) * 255)) for c in rgba)
    return (r << 24) | (g << 16) | (b << 8) | a


def test_every_geom_type_becomes_static_rerun_geometry(tmp_path):
    m = mujoco.MjModel.from_xml_string(ALL_GEOMS)
    path = tmp_path / "scene.rrd"
    rec = rr.RecordingStream("mjrl-test", recording_id="scene")
    rec.save(str(path))
    moving = log_scene(rec, m, "world")
    rec.disconnect()
    assert readback.verify(path).returncode == 0
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in moving]
    assert names == ["box", "ball", "pill", "can", "egg", "tet"]  # "fixed" never moves

    def static(entity, component):
        rows = readback.read_component(path, f"/world/{entity}", component)
        assert list(rows) == [None], f"{entity} {component} is not logged once, static"
        return rows[None]

    assert np.allclose(static("world/floor", "Boxes3D:half_sizes"), [2, 3, 0])
    assert static("world/floor", "LineStrips3D:strips").size > 0
    assert "/world/world/hidden" not in readback.entity_paths(path)  # group 3: not shown
    assert np.allclose(static("box/box", "Boxes3D:half_sizes"), [0.1, 0.2, 0.3])
    assert np.allclose(static("ball/ball", "Ellipsoids3D:half_sizes"), [0.15] * 3)
    assert np.allclose(static("egg/egg", "Ellipsoids3D:half_sizes"), [0.1, 0.15, 0.25])
    assert np.allclose(static("can/can", "Cylinders3D:lengths"), [0.4])  # full height
    assert np.allclose(static("can/can", "Cylinders3D:radii"), [0.12])
    # MuJoCo capsule: centred, half-length 0.25; rerun's starts at its origin.
    assert np.allclose(static("pill/pill", "Capsules3D:lengths"), [0.5])
    assert np.allclose(static("pill/pill", "Capsules3D:translations"), [0, 0, -0.25])
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pill")
    q = static("pill/pill", "Transform3D:quaternion")
    assert np.allclose(q, m.geom_quat[g][[1, 2, 3, 0]], atol=1e-6)  # wxyz -> xyzw
    assert not np.allclose(q, m.geom_quat[g], atol=1e-3)  # a real rotation: the order matters
    mesh = static("tet/tet", "Mesh3D:vertex_positions")
    assert mesh.shape == (3 * 4, 3)  # 4 faces, un-indexed
    # colors: the geom's rgba, or its material's when the rgba is MuJoCo's default
    assert static("box/box", "Boxes3D:colors")[0] == rgba_u32([0.2, 0.4, 0.9, 1])
    assert static("ball/ball", "Ellipsoids3D:colors")[0] == rgba_u32([0.9, 0.1, 0.1, 1])
    # a welded body: one static pose at its place
    assert np.allclose(static("fixed", "Transform3D:translation"), [1, 1, 0.5])


def _replay_xpos(task, qpos0, qvel0, actions):
    """Independent simulation: a fresh MjData stepped with the recorded actions.

    Returns xpos ``[H+1, nbody, 3]`` after forward kinematics at every control step.
    """
    m = task.model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    mujoco.mj_kinematics(m, d)
    out = [d.xpos.copy()]
    for a in actions:
        d.ctrl[:] = a
        mujoco.mj_step(m, d, nstep=task.frame_skip)
        mujoco.mj_kinematics(m, d)
        out.append(d.xpos.copy())
    return np.array(out)


def test_episodes_round_trip_frames_positions_labels_blueprint(tmp_path):
    learner = build(TrainConfig(task="cartpole-swingup", horizon=60, init_log_std=0.5))
    task, H, N, seed = learner.task, 60, 2, 7
    traj = evaluate(learner, N, seed=seed, deterministic=False, threads=1)
    path = tmp_path / "ep.rrd"
    rec = Recording(path, task)
    rec.add_trajectories(traj, iteration=7)
    rec.write()

    assert readback.verify(path).returncode == 0
    entities = set(readback.entity_paths(path))
    x0 = task.initial_batch(np.random.default_rng(seed), N)  # what evaluate() started from
    for e in range(N):
        root = f"/episodes/iter7/ep{e}"
        expected = {root, f"{root}/world", f"{root}/world/cart", f"{root}/world/pole",
                    f"{root}/world/cart/cart", f"{root}/world/pole/pole",
                    f"{root}/world/world/floor", f"{root}/world/world/rail", f"{root}/action",
                    f"{root}/observation", f"{root}/cost", f"{root}/cumulative_cost"}
        assert expected <= entities

        # Poses: H + 1 frames (steps 0..H, the initial state included); series: H frames.
        cart = readback.read_component(path, f"{root}/world/cart", "Transform3D:translation",
                                       "step")
        pole_q = readback.read_component(path, f"{root}/world/pole", "Transform3D:quaternion",
                                         "step")
        assert sorted(cart) == list(range(H + 1)) and sorted(pole_q) == list(range(H + 1))
        series = {name: readback.read_component(path, f"{root}/{name}", "Scalars:scalars",
                                                "step")
                  for name in ("action", "observation", "cost", "cumulative_cost")}
        for name, rows in series.items():
            assert sorted(rows) == list(range(H)), name
        sim_time = readback.read_component(path, f"{root}/world/cart", "Transform3D:translation",
                                           "sim_time")
        assert np.allclose([t.total_seconds() for t in sorted(sim_time)], traj.time[:, e],
                           atol=1e-6)

        # Logged positions equal an independent simulation's xpos (float32 tolerance).
        acts = traj.act[:, e].double().numpy()
        xpos = _replay_xpos(task, x0.qpos[e], x0.qvel[e], acts)
        pole = readback.read_component(path, f"{root}/world/pole", "Transform3D:translation",
                                       "step")
        b_cart, b_pole = (mujoco.mj_name2id(task.model, mujoco.mjtObj.mjOBJ_BODY, n)
                          for n in ("cart", "pole"))
        for h in (0, 1, 17, H // 2, H):
            assert np.allclose(cart[h], xpos[h, b_cart], rtol=1e-6, atol=1e-5), h
            assert np.allclose(pole[h], xpos[h, b_pole], rtol=1e-6, atol=1e-5), h
        assert np.abs(xpos[:, b_pole] - xpos[0, b_pole]).max() > 0.01  # it actually moved

        cost = (traj.cost * traj.mask).numpy()[:, e]
        assert np.allclose([series["cost"][h][0] for h in range(H)], cost, atol=1e-6)
        assert np.allclose(series["cumulative_cost"][H - 1][0], cost.sum(), atol=1e-4)
        assert np.allclose(series["action"][5], traj.act[5, e].numpy(), atol=1e-6)
        assert np.allclose(series["observation"][5], traj.raw_obs[5, e].numpy(), atol=1e-6)
        # the series are named: the actuators, and the task's observation names
        for name, want in (("action", ["push"]), ("observation", task.observation_names())):
            got = readback.read_component(path, f"{root}/{name}", "SeriesLines:names")[None]
            assert list(got) == want, name
        assert task.observation_names()[:2] == ["qpos[slider]", "cos qpos[hinge]"]

        label = {k: readback.read_component(path, root, k)[None][0]
                 for k in ("iteration", "episode", "total_cost", "length")}
        assert label["iteration"] == 7 and label["episode"] == e and label["length"] == H
        assert np.isclose(label["total_cost"], float(traj.episode_cost[e]), rtol=1e-5)
        text = readback.read_component(path, root, "TextDocument:text")[None][0]
        assert "iteration 7" in text and f"episode {e}" in text and "total cost" in text

    views = readback.blueprint_views(path)
    origins = {(v["class"], v["origin"]) for v in views}
    for e in range(N):
        assert ("3D", f"/episodes/iter7/ep{e}/world") in origins
        for name in ("cost", "action"):
            assert ("TimeSeries", f"/episodes/iter7/ep{e}/{name}") in origins


def test_write_is_atomic_and_always_leaves_a_valid_file(tmp_path, monkeypatch):
    learner = build(TrainConfig(task="pendulum-swingup", horizon=10))
    path = tmp_path / "ep.rrd"
    rec = Recording(path, learner.task)
    rec.add_trajectories(evaluate(learner, 1, threads=1), iteration=1)
    rec.write()
    before = path.read_bytes()
    rec.add_trajectories(evaluate(learner, 1, threads=1), iteration=2)

    import mjrl.viz.recorder

    def boom(*args, **kwargs):
        raise KeyboardInterrupt  # e.g. Ctrl-C in the middle of a rewrite

    monkeypatch.setattr(mjrl.viz.recorder, "log_episode", boom)
    with pytest.raises(KeyboardInterrupt):
        rec.write()
    assert path.read_bytes() == before  # the old, complete file is untouched
    assert readback.verify(path).returncode == 0
    assert [p.name for p in tmp_path.iterdir()] == ["ep.rrd"]  # no temporary file left
    monkeypatch.undo()
    rec.write()
    assert readback.verify(path).returncode == 0
    assert {"/episodes/iter1/ep0", "/episodes/iter2/ep0"} <= set(readback.entity_paths(path))


def test_train_record_every_and_record_command(run_mjrl, cli, tmp_path):
    H = 15
    run_mjrl("train", "pendulum-swingup", "--iterations", "4", "--batch-episodes", "4",
             "--horizon", H, "--record-every", "2", "--record-episodes", "2", "--threads", "1",
             "--eval-episodes", "1", "--no-progress", "--out", "run", check=True)
    run = tmp_path / "run"
    path = run / "episodes.rrd"
    assert readback.verify(path).returncode == 0
    entities = set(readback.entity_paths(path))
    episodes = sorted(e for e in entities if e.count("/") == 3 and e.startswith("/episodes/"))
    # iterations 2 and 4 (the final policy, already recorded at 4), 2 episodes each
    assert episodes == [f"/episodes/iter{i}/ep{e}" for i in (2, 4) for e in (0, 1)]
    for ep in episodes:
        rows = readback.read_component(path, f"{ep}/cost", "Scalars:scalars", "step")
        assert sorted(rows) == list(range(H))

    metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in metrics] == [1, 2, 3, 4]
    for key, (entity, _) in CURVES.items():
        rows = readback.read_component(path, f"/{entity}", "Scalars:scalars", "iteration")
        assert sorted(rows) == [1, 2, 3, 4], key
        assert np.allclose([rows[m["iteration"]][0] for m in metrics],
                           [m[key] for m in metrics], rtol=1e-12, atol=0), key
    views = readback.blueprint_views(path)
    assert ("TimeSeries", "/training/episode_cost") in {(v["class"], v["origin"]) for v in views}

    status, out, err = cli("record", "run", "--episodes", "1", "--out", "again.rrd")
    assert status == 0 and "iteration 4" in out, err
    again = tmp_path / "again.rrd"
    assert readback.verify(again).returncode == 0
    entities = set(readback.entity_paths(again))
    assert "/episodes/iter4/ep0" in entities and "/training/grad_norm" in entities

    assert cli("record", "pendulum-swingup", "--episodes", "1", "--out", "init.rrd")[0] == 0
    init = tmp_path / "init.rrd"
    assert "/episodes/iter0/ep0/world/pole" in readback.entity_paths(init)
    rows = readback.read_component(init, "/episodes/iter0/ep0/cost", "Scalars:scalars", "step")
    assert len(rows) == registry.make("pendulum-swingup").horizon


def test_record_and_replay_mistakes_are_one_line_errors(cli, tmp_path):
    (tmp_path / "junk.rrd").write_text("not a recording")
    cases = [("replay", "missing.rrd"), ("replay", "junk.rrd"),
             ("replay", "junk.rrd", "--screenshot", "x.png"),
             ("record", "no-such-task", "--out", "x.rrd"),
             ("record", "pendulum-swingup", "--episodes", "0")]
    errors = {}
    for args in cases:
        status, _, err = cli(*args)
        assert status == 2, args
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mjrl: error:"), (args, err)
        errors[args] = err
    assert "does not exist" in errors[cases[0]]
    assert "not a readable rerun recording" in errors[cases[1]]
    assert "unknown task 'no-such-task'" in errors[cases[3]]


def _recording(tmp_path) -> Path:
    learner = build(TrainConfig(task="cartpole-swingup", horizon=40, init_log_std=0.5))
    rec = Recording(tmp_path / "cp.rrd", learner.task)
    rec.add_trajectories(evaluate(learner, 1, deterministic=False, threads=1), iteration=3)
    rec.metrics = [{"iteration": i, "cost_mean": 10.0 - i, "cost_min": 8.0 - i,
                    "cost_max": 12.0 - i} for i in (1, 2, 3)]
    return rec.write()


def test_replay_without_a_vulkan_adapter_or_display_says_so(cli, tmp_path, monkeypatch):
    path = _recording(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    status, _, err = cli("replay", path)
    assert status == 2 and err.count("\n") == 1 and "no display" in err
    # the viewer process inherits these: the Vulkan loader then finds no driver
    monkeypatch.setenv("VK_ICD_FILENAMES", "/nonexistent.json")
    monkeypatch.setenv("VK_DRIVER_FILES", "/nonexistent.json")
    status, _, err = cli("replay", path, "--screenshot", "x.png")
    assert status == 2, err
    assert err.count("\n") == 1 and "no Vulkan graphics adapter" in err
    assert not (tmp_path / "x.png").exists()


def read_png(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def test_headless_screenshot_shows_the_model(cli, tmp_path):
    """Renders where a Vulkan adapter exists; in CI (CI=true) the adapter is required."""
    if not vulkan_icds():
        msg = "no Vulkan driver manifest found (install mesa-vulkan-drivers)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI must render screenshots: {msg}")
        pytest.skip(msg)
    path = _recording(tmp_path)
    status, _, err = cli("replay", path, "--screenshot", "shot.png", "--step", "20",
                         "--show", "3d", "--size", "480x360")
    assert status == 0, err
    img = read_png(tmp_path / "shot.png").astype(int)
    assert img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # not blank
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    cart_blue = (b > 120) & (b > r + 60) & (b > g + 30)  # cart rgba 0.2 0.4 0.8
    pole_orange = (r > 120) & (r > b + 60) & (g > b + 20)  # pole rgba 0.8 0.6 0.2
    assert cart_blue.sum() > 30 and pole_orange.sum() > 30

    status, _, err = cli("replay", path, "--screenshot", "curves.png", "--show", "training",
                         "--size", "480x360")
    assert status == 0, err
    curves = read_png(tmp_path / "curves.png").astype(int)
    assert curves.std() > 5 and len(np.unique(curves.reshape(-1, 3), axis=0)) > 20


def test_benchmark_return_is_recorded_where_the_task_offers_one(tmp_path):
    base = registry.make("pendulum-swingup")

    class Mirror(type(base)):
        benchmark = "made-up-v0"
        xml = str(Path(inspect.getfile(type(base))).parent / type(base).xml)

        def benchmark_return(self, episode_cost, episode_length):
            return 100.0 - episode_cost

    learner = build(TrainConfig(task="pendulum-swingup", horizon=10))
    traj = evaluate(learner, 2, threads=1)
    for task, has_score in ((Mirror(), True), (base, False)):
        rec = Recording(tmp_path / f"{has_score}.rrd", task)
        rec.add_trajectories(traj, iteration=1)
        rec.metrics = [{"iteration": 1, "cost_mean": 5.0, "score_mean": 95.0}]
        path = rec.write()
        label = readback.read_component(path, "/episodes/iter1/ep1", "score")
        if has_score:
            assert np.isclose(label[None][0], 100.0 - float(traj.episode_cost[1]), rtol=1e-6)
        else:
            assert label == {}
        curve = readback.read_component(path, "/training/score/score_mean", "Scalars:scalars",
                                        "iteration")
        assert {k: float(v[0]) for k, v in curve.items()} == {1: 95.0}


def test_a_floor_reaches_as_far_as_the_episode_goes(tmp_path):
    """A plane is infinite for MuJoCo: drawn at its own size, or further when the bodies
    run beyond it (half-cheetah's floor is 40 m, a trained cheetah runs 200 m)."""
    m = mujoco.MjModel.from_xml_string(ALL_GEOMS)
    far = np.zeros((3, 1, 3))
    far[-1, 0] = [30.0, 40.0, 0.0]  # 50 m from the floor's centre at the origin
    for trajectory, half in ((None, [2, 3, 0]), (far, [55, 55, 0])):
        path = tmp_path / f"floor{half[0]}.rrd"
        rec = rr.RecordingStream("mjrl-test", recording_id="floor")
        rec.save(str(path))
        log_scene(rec, m, "world", trajectory)
        rec.disconnect()
        rows = readback.read_component(path, "/world/world/floor", "Boxes3D:half_sizes")
        assert np.allclose(rows[None], half)


def test_a_textured_floor_takes_its_textures_mean_color():
    """dm_control's floor: material "grid" (rgba 1) over a checker of (.1 .2 .3) and
    (.2 .3 .4): drawn in the checker's mean, not white."""
    from mjrl import registry
    from mjrl.viz.scene import geom_color

    m = registry.make("dmc-walker-walk").model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    np.testing.assert_allclose(geom_color(m, floor)[:3], [0.15, 0.25, 0.35], atol=0.01)
    cheetah = registry.make("half-cheetah").model  # the geom's own rgba wins
    floor = mujoco.mj_name2id(cheetah, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    np.testing.assert_allclose(geom_color(cheetah, floor), [0.8, 0.9, 0.8, 1.0])


@pytest.mark.parametrize("task, flat", [("dmc-reacher-hard", True), ("gym-reacher", True),
                                        ("swimmer", True), ("dmc-point_mass-easy", True),
                                        ("half-cheetah", False), ("ant", False),
                                        ("pusher", False), ("dmc-finger-spin", False)])
def test_models_that_lie_flat_are_seen_from_above(task, flat):
    """A side view of a model moving in the x-y plane shows its edge (and, for the
    dm_control reacher, the wall plane in front of it): such models get an eye
    above them, the others one at their -y side, near their height."""
    from mjrl.viz.blueprint import camera, moves_in_xy_plane

    model = registry.make(task).model
    assert moves_in_xy_plane(model) is flat
    eye = camera(model)
    position = np.asarray(eye.position.as_arrow_array().to_pylist()[0])
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0])
    rise, back = position[2] - target[2], target[1] - position[1]
    assert bool(rise > 2 * back) is flat
