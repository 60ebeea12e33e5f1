import os
import subprocess
import sys

import mujoco
import pytest
import torch
from hypothesis import settings

torch.set_num_threads(1)

# CI (CI=true) checks the same property-test examples on every run, so that a clean
# clone's verdict does not depend on which inputs hypothesis happened to draw; anywhere
# else each run draws new ones and so keeps searching (a found failure is pinned with
# @example). `pytest --hypothesis-seed=N` replays run N's draws.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI") == "true":
    settings.load_profile("ci")


@pytest.fixture
def run_mjrl(tmp_path):
    """Run the installed ``mjrl`` command in a temp dir, as a user would."""

    def run(*args, check=False, timeout=600):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.run([sys.executable, "-m", "mjrl.cli", *map(str, args)],
                              cwd=tmp_path, capture_output=True, text=True, env=env,
                              timeout=timeout)
        if check and proc.returncode != 0:
            raise AssertionError(f"mjrl {args} failed ({proc.returncode}):\n{proc.stderr}")
        return proc

    return run


@pytest.fixture
def mujoco_own_log():
    """MuJoCo's own warning handling (print, and its log file) for the test: dm_control,
    once imported by its tasks, installs a handler sending warnings to absl logging."""
    handler = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(None)
    yield
    mujoco.set_mju_user_warning(handler)
