"""Property-based tests: any input either works or raises an `mjrl.errors` exception.

Configs (Python overrides, TOML text, command lines) and task definitions
(MJCF strings, shapes and values returned by a task's methods) are generated
at random. Whatever comes in, the outcome is a working object or an
``MjrlError`` with a message, never another exception. Example counts are
modest so the file runs in seconds.
"""

import dataclasses
import json
import math
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import mjrl.tasks.pendulum
from mjrl.cli import build_parser, config_from_args
from mjrl.config import TrainConfig, load_toml, to_toml
from mjrl.errors import ConfigError, MjrlError, PluginError
from mjrl.model import load_model
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianMLP
from mjrl.rollout import sample
from mjrl.sim import BatchSim
from mjrl.task import Task
from mjrl.tasks.pendulum import PendulumSwingup

FIELDS = [f.name for f in dataclasses.fields(TrainConfig)]
SETTINGS = settings(max_examples=120, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**30, 10**30), st.integers(-3, 300),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 2.0),
    st.text(max_size=12), st.sampled_from(["tanh", "relu", "pendulum-swingup", "1e3", "nan",
                                           "-1", "0", "64,64", "true"]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4),
                   st.dictionaries(st.text(max_size=4), scalars, max_size=2))
keys = st.one_of(st.sampled_from(FIELDS), st.text(max_size=15))


def _plausible(f: dataclasses.Field):
    """Values of the field's own type, in and just out of range."""
    default = getattr(TrainConfig(), f.name)
    if default is None:  # the task's value, or one of the field's type
        own = st.integers(-2, 400) if f.metadata["type"] is int else st.floats(-1.5, 1.5)
        return st.one_of(st.none(), st.just("task"), own)
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(-2, 400)
    if isinstance(default, float):
        return st.one_of(st.floats(-1.5, 1.5), st.sampled_from([0.0, 1.0, -1.0, 1e-4]))
    if isinstance(default, list):
        return st.lists(st.integers(-1, 64), max_size=3)
    return st.sampled_from(list(f.metadata.get("choices", ())) + ["pendulum-swingup", "x y"])


plausible = st.fixed_dictionaries({}, optional={f.name: _plausible(f)
                                                for f in dataclasses.fields(TrainConfig)})


@SETTINGS
@given(st.one_of(st.dictionaries(keys, values, max_size=6), plausible))
def test_config_overrides_work_or_raise_config_error(overrides):
    try:
        cfg = TrainConfig().with_overrides(overrides).validate()
    except ConfigError as exc:
        assert str(exc)
        return
    # A config that validates is saved and read back exactly.
    assert TrainConfig().with_overrides(tomllib.loads(to_toml(cfg))["train"]) == cfg


TOML_VALUES = ["1", "-3", "0", "10_000", "1.5e3", "nan", "-inf", "0.5", '"x"', '"tanh"',
               "'lit'", "[1, 2]", "[]", '["a", 1]', "true", "{a = 1}", "1979-05-27",
               "12:00:00", '"""multi\nline"""', "0x1f", "9" * 30, '"pendulum-swingup"']
toml_line = st.one_of(
    st.builds(lambda k, v: f"{k} = {v}", st.one_of(st.sampled_from(FIELDS),
                                                   st.from_regex(r"[a-z_]{1,10}", fullmatch=True)),
              st.one_of(st.sampled_from(TOML_VALUES), st.text(max_size=8))),
    st.sampled_from(["[train]", "[other]", "[[train]]", "[train.sub]", "train = 3", "# c", ""]),
    st.text(max_size=20),
)
_TMP = Path(tempfile.mkdtemp(prefix="mjrl-props-"))


@SETTINGS
@given(st.lists(toml_line, max_size=8), st.binary(max_size=4))
def test_toml_files_work_or_raise_config_error(lines, junk):
    path = _TMP / "config.toml"
    path.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass") + junk)
    try:
        load_toml(path).validate()
    except ConfigError as exc:
        assert str(exc)


FLAGS = ["--" + f.replace("_", "-") for f in FIELDS] + ["--config", "--out", "--overwrite",
                                                        "--resume", "--no-normalize-obs"]
argv_token = st.one_of(st.sampled_from(FLAGS), st.sampled_from(TOML_VALUES),
                       st.text(min_size=1, max_size=6).filter(  # not a prefix of --help
                           lambda t: not t.startswith(("-h", "--h"))),
                       st.integers(-5, 500).map(str))


