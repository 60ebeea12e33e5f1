"""Task plugins: entry points, --task-file, the example package, and broken plugins."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mjrl import registry
from mjrl.cli import build_parser, config_from_args, main
from mjrl.config import for_task, load_toml, read_toml
from mjrl.errors import ConfigError, PluginError, UnknownTaskError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "plugin_example"
TINY = ["--iterations", "3", "--batch-episodes", "4", "--horizon", "20", "--threads", "1",
        "--eval-episodes", "2", "--record-episodes", "0", "--no-progress"]

HINGE = ('<mujoco><worldbody><body><joint name="j" type="hinge" axis="0 1 0"/>'
         '<geom size="0.1" mass="1"/></body></worldbody>'
         '<actuator><motor joint="j" ctrlrange="-1 1" ctrllimited="true"/></actuator></mujoco>')

PRELUDE = f'''
import numpy as np
from mjrl import Task

class Base(Task):
    xml = {HINGE!r}
    horizon = 10
    def cost(self, state, action):
        return state.qpos[:, 0] ** 2 + 0.1 * np.sum(action**2, axis=1)
'''

# entry point name -> body of its module (after PRELUDE); each defines `T`
PLUGINS = {
    "good": 'class T(Base):\n    name = "good-task"\n',
    "importerror": "import no_such_module_for_mjrl_tests\n",
    "missingxml": 'class T(Base):\n    name = "missing-xml"\n    xml = "nowhere.xml"\n',
    "invalidxml": 'class T(Base):\n    name = "invalid-xml"\n'
                  '    xml = "<mujoco><worldbody><bodyy/></worldbody></mujoco>"\n',
    "actsize": 'class T(Base):\n    name = "act-size"\n    act_dim = 3\n',
    "costshape": 'class T(Base):\n    name = "cost-shape"\n'
                 '    def cost(self, state, action):\n        return np.zeros((state.n, 2))\n',
    "costnan": 'class T(Base):\n    name = "cost-nan"\n'
               '    def cost(self, state, action):\n        return np.full(state.n, np.nan)\n',
    "dupbuiltin": 'class T(Base):\n    name = "pendulum-swingup"\n',
    "twina": 'class T(Base):\n    name = "twin"\n',
    "twinb": 'class T(Base):\n    name = "twin"\n',
}


def plugin_site(root: Path) -> Path:
    """A directory that, on sys.path, installs every plugin in PLUGINS via entry points."""
    site = root / "site"
    dist = site / "mjrl_test_plugins-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mjrl-test-plugins\n"
                                   "Version: 0.1\n")
    lines = ["[mjrl.tasks]"]
    for ep, body in PLUGINS.items():
        (site / f"mjrl_test_plugin_{ep}.py").write_text(PRELUDE + body)
        lines.append(f"{ep} = mjrl_test_plugin_{ep}:T")
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return site


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    site = plugin_site(tmp_path)
    monkeypatch.syspath_prepend(str(site))
    registry.reset()
    yield site
    registry.reset()
    for name in [m for m in sys.modules if m.startswith("mjrl_test_plugin_")]:
        del sys.modules[name]


def source(ep):
    return f"plugin {ep} (mjrl_test_plugin_{ep}:T)"


def test_good_plugin_is_listed_and_made(plugins):
    assert "good-task" in registry.names()
    assert registry.source_of("good-task") == source("good")
    task = registry.make("good-task")
    assert task.obs_dim == 2 and task.act_dim == 1 and task.source == source("good")
    assert {"cartpole-swingup", "pendulum-swingup", "reacher"} <= set(registry.names())


def test_import_error_is_reported_and_spares_the_others(plugins):
    msg = registry.broken_plugins()["importerror"]
    assert source("importerror") in msg and "failed to load" in msg
    assert "ModuleNotFoundError" in msg and "no_such_module_for_mjrl_tests" in msg
    registry.make("good-task")
    with pytest.raises(UnknownTaskError) as err:
        registry.make("importerror-task")
    assert "no_such_module_for_mjrl_tests" in str(err.value)


@pytest.mark.parametrize("ep,name,fault", [
    ("missingxml", "missing-xml", "nowhere.xml does not exist"),
    ("invalidxml", "invalid-xml", "invalid MJCF"),
    ("actsize", "act-size", "declares act_dim = 3 but its model has 1 actuator(s)"),
    ("costshape", "cost-shape", "cost() returned shape (2, 2), expected (2,)"),
    ("costnan", "cost-nan", "cost() returned non-finite values"),
])
def test_broken_task_is_an_error_naming_plugin_and_fault(plugins, ep, name, fault):
    assert name in registry.names()  # listed, not hidden
    with pytest.raises(PluginError) as err:
        registry.make(name)
    msg = str(err.value)
    assert msg.startswith(f"{source(ep)}: task {name!r}: "), msg
    assert fault in msg
    registry.make("good-task")  # the others still work


def test_duplicate_of_a_builtin_is_reported_and_the_builtin_kept(plugins):
    msg = registry.broken_plugins()["dupbuiltin:pendulum-swingup"]
    assert msg == (f"{source('dupbuiltin')}: task name 'pendulum-swingup' is already provided "
                   "by built-in; rename the task")
    assert registry.source_of("pendulum-swingup") == "built-in"
    assert registry.make("pendulum-swingup").obs_dim == 3


def test_duplicate_between_plugins_is_an_error_when_used(plugins):
    assert "twina:twin" in registry.broken_plugins() or "twinb:twin" in registry.broken_plugins()
    with pytest.raises(PluginError) as err:
        registry.make("twin")
    msg = str(err.value)
    assert source("twina") in msg and source("twinb") in msg and "rename" in msg


def run_mjrl_env(args, cwd, pythonpath=None, timeout=600, script=False):
    """Run mjrl (``python -m mjrl.cli``, or with ``script`` the installed ``mjrl``)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([str(pythonpath), env.get("PYTHONPATH", "")])
    command = [sys.executable, "-m", "mjrl.cli"]
    if script:
        command = [shutil.which("mjrl", path=str(Path(sys.executable).parent)) or "mjrl"]
    return subprocess.run([*command, *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=timeout)


def test_cli_listing_survives_broken_plugins_and_using_one_exits_2(plugins, tmp_path,
                                                                  capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    for name in ("cartpole-swingup", "pendulum-swingup", "good-task"):
        assert any(line.startswith(name + " ") and "BROKEN" not in line
                   for line in out.splitlines()), out
    for name in ("missing-xml", "invalid-xml", "act-size", "cost-shape", "cost-nan", "twin"):
        assert any(line.startswith(name + " ") and "BROKEN" in line
                   for line in out.splitlines()), out
    assert "BROKEN: plugin importerror" in out and "BROKEN: plugin dupbuiltin" in out
    assert main(["train", "cost-nan", *TINY]) == 2
    err = capsys.readouterr().err
    assert err == (f"mjrl: error: {source('costnan')}: task 'cost-nan': cost() returned "
                   "non-finite values ([nan, nan])\n")
    assert not (tmp_path / "runs").exists()


TASK_FILE = PRELUDE + '''

class Spin(Base):
    """c = q^2 + 0.1 a^2 on a free hinge."""
    name = "file-spin"
'''


def test_task_file_train_eval_and_list(tmp_path, clean_registry, capsys, monkeypatch):
    (tmp_path / "my_task.py").write_text(TASK_FILE)
    proc = run_mjrl_env(["train", "file-spin", "--task-file", "my_task.py", "--out", "run",
                         *TINY], tmp_path)
    assert proc.returncode == 0, proc.stderr
    cfg = load_toml(tmp_path / "run" / "config.toml")
    assert cfg.task == "file-spin" and cfg.task_file == str(tmp_path / "my_task.py")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the run records the file's absolute path
    assert main(["eval", str(tmp_path / "run"), "--episodes", "2"]) == 0
    assert "file-spin" in capsys.readouterr().out
    registry.reset()
    args = build_parser().parse_args(["train", "--task-file", str(tmp_path / "my_task.py")])
    assert config_from_args(args).task == "file-spin"  # the file's only task
    registry.reset()
    assert main(["tasks", "--task-file", str(tmp_path / "my_task.py")]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("file-spin ")]
    assert row and f"file {tmp_path / 'my_task.py'}" in row[0] and "BROKEN" not in row[0]


@pytest.fixture
def clean_registry():
    registry.reset()
    yield
    registry.reset()


@pytest.mark.parametrize("body,fault", [
    ("import no_such_module_for_mjrl_tests\n", "failed to import: ModuleNotFoundError"),
    ("x = 1\n", "defines no mjrl.Task subclass"),
    ('class D(Base):\n    name = "cartpole-swingup"\n',
     "task name 'cartpole-swingup' is already provided by built-in; rename the task"),
])
def test_broken_task_file_is_an_error_naming_the_file(tmp_path, clean_registry, body, fault):
    path = tmp_path / "bad_task.py"
    path.write_text(PRELUDE + body)
    with pytest.raises(PluginError) as err:
        registry.make("anything", task_file=path)
    assert str(path) in str(err.value) and fault in str(err.value)
    with pytest.raises(PluginError, match="does not exist"):
        registry.load_task_file(tmp_path / "missing.py")
    assert registry.make("cartpole-swingup").name == "cartpole-swingup"


def test_task_file_fault_on_the_command_line_is_one_line(tmp_path, clean_registry, capsys,
                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "t.py").write_text(PRELUDE + 'class B(Base):\n    name = "b"\n    act_dim = 2\n')
    assert main(["train", "b", "--task-file", "t.py", *TINY]) == 2
    err = capsys.readouterr().err
    assert err == (f"mjrl: error: file {tmp_path / 't.py'}: task 'b': declares act_dim = 2 but "
                   "its model has 1 actuator(s); make act_dim match the MJCF <actuator> block\n")
    assert main(["tasks", "--task-file", "missing.py"]) == 2
    assert "task file" in capsys.readouterr().err


def test_example_plugin_installs_lists_and_trains(tmp_path, clean_registry, capsys,
                                                  monkeypatch):
    src = tmp_path / "plugin_src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    target = tmp_path / "installed"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                          "--no-build-isolation", "--no-index", "--target", str(target),
                          str(src)], capture_output=True, text=True, timeout=600)
    assert pip.returncode == 0, pip.stderr
    assert (target / "mjrl_hover" / "hover.xml").is_file()
    assert (target / "mjrl_hover" / "hover.toml").is_file()
    monkeypatch.syspath_prepend(str(target))
    registry.reset()
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    row = [line for line in out.splitlines() if line.startswith("hover ")]
    assert row and "plugin hover (mjrl_hover:Hover)" in row[0], out
    assert row[0].split()[-5:] == ["2", "1", "100", "0.02", "no"]
    proc = run_mjrl_env(["train", "hover", "--out", "run", *TINY], tmp_path, target, script=True)
    assert proc.returncode == 0, proc.stderr
    assert "mean episode cost" in proc.stdout
    assert len((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()) == 3
    # the plugin's tuned defaults (mjrl_hover/hover.toml), under the command line's flags
    saved = read_toml(tmp_path / "run" / "config.toml")
    assert saved["lr"] == 0.01 and saved["batch_episodes"] == 4


def test_example_plugin_task_is_short():
    code = (EXAMPLE / "mjrl_hover" / "__init__.py").read_text().splitlines()
    assert len(code) < 40
    assert '"mjrl.tasks"' in (EXAMPLE / "pyproject.toml").read_text()



def test_importing_a_plugin_or_tasks_before_mjrl_breaks_nothing(tmp_path):
    # `import mjrl.tasks` (or a plugin) first imports mjrl half-way through its own import;
    # discovery must wait for it instead of recording the plugin as broken.
    site = plugin_site(tmp_path)
    code = ("import mjrl.tasks, mjrl_test_plugin_good, gymnasium\n"
            "from mjrl import registry\n"
            "names = registry.names()\n"
            "assert 'good-task' in names and 'cartpole-swingup' in names, names\n"
            "assert 'good' not in registry.broken_plugins() and 'builtin' not in "
            "registry.broken_plugins(), registry.broken_plugins()\n"
            "assert 'mjrl/cartpole-swingup-v0' in gymnasium.registry\n"
            "print('ok')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site),
                                                         os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_a_task_ships_tuned_defaults_in_its_class_and_beside_its_module(tmp_path,
                                                                       clean_registry):
    """Task.defaults, then <task>.toml beside the task's module, then the flags: found by
    for_task and by `mjrl train` as tasks/<task>.toml is for the built-in tasks."""
    path = tmp_path / "tuned.py"
    path.write_text(PRELUDE + 'class T(Base):\n    name = "tuned"\n'
                    '    defaults = {"lr": 0.02, "batch_episodes": 6, "gae_lambda": 0.9}\n')
    cfg = for_task("tuned", task_file=str(path))
    assert (cfg.lr, cfg.batch_episodes, cfg.gae_lambda) == (0.02, 6, 0.9)
    (tmp_path / "tuned.toml").write_text("[train]\nbatch_episodes = 5\niterations = 7\n")
    cfg = for_task("tuned", task_file=str(path))
    assert (cfg.lr, cfg.batch_episodes, cfg.iterations, cfg.gae_lambda) == (0.02, 5, 7, 0.9)

    def cli(*argv):
        return config_from_args(build_parser().parse_args(["train", *argv]))

    cfg = cli("--task-file", str(path), "--iterations", "3")  # the file's only task
    assert (cfg.task, cfg.lr, cfg.batch_episodes, cfg.iterations) == ("tuned", 0.02, 5, 3)
    assert cli("tuned", "--task-file", str(path), "--lr", "0.1").lr == 0.1
    (tmp_path / "tuned.toml").write_text("[train]\noptimizer = \"npg\"\n")
    with pytest.raises(ConfigError, match=r"--lr has no effect .*\(from .*tuned\.toml\)"):
        cli("tuned", "--task-file", str(path), "--lr", "0.1")
    (tmp_path / "tuned.toml").write_text("[train]\nbatch_episodes = 5\niterations = 7\n")
    # the example plugin's hover.toml, beside its module, also as a task file
    hover = cli("--task-file", str(EXAMPLE / "mjrl_hover" / "__init__.py"))
    assert (hover.task, hover.lr, hover.batch_episodes, hover.iterations) == ("hover", 0.01,
                                                                             32, 30)


@pytest.mark.parametrize("defaults,fault", [
    ('{"learning_rate": 1}', r"T.defaults: unknown config key 'learning_rate'"),
    ('{"task": "x"}', "must not set 'task'"),
    ('[("lr", 1)]', "must be a dict"),
])
def test_bad_tuned_defaults_name_their_origin(tmp_path, clean_registry, defaults, fault):
    path = tmp_path / "bad_defaults.py"
    path.write_text(PRELUDE + f'class T(Base):\n    name = "bad-defaults"\n'
                    f'    defaults = {defaults}\n')
    with pytest.raises(ConfigError, match=fault):
        for_task("bad-defaults", task_file=str(path))
