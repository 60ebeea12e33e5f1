"""Every task names its observation's entries and its actions (Task.observation_names)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mjrl import registry
from mjrl.errors import PluginError
from mjrl.model import coordinate_names, forward_states
from mjrl.task import Task
from mjrl.task_options import with_options

BUILTIN = [e.name for e in registry.entries() if e.source == registry.BUILTIN]


def test_every_builtin_task_names_each_entry_once():
    assert len(BUILTIN) >= 12
    for name in BUILTIN:
        task = registry.make(name)
        obs = task.observation_names()
        assert obs is not None, f"{name} declares no observation names"
        assert len(obs) == task.obs_dim and len(set(obs)) == len(obs), name
        assert all(isinstance(n, str) and n and not re.fullmatch(r"o\d+", n) for n in obs)
        acts = task.action_names()
        assert len(acts) == task.act_dim and len(set(acts)) == len(acts), name


@pytest.mark.parametrize("name", [n for n in BUILTIN if not n.startswith("dmc-")])
def test_a_named_coordinate_is_that_coordinate(name):
    """Moving qpos or qvel of one joint by d moves the entry named qpos[joint] (or
    qvel[joint]) by d: the names say what the entries are."""
    task = registry.make(name)
    state = task.initial_batch(np.random.default_rng(0), 1)
    names = task.observation_names()
    qpos_names, qvel_names = coordinate_names(task.model)
    checked, d = 0, 0.01
    for which, coords in (("qpos", qpos_names), ("qvel", qvel_names)):
        for j, coord in enumerate(coords):
            x = (state.qpos if which == "qpos" else state.qvel)[0, j]
            expected = {f"{which}[{coord}]": d, f"cos {which}[{coord}]": np.cos(x + d) - np.cos(x),
                        f"sin {which}[{coord}]": np.sin(x + d) - np.sin(x)}
            if not set(expected) & set(names):
                continue
            qpos, qvel = state.qpos.copy(), state.qvel.copy()
            (qpos if which == "qpos" else qvel)[0, j] += d
            moved = forward_states(task.model, qpos, qvel, step=0,
                                   data_fields=task.data_fields)
            change = task.observe(moved)[0] - task.observe(state)[0]
            for label, want in expected.items():
                if label in names:
                    assert change[names.index(label)] == pytest.approx(want, abs=1e-9), label
                    checked += 1
    assert checked >= 3


def test_dm_control_mirrors_name_entries_by_the_suites_keys():
    """The names expand dm_control's observation spec, key by key, in its order."""
    from dm_control import suite

    mirrors = [n for n in BUILTIN if n.startswith("dmc-")]
    assert len(mirrors) >= 2
    for name in mirrors:
        task = registry.make(name)
        env = suite.load(task.domain, task.task_name)
        want = []
        for key, spec in env.observation_spec().items():
            size = int(np.prod(spec.shape))
            want += [key] if spec.shape == () else [f"{key}[{i}]" for i in range(size)]
        env.close()
        assert task.observation_names() == want, name


def test_task_options_keep_or_make_the_names():
    base = registry.make("cartpole-swingup")
    positions = with_options(base, ["obs=positions"])
    assert positions.observation_names() == ["qpos[slider]", "cos qpos[hinge]",
                                             "sin qpos[hinge]"]
    full = with_options(base, ["obs=full", "obs_noise=0.1"])
    assert full.observation_names() == ["qpos[slider]", "qpos[hinge]", "qvel[slider]",
                                        "qvel[hinge]"]
    assert with_options(base, ["obs_noise=0.1"]).observation_names() == \
        base.observation_names()
    assert full.action_names() == ["push"]


HINGE = ('<mujoco><worldbody><body><joint name="j" type="hinge" axis="0 1 0"/>'
         '<geom size="0.1" mass="1"/></body></worldbody>'
         '<actuator><motor name="torque" joint="j"/></actuator></mujoco>')


class Plain(Task):
    name = "names-plain"
    xml = HINGE

    def cost(self, state, action):
        return state.qpos[:, 0] ** 2


def test_a_plugin_gets_joint_names_or_declares_its_own():
    assert Plain().observation_names() == ["qpos[j]", "qvel[j]"]  # the default observation
    assert Plain().action_names() == ["torque"]

    class Angle(Plain):
        def observe(self, state):
            return np.cos(state.qpos)

    assert Angle().validate().observation_names() is None  # recordings say o0

    class Wrong(Angle):
        def observation_names(self):
            return ["cos j", "extra"]

    with pytest.raises(PluginError, match="2 entries for an observation of size 1"):
        Wrong().validate()

    class Longer(Wrong):  # a subclass redefines the observation, inherits stale names
        def observe(self, state):
            return np.concatenate([np.cos(state.qpos), state.qvel, state.qvel], axis=1)

    assert Longer().validate().obs_dim == 3  # not a plugin fault: recorded as o0, o1, o2
    from mjrl.viz.episodes import series_names

    assert series_names(Longer().observation_names(), 3, "o") == ["o0", "o1", "o2"]