@SETTINGS
@given(st.lists(argv_token, max_size=6))
def test_command_lines_work_or_fail_cleanly(argv):
    try:
        args = build_parser().parse_args(["train", *argv])
    except SystemExit as exc:  # argparse's one-line error, status 2
        assert exc.code == 2
        return
    if args.config or args.resume:
        return  # files named at random; covered by the TOML test and test_resume.py
    try:
        config_from_args(args)
    except MjrlError as exc:  # ConfigError, or PluginError for a --task-file that is not
        assert str(exc)       # one; the CLI prints either as one line, exit 2


# --- the mjrl command, end to end ---------------------------------------------------------
#
# Random config files and flag values given to the real command (in-process): each
# either trains (a budget appended last keeps the run to one iteration of one short
# episode) and exits 0, or exits 2 with one line; never a traceback or a warning.

BUDGET = ["--iterations", "1", "--batch-episodes", "1", "--horizon", "2", "--eval-episodes",
          "1", "--record-episodes", "0", "--threads", "1", "--update-threads", "1",
          "--backend", "local", "--address", "", "--baseline-epochs", "1", "--npg-cg-iters", "2",
          "--max-env-steps", "0", "--no-progress", "--overwrite"]
END_TO_END = settings(max_examples=40, deadline=None,
                      suppress_health_check=[HealthCheck.too_slow])


def run_command(argv: list[str]) -> tuple[int, list[str]]:
    """``mjrl ARGV`` in-process: its status and stderr lines; fails on any escaping
    exception (a traceback) and on any warning reaching the user."""
    import contextlib
    import io
    import warnings

    from mjrl import cli

    err = io.StringIO()
    (_TMP / "cwd").mkdir(exist_ok=True)
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(io.StringIO()), contextlib.chdir(_TMP / "cwd"):
        warnings.simplefilter("always")
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
    assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]
    return code, [line for line in err.getvalue().splitlines() if line.strip()]


def assert_clean(code: int, lines: list[str]) -> None:
    assert code in (0, 2), (code, lines)
    assert not any("Traceback" in line for line in lines), lines
    if code == 2:  # one error line, after mjrl's own notes (a skipped update) if any
        assert lines and lines[-1].startswith("mjrl: error: "), lines
        assert all(line.startswith(("mjrl: iteration ", "mjrl: warning: "))
                   for line in lines[:-1]), lines


def toml_value(value) -> str:
    if value is None:
        return '"task"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value) if not isinstance(value, float) or math.isfinite(value) else "nan"


def _lines(fs) -> st.SearchStrategy:
    return st.tuples(*[_plausible(f).map(lambda v, f=f: f"{f.name} = {toml_value(v)}")
                       for f in fs]).map(list)


# Documents of distinct keys (a repeated key is invalid TOML, covered above) with
# values of each key's own type, in range and just out of it.
plausible_lines = st.lists(st.sampled_from([f for f in dataclasses.fields(TrainConfig)
                                            if f.name != "task_file"]),
                           unique_by=lambda f: f.name, max_size=5).flatmap(_lines)


@END_TO_END
@given(plausible_lines, st.lists(toml_line, max_size=1), st.booleans())
@example([], ["task_file = 1"], False)  # once a TypeError from pathlib
@example([], ['task = ["a"]'], True)
def test_config_files_given_to_the_command_train_or_fail_in_one_line(lines, junk, table):
    path = _TMP / "given.toml"
    text = ("[train]\n" if table else "") + "\n".join(lines + junk)
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    assert_clean(*run_command(["train", "--config", str(path), "--out", str(_TMP / "run"),
                               *BUDGET]))


FLAG_VALUES = st.one_of(st.sampled_from(TOML_VALUES), st.integers(-5, 300).map(str),
                        st.floats(-3, 3).map(lambda x: f"{x:.3g}"), st.text(max_size=6),
                        st.sampled_from(["pendulum-swingup", "point-mass-reach", "gru", "npg",
                                         "sgd", "linear", "open-loop", "time-varying", "relu",
                                         "cost-to-go", "total", "time-mean", "none", "cosine",
                                         "1e308", "1e-300", "64,64", "", "task"]))
TASK_OPTIONS = st.one_of(st.builds("{}={}".format, st.sampled_from(
    ["obs", "obs_noise", "actuator_failure", "process_noise", "randomize.mass",
     "randomize.length", "bogus"]), FLAG_VALUES), st.text(max_size=8))
