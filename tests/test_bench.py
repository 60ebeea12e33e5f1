"""The throughput benchmark runs end to end at a tiny size (speed is not asserted)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from mjrl.errors import user_error_exit

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import throughput  # noqa: E402


def test_main_table_measures_every_method(capsys):
    ok, msg = throughput.envpool_status()
    result = throughput.main_table("half-cheetah", 4, 2, repeats=2, seconds=0.02, engines=True,
                                   envpool_ok=ok, envpool_msg=msg)
    out = capsys.readouterr().out
    expected = {"mjrl", "mjrl (batch engine)", "gymnasium", "limit", "limit (long episode)",
                "native threads"}  # threads > 1: the native 2-thread replay too
    expected |= {"envpool"} if ok else set()
    assert set(result["rates"]) == expected
    for rates in result["rates"].values():
        assert len(rates) == 2 and all(np.isfinite(r) and r > 0 for r in rates)
    assert "mjrl / gymnasium" in out and "mjrl / limit" in out
    assert "mjrl / native threads" in out and "replayed natively on 2 threads" in out
    assert "replayed" in out  # the like-for-like limit: mjrl's own episodes
    assert result["limit_workload"]["episodes"] == 4 and result["limit_workload"]["seed"] >= 1
    assert ("mjrl / envpool" in out) and (ok or "n/a" in out)


def test_dmc_table_measures_every_method(capsys, caplog):
    ok, msg = throughput.envpool_status()
    rows = throughput.dmc_table(["cheetah-run"], 2, 1, repeats=1, envpool_ok=ok, envpool_msg=msg,
                                horizon=3)
    out = capsys.readouterr().out
    (row,) = rows
    assert set(row["rates"]) == {"mjrl", "dmc adapter", "limit"} | ({"envpool"} if ok else set())
    assert all(np.isfinite(r) and r > 0 for rates in row["rates"].values() for r in rates)
    assert "| cheetah-run | 17 |" in out and ("n/a" in out) != ok
    # dm_control logs the suite's cheetah.xml deprecation warning (absl) at every load
    assert not [r for r in caplog.records if "settotalmass" in r.getMessage()]


@pytest.mark.parametrize("kind,gym_id", [("ant", "Ant-v5"), ("humanoid", "Humanoid-v5")])
def test_ant_and_humanoid_rows_run_the_mirrors_against_their_peers(kind, gym_id, capsys):
    ok, msg = throughput.envpool_status()
    result = throughput.main_table(kind, 4, 2, repeats=1, seconds=0.02, engines=False,
                                   envpool_ok=ok, envpool_msg=msg)
    out = capsys.readouterr().out
    assert throughput.bench_task(kind).benchmark == f"gymnasium {gym_id}"
    assert {"mjrl", "gymnasium"} | ({"envpool"} if ok else set()) <= set(result["rates"])
    assert f"SyncVectorEnv {gym_id}" in out and (not ok or f"{gym_id} sync" in out)


def test_bench_task_matches_gymnasium_half_cheetah():
    import gymnasium as gym

    task = throughput.bench_task("half-cheetah")
    env = gym.make("HalfCheetah-v5")
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    state = task.initial_batch(np.random.default_rng(0), 1)
    u.set_state(state.qpos[0], state.qvel[0])
    np.testing.assert_allclose(task.observe(state)[0], u._get_obs())
    a = np.linspace(-0.9, 0.9, 6)
    _, reward, *_ = env.step(a)
    from mjrl.sim import BatchSim

    sim = BatchSim(task, 1, nthread=1)
    sim.set_state(state)
    nxt = sim.step(a[None])
    np.testing.assert_allclose(task.transition_cost(state, a[None], nxt)[0], -reward, atol=1e-9)
    np.testing.assert_allclose(task.observe(nxt)[0], u._get_obs(), atol=1e-12)


def test_cli_reaches_the_benchmark(capsys):
    from mjrl.cli import main

    assert main(["bench", "throughput", "--help"]) == 0
    assert "--repeats" in capsys.readouterr().out


@pytest.mark.parametrize("argv, says", [
    (["--tasks", "half-cheetah,nosuch"], "unknown task 'nosuch'; the benchmark has"),
    (["--scaling-n", "1,x"], "--scaling-n '1,x' is invalid"),
    (["--scaling-threads", "0"], "--scaling-threads '0' is invalid"),
    (["--n", "0"], "--n, --threads and --repeats must be at least 1"),
])
def test_bad_options_are_one_line_and_status_2(argv, says, capsys):
    from mjrl.cli import main

    assert user_error_exit("throughput", throughput.main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("throughput: ") and says in err[0]
    # `mjrl bench throughput` prints the same line (runpy ends at the script's sys.exit)
    assert main(["bench", "throughput", *argv]) == 2
    assert capsys.readouterr().err.strip() == err[0]


def test_mjrl_rate_counts_only_the_steps_episodes_ran():
    """InvertedPendulum episodes terminate: sampling whole episodes stops once all have
    ended, and the rate counts the env steps run, not N x horizon."""
    task = throughput.bench_task("cartpole")
    sampler = throughput.MjrlSampler(task, 8, 1, seconds=0.02, sampling="episodes")
    sampler.horizon = 1000
    sampler.run()
    # the untrained policy drops the pole long before 1000 steps
    assert 8 <= sampler.env_steps < 8 * 1000
    sampler.close()


def test_terminating_tasks_keep_every_slot_busy_as_the_peers_reset():
    task = throughput.bench_task("cartpole")
    sampler = throughput.MjrlSampler(task, 8, 1, seconds=0.02)
    assert sampler.sampling == "slots"
    sampler.horizon = 200
    sampler.run()
    assert sampler.env_steps == 8 * 200  # every slot ran its 200 steps
    sampler.close()


def test_the_competitor_table_measures_with_and_without_a_busy_process(capsys):
    import os

    out = throughput.competitor_table(64, 2, repeats=1, seconds=0.02, envpool_ok=False,
                                      envpool_msg="not measured here")
    assert out["lanes"] == 2 and set(out["quiet"]) == set(out["busy"]) == {
        "mjrl", "mjrl, lanes pinned to one thread"}
    printed = capsys.readouterr().out
    pid = int(printed.split("the competitor was PID ")[1].split(")")[0])
    with pytest.raises(ProcessLookupError):  # ended by its PID
        os.kill(pid, 0)


def test_the_terminating_task_table_compares_held_and_simulated_on_episodes(capsys):
    # ~0.2 s per method: long enough a horizon (rate x seconds / N, at least 10) that
    # some untrained episodes end on any machine; at 0.02 s a quick calibration could
    # give 10 steps, which every episode survives
    out = throughput.ended_table([8], 1, repeats=1, seconds=0.2)
    assert [(r["task"], r["n"], r["lanes"]) for r in out] == [
        ("inverted-pendulum-bench", 8, 1), ("hopper", 8, 1)]
    for row in out:
        # untrained episodes end at different steps, so part of the batch stood still
        assert 0 < row["running_share"] < 1
        assert len(row["held/simulated"]) == 1 and row["held/simulated"][0] > 0
    printed = capsys.readouterr().out
    assert "| hopper |" in printed and "held / simulated on" in printed


def test_the_lanes_table_compares_turns_with_interleaving(capsys, monkeypatch):
    import mjrl.lanes
    from mjrl import rollout

    seen = []  # the schedule each sample ran with
    sample = rollout.sample

    def recording(*args, **kwargs):
        seen.append(mjrl.lanes.TAKE_TURNS)
        return sample(*args, **kwargs)

    monkeypatch.setattr(throughput, "sample", recording)
    out = throughput.turns_table([64, 128], 2, repeats=1, seconds=0.02)
    assert [(r["task"], r["n"], r["lanes"]) for r in out] == [
        ("half-cheetah", 64, 2), ("half-cheetah", 128, 2), ("inverted-pendulum-bench", 64, 2)]
    for row in out:
        assert len(row["turns/interleaved"]) == 1 and row["turns/interleaved"][0] > 0
    assert True in seen and False in seen and mjrl.lanes.TAKE_TURNS is True
    assert "turns / interleaved" in capsys.readouterr().out
    assert throughput.turns_table([64], 1, repeats=1, seconds=0.02) == []


def test_gymnasiums_half_cheetah_warns_once_per_vector_env(capfd, tmp_path, monkeypatch,
                                                           mujoco_own_log):
    """gymnasium's half_cheetah.xml has settotalmass, which MuJoCo 4 warns about for
    every compiled model: the benchmark shows it for its first env only."""
    import mujoco

    monkeypatch.chdir(tmp_path)  # MuJoCo's log file of that one warning
    before = mujoco.MjLogConfig.get()
    env = throughput.GymSync(throughput.bench_task("half-cheetah"), "HalfCheetah-v5", 3, 0.01)
    env.close()
    out = capfd.readouterr()
    assert (out.out + out.err).count("settotalmass") == 1
    after = mujoco.MjLogConfig.get()  # the log settings are restored
    assert (after.logto_console, after.logto_file) == (before.logto_console, before.logto_file)


def test_update_cost_times_the_npg_step_and_the_fit(capsys):
    import update_cost

    out = update_cost.main(["--task", "hopper", "--repeats", "1", "--threads", "1"])
    assert len(out["npg"]) == len(out["fit"]) == 1 and out["npg"][0] > 0
    assert "(slots)" in capsys.readouterr().out


def test_profile_sampling_reports_the_batch_and_its_functions(capsys):
    """bench/profile_sampling.py profiles one batch of the task's tuned defaults: the
    batch it sampled and the functions by their own time; an unknown task is one line."""
    import profile_sampling

    assert profile_sampling.main(["--task", "pendulum-swingup", "--top", "3"]) == 0
    out = capsys.readouterr().out
    assert "pendulum-swingup: sampling episodes" in out and "env steps" in out
    assert "tottime" in out
    assert user_error_exit("profile_sampling", profile_sampling.main, ["--task", "nope"]) == 2
    assert "unknown task 'nope'" in capsys.readouterr().err


def test_profile_sampling_times_batches_in_cpu_microseconds_per_env_step(capsys):
    """--cpu-time R samples R batches of --batch-episodes slots and prints each one's
    CPU microseconds per env step; a negative count is a usage error."""
    import profile_sampling

    assert profile_sampling.main(["--task", "hopper", "--batch-episodes", "2",
                                  "--cpu-time", "2"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "CPU us per env step" in ln]
    assert len(lines) == 2 and lines[0].startswith("hopper: batch 1, ")
    assert "2000 env steps" in lines[0]  # 2 slots x 1000 steps
    assert float(lines[1].split(": ")[-1].split()[0]) > 0
    with pytest.raises(SystemExit) as exc:
        profile_sampling.main(["--cpu-time", "-1"])
    assert exc.value.code == 2


def test_physics_fingerprint_repeats_and_tells_trajectories_apart(capsys):
    """bench/physics_fingerprint.py: one digest per model, equal on a repeat (the run is
    seeded), different for a different trajectory (more steps); --steps 0 is a usage
    error."""
    import physics_fingerprint as pf

    model = pf.TASKS / "hopper.xml"
    assert pf.fingerprint(model, 20) == pf.fingerprint(model, 20)
    assert pf.fingerprint(model, 20)[0] != pf.fingerprint(model, 21)[0]
    assert pf.main(["--steps", "5"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [r.split()[0] for r in rows] == pf.MODELS
    with pytest.raises(SystemExit) as exc:
        pf.main(["--steps", "0"])
    assert exc.value.code == 2