SET_BY_BUDGET = ("iterations", "batch_episodes", "horizon", "eval_episodes", "record_episodes",
                 "threads", "update_threads", "backend", "address", "workers",
                 "baseline_epochs", "npg_cg_iters", "max_env_steps", "task_options")


def flag_text(value) -> str:
    if value is None:
        return "task"
    if isinstance(value, list):
        return ",".join(map(str, value))
    return str(value)


def _flag(f: dataclasses.Field):
    name = "--" + f.name.replace("_", "-")
    if isinstance(getattr(TrainConfig(), f.name), bool):  # --flag / --no-flag
        return st.sampled_from([(name, None), ("--no-" + name[2:], None)])
    own = _plausible(f).map(flag_text)
    return st.tuples(st.just(name), st.one_of(own, own, FLAG_VALUES))


flag = st.one_of(
    st.sampled_from([f for f in dataclasses.fields(TrainConfig)
                     if f.name not in SET_BY_BUDGET]).flatmap(_flag),
    st.tuples(st.just("--task-option"), TASK_OPTIONS))


file_flag = st.tuples(st.sampled_from(["--out", "--config", "--task-file"]),
                     st.one_of(st.text(max_size=8), st.sampled_from(["", ".", "/", "run/x"])))


@END_TO_END
@given(st.lists(flag, max_size=4), st.lists(file_flag, max_size=1))
def test_flag_values_given_to_the_command_train_or_fail_in_one_line(flags, files):
    argv = ["train", "pendulum-swingup"]
    for name, value in flags:
        argv += [name] if value is None else [f"{name}={value}"]
    argv += ["--out", str(_TMP / "run"), *BUDGET]
    assert_clean(*run_command(argv + [f"{name}={value}" for name, value in files]))


@pytest.fixture(scope="module")
def small_run():
    from mjrl.train import train

    run = _TMP / "small-run"
    train(TrainConfig(task="pendulum-swingup", iterations=1, batch_episodes=1, horizon=5,
                      threads=1, eval_episodes=1, record_episodes=0), run, overwrite=True,
          progress=False)
    return run


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.sampled_from(["eval", "record"]), st.one_of(st.integers(-2**65, 2**65),
                                                       st.integers(-3, 3)),
       st.integers(-1, 3), st.one_of(st.none(), st.text(max_size=12),
                                     st.sampled_from(["", ".", "sub/x.rrd", "/", "a\x00b"])))
def test_eval_and_record_arguments_work_or_fail_in_one_line(small_run, command, seed,
                                                            episodes, out):
    argv = [command, str(small_run), f"--seed={seed}", f"--episodes={episodes}"]
    if command == "record" and out is not None:
        argv.append(f"--out={out}")
    assert_clean(*run_command(argv))


# --- task definitions -------------------------------------------------------------------

number = st.one_of(st.floats(-3, 3).map(lambda x: f"{x:.3g}"),
                   st.sampled_from(["0", "-1", "nan", "inf", "1e30", "x", ""]))
vec = st.lists(number, min_size=0, max_size=4).map(" ".join)
geom = st.builds(
    lambda t, s, p, m: f'<geom type="{t}" size="{s}" pos="{p}" mass="{m}"/>',
    st.sampled_from(["sphere", "capsule", "box", "cylinder", "ellipsoid", "plane", "blob"]),
    vec, vec, number)
joint = st.builds(lambda t, a, r: f'<joint name="j" type="{t}" axis="{a}" range="{r}"/>',
                  st.sampled_from(["hinge", "slide", "ball", "free", "twist"]), vec, vec)
body = st.builds(lambda j, g, p: f'<body pos="{p}">{"".join(j)}{"".join(g)}</body>',
                 st.lists(joint, max_size=2), st.lists(geom, max_size=2), vec)
actuator = st.builds(lambda k, g, c: f'<{k} joint="j" gear="{g}" ctrlrange="{c}"/>',
                     st.sampled_from(["motor", "position", "velocity", "bogus"]), number, vec)
mjcf = st.builds(
    lambda opt, bodies, acts: (f'<mujoco><option timestep="{opt}"/><worldbody>{"".join(bodies)}'
                               f'</worldbody><actuator>{"".join(acts)}</actuator></mujoco>'),
    number, st.lists(body, max_size=3), st.lists(actuator, max_size=2))


@st.composite
def mangled(draw, base):
    text = draw(base)
    cut = draw(st.integers(0, len(text)))
    how = draw(st.sampled_from(["whole", "truncate", "insert", "path"]))
    if how == "truncate":
        return text[:cut]
    if how == "insert":
        return text[:cut] + draw(st.text(max_size=10)) + text[cut:]
    if how == "path":
        return draw(st.one_of(st.text(max_size=30), st.just("x" * 5000), st.just("/no/such.xml")))
    return text


@settings(max_examples=150, deadline=None)
@given(mangled(mjcf))
def test_mjcf_compiles_or_raises_plugin_error(xml):
    try:
        model = load_model(xml)
    except PluginError as exc:
        assert str(exc)
        return
    assert model.nq >= 0 and model.nu >= 0


class ShapeShifter(PendulumSwingup):
    """A pendulum whose observe() and cost() return whatever the test draws."""

    name = "test-shape-shifter"
    xml = str(Path(mjrl.tasks.pendulum.__file__).with_name("pendulum.xml"))
    obs_out: np.ndarray = np.zeros((1, 3))
    cost_out: np.ndarray = np.zeros(1)

    def observe(self, state):
        return self.obs_out

    def cost(self, state, action):
        return self.cost_out


def arrays(max_dims=3):
    shapes = st.lists(st.integers(0, 4), min_size=1, max_size=max_dims).map(tuple)
    elements = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([np.nan, np.inf, -np.inf, 0.0]))
    return shapes.flatmap(lambda s: st.lists(elements, min_size=int(np.prod(s)),
                                             max_size=int(np.prod(s))).map(
        lambda v: np.array(v, dtype=np.float64).reshape(s)))


@pytest.fixture(scope="module")
def shifter_sim():
    sim = BatchSim(ShapeShifter(), 3, nthread=1)
    yield sim
    sim.close()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arrays(), arrays(2))
def test_task_outputs_work_or_raise_plugin_error(shifter_sim, obs, cost):
    task = ShapeShifter()
    task.obs_out, task.cost_out = obs, cost
    obs_dim = task.obs_dim  # arrays() has ndim >= 1 (a 0-d observe() is not covered)
    shifter_sim.task = task
    policy = GaussianMLP(obs_dim, task.act_dim, (4,))
    try:
        traj = sample(policy, shifter_sim, ObsNormalizer(obs_dim), np.random.default_rng(0),
                      torch.Generator().manual_seed(0), horizon=3)
    except MjrlError as exc:
        assert isinstance(exc, PluginError) and "test-shape-shifter" in str(exc)
        return
    # It worked: then the outputs really had the contract's shapes and were finite.
    assert obs.shape == (3, obs_dim) and np.isfinite(obs).all()
    assert cost.shape == (3,) and np.isfinite(cost).all()
    assert torch.isfinite(traj.cost).all()


def test_task_with_broken_mjcf_is_a_plugin_error():
    class Broken(Task):
        name = "test-broken-mjcf"
        xml = "<mujoco><worldbody><geom type='sphere' size='-1'/></worldbody></mujoco>"

    with pytest.raises(PluginError, match="invalid MJCF"):
        _ = Broken().model


class AnyOutputs(PendulumSwingup):
    """A pendulum whose methods return whatever the test draws (for `Task.validate`)."""

    name = "test-any-outputs"
    xml = ShapeShifter.xml
    outputs: dict = {}

    def initial_state(self, rng, n):
        return self.outputs["qpos"], self.outputs["qvel"]

    def observe(self, state):
        return self.outputs["obs"]

    def cost(self, state, action):
        return self.outputs["cost"]

    def terminal(self, state):
        return self.outputs["terminal"]


junk = st.one_of(st.none(), st.text(max_size=3), st.just([["a"]]), st.just({"x": 1}))


@settings(max_examples=80, deadline=None)
@given(st.fixed_dictionaries({
    "qpos": st.one_of(arrays(2), junk), "qvel": st.one_of(arrays(2), junk),
    "obs": st.one_of(arrays(), junk), "cost": st.one_of(arrays(2), junk),
    "terminal": st.one_of(st.none(), arrays(1), junk)}))
def test_task_validation_accepts_or_raises_plugin_error(outputs):
    task = AnyOutputs()
    task.outputs = outputs
    try:
        task.validate()
    except PluginError as exc:
        assert "test-any-outputs" in str(exc)
        return
    # Validated: the outputs really met the contract for the n = 2 batch.
    assert np.shape(outputs["qpos"]) == (2, 1) and np.shape(outputs["cost"]) == (2,)
