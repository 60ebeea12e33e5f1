"""Sampling throughput: mjrl's BatchSim sampler against its peers and the physics limit.

Measured in one run, on the same model, frame skip and policy network (mjrl's
Gaussian MLP, 2 x 64 tanh, one torch thread), in env steps per second (one env
step = one control step, all frame-skip substeps included):

1. mjrl: ``sample(policy, BatchSim(task, N, nthread=T))``, the sampler that
   ``mjrl train`` uses (rollout engine; the batch engine is shown too);
2. gymnasium's ``SyncVectorEnv`` of N copies of the matching gymnasium env
   with the same policy in the loop, as a CleanRL or SB3 user samples today;
3. EnvPool's synchronous C++ env (N envs, batch size N, T threads), if the
   optional ``bench`` extra is installed (``pip install -e ".[bench]"``);
4. the physics limit: the single-thread rate of the bare model stepped
   natively (one MjData, no Python in the loop), times T, on mjrl's own
   workload (the episodes mjrl just sampled, replayed open loop); and, for
   comparison, on one long random-action episode.

For a task that terminates (the cart-pole, ant, humanoid) mjrl keeps every slot
busy, as ``mjrl train`` does by default (`mjrl.slots`: an ended episode is
replaced at the next step), since gymnasium and EnvPool reset theirs too; its
physics limit is then the long random-action episode's.

With one competing busy process (``--no-competitor`` skips it): half-cheetah,
mjrl (lanes on thread pools), the former lanes pinned to one thread each and
EnvPool, measured quiet and then beside a ``python -c 'while True: pass'``
process that the benchmark starts and ends by its PID.

Timings on a shared machine are noisy, so every repeat runs all methods back to
back (in a rotating order) and the ratios are taken within a repeat; the table
shows the median and the [min, max] over repeats.

Tasks: ``half-cheetah`` (gymnasium HalfCheetah-v5: half_cheetah.xml, frame
skip 5, obs = qpos[1:], qvel), ``cartpole`` (gymnasium InvertedPendulum-v5:
inverted_pendulum.xml, frame skip 2, obs = qpos, qvel), ``ant`` and
``humanoid`` (the Ant-v5 and Humanoid-v5 mirrors: frame skip 5, RK4, floor
contacts; their observations and contact costs read ``cfrc_ext`` and, for the
humanoid, ``cinert``, ``cvel`` and ``qfrc_actuator``, computed after every
control step, so the mjrl rows include that cost, while the physics limits
replay the bare model). If the registry has a ``half-cheetah`` task with the
same model (the gymnasium mirror), it is used.

dm_control suite table (``--dmc-tasks``, default cheetah-run, walker-walk and
humanoid-walk): the mirror ``dmc-<domain>-<task>`` sampled by mjrl against
EnvPool's C++ task (CheetahRun-v1, WalkerWalk-v1, HumanoidWalk-v1) and against
mjrl's ``dmc:<domain>-<task>`` adapter (N dm_control environments stepped in
Python), the policy in the loop on the suite's observation for all three, each
running whole 1000-step episodes (the suite's cheetah settles for 200 physics
steps at every reset, so the episode length matters to the rate).

    python bench/throughput.py                 # a few minutes on 2 cores
    python bench/throughput.py --quick         # a minute or two
    mjrl bench throughput --repeats 5 --json out.json
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import torch
from mujoco import rollout as mj_rollout

import mjrl.lanes
import mjrl.sim
from mjrl import registry
from mjrl.errors import user_error_exit
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianMLP
from mjrl.rollout import sample
from mjrl.rundir import mujoco_log
from mjrl.seeding import SlotSeeds
from mjrl.sim import BatchSim, available_cores, make_sim
from mjrl.slots import sample_slots
from mjrl.task import State, Task

GYM_ASSETS = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"
# mjrl / peer at N >= 64, per task (issue 25: at least 1.3x EnvPool on Ant and Humanoid)
TARGETS = {"half-cheetah": {"gymnasium": 3.5, "envpool": 1.15, "limit": 0.85},
           "ant": {"envpool": 1.3}, "humanoid": {"envpool": 1.3}}


class InvertedPendulumBench(Task):
    """gymnasium InvertedPendulum-v5 (a cart-pole) as an mjrl task."""

    name = "inverted-pendulum-bench"
    xml = str(GYM_ASSETS / "inverted_pendulum.xml")
    horizon = 1000
    frame_skip = 2
    discount = 0.99
    description = "gymnasium InvertedPendulum-v5 model, obs and cost (cost = -reward)"

    def initial_state(self, rng: np.random.Generator, n: int):
        m = self.model
        return (m.qpos0 + rng.uniform(-0.01, 0.01, (n, m.nq)),
                rng.uniform(-0.01, 0.01, (n, m.nv)))

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos, state.qvel], axis=1)

    def cost(self, state, action) -> np.ndarray:
        return -np.ones(state.n)

    def terminal(self, state: State) -> np.ndarray:
        return np.abs(state.qpos[:, 1]) > 0.2


# benchmark name -> (mjrl task: a registry name or a local Task class, gymnasium/EnvPool id).
# gymnasium has no MuJoCo cart-pole swing-up, so cart-pole compares on InvertedPendulum-v5.
TASKS = {
    "half-cheetah": ("half-cheetah", "HalfCheetah-v5"),  # the built-in HalfCheetah-v5 mirror
    "cartpole": (InvertedPendulumBench, "InvertedPendulum-v5"),
    "ant": ("ant", "Ant-v5"),  # the Ant-v5 mirror
    "humanoid": ("humanoid", "Humanoid-v5"),  # the Humanoid-v5 mirror
}


def bench_task(kind: str) -> Task:
    """The mjrl task for benchmark ``kind``."""
    task, _ = TASKS[kind]
    return registry.make(task) if isinstance(task, str) else task()


def make_policy(task: Task, seed: int = 0) -> GaussianMLP:
    torch.manual_seed(seed)
    return GaussianMLP(task.obs_dim, task.act_dim, hidden=(64, 64), activation="tanh")


# --- the methods: each returns env steps per second ------------------------------------


class SimulateEnded(BatchSim):
    """A BatchSim that ignores the sampler's ``hold``: episodes that ended are
    simulated on to the end of the batch, as before mjrl held them still."""

    def step(self, action, copy=True, hold=None):
        return super().step(action, copy)


class Interleaving:
    """Makes a sampler's lanes interleave their Python instead of taking turns
    (`mjrl.lanes.Turn`), for the turns table."""

    def __init__(self, sampler):
        self.sampler = sampler

    def run(self) -> float:
        mjrl.lanes.TAKE_TURNS = False
        try:
            return self.sampler.run()
        finally:
            mjrl.lanes.TAKE_TURNS = True

    def close(self):
        self.sampler.close()


class PinnedLanes(BatchSim):
    """A BatchSim whose lanes each step on one thread of their own (the design before
    lanes got thread pools of the parent's size), for the competitor table."""

    def lane_sims(self):
        if self._lane_sims is None:
            edges = mjrl.sim.lane_edges(self.n, self.lanes)
            self._lane_sims = [(lo, hi, BatchSim(self.task, hi - lo, nthread=1,
                                                 engine=self.engine, lanes=1))
                               for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
        return self._lane_sims


class MjrlSampler:
    """mjrl's sampler as training runs it: whole episodes, or (``sampling="slots"``,
    the default of training for a task that terminates) every slot kept busy, an
    ended episode replaced at once, as EnvPool and gymnasium auto-reset."""

    def __init__(self, task, n, threads, engine="rollout", seconds=1.0, sim_cls=BatchSim,
                 sampling="auto"):
        self.task, self.n = task, n
        if sampling == "auto":
            sampling = "slots" if task.terminates else "episodes"
        self.sampling = sampling
        self.sim = sim_cls(task, n, nthread=threads, engine=engine)
        self.policy = make_policy(task)
        self.norm = ObsNormalizer(task.obs_dim)
        self.gen = torch.Generator().manual_seed(0)
        self.seed = 0
        self.horizon = 10
        rate = self.run(warmup=True)
        self.horizon = int(np.clip(rate * seconds / n, 10, 1000))
        self.run()  # a workload of the measured size for WorkloadLimit

    def run(self, warmup=False) -> float:
        self.seed += 1
        t = time.perf_counter()
        if self.sampling == "slots":
            traj = sample_slots(self.policy, self.sim, self.norm,
                                SlotSeeds(0, self.seed, 0, self.n), self.horizon)
        else:
            traj = sample(self.policy, self.sim, self.norm, np.random.default_rng(self.seed),
                          self.gen, horizon=self.horizon)
        dt = time.perf_counter() - t
        self.diverged = int(traj.diverged.sum())
        self.last = (self.seed, traj.act.numpy())  # the workload, for WorkloadLimit
        # the env steps the episodes ran: with terminations (InvertedPendulum) the
        # sampler stops once every episode has ended, and the steps after an
        # episode's end are not env steps (gymnasium and EnvPool reset and go on)
        self.env_steps = int(traj.mask.sum())
        # the episode steps a sampler that simulates ended episodes on would step: the
        # loop runs until the longest episode ends
        self.simulated = int(traj.mask.sum(0).max()) * self.n
        return self.env_steps / dt

    def close(self):
        self.sim.close()


def _policy_actions(policy, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return policy.act(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy()


class _PolicyInTheLoop:
    """A vector env stepped with the policy's actions; subclasses set ``env``, ``n``,
    ``policy`` and ``obs`` and call `_calibrate`."""

    def _calibrate(self, seconds: float) -> None:
        self.steps = 5
        rate = self.run()
        self.steps = int(np.clip(rate * seconds / self.n, 5, 100000))

    def _actions(self, obs) -> np.ndarray:
        return _policy_actions(self.policy, obs)

    def run(self) -> float:
        t = time.perf_counter()
        obs = self.obs
        for _ in range(self.steps):
            obs, _, _, _, _ = self.env.step(self._actions(obs))
        self.obs = obs
        return self.n * self.steps / (time.perf_counter() - t)

    def close(self):
        self.env.close()


class GymSync(_PolicyInTheLoop):
    """gymnasium SyncVectorEnv, the policy in the loop."""

    def __init__(self, task, gym_id, n, seconds=1.0):
        import gymnasium as gym

        self.n = n
        # gymnasium's half_cheetah.xml uses settotalmass, which MuJoCo 4 deprecates
        # with a warning per compiled model: shown for the first env only
        envs = [gym.make(gym_id)]
        with mujoco_log(None):
            envs += [gym.make(gym_id) for _ in range(n - 1)]
        self.env = gym.vector.SyncVectorEnv([lambda env=env: env for env in envs])
        self.policy = make_policy(task)
        self.obs, _ = self.env.reset(seed=0)
        self._calibrate(seconds)

    def _actions(self, obs) -> np.ndarray:
        return _policy_actions(self.policy, obs).astype(np.float64)


def envpool_status() -> tuple[bool, str]:
    try:
        import envpool
    except Exception as exc:  # ImportError, or a broken binary wheel
        return False, f"not importable: {type(exc).__name__}: {' '.join(str(exc).split())}"
    return True, f"EnvPool {getattr(envpool, '__version__', '?')}"


class EnvPoolSync(_PolicyInTheLoop):
    """EnvPool's synchronous mode (batch_size = num_envs), the policy in the loop."""

    def __init__(self, task, gym_id, n, threads, seconds=1.0):
        import envpool

        self.n = n
        self.env = envpool.make(gym_id, env_type="gymnasium", num_envs=n, batch_size=n,
                                num_threads=threads, seed=0)
        self.policy = make_policy(task)
        self.obs, _ = self.env.reset()
        self._calibrate(seconds)


class PhysicsLimit:
    """Single-thread native stepping of the bare model: one MjData, actions held.

    ``mujoco.rollout`` on the calling thread runs mj_step in C with no Python in
    the loop; actions are drawn like the policy's initial ones (N(0, e^-0.5)),
    and the state starts from the task's initial distribution.
    """

    def __init__(self, task, seconds=1.0):
        self.task = task
        self.data = mujoco.MjData(task.model)
        self.rng = np.random.default_rng(0)
        self.steps = 20
        rate = self.run()
        self.steps = int(np.clip(rate * seconds, 20, 10**6))

    def run(self) -> float:
        task, m = self.task, self.task.model
        H = self.steps
        state = task.initial_batch(self.rng, 1)
        act = self.rng.normal(0.0, np.exp(-0.5), (1, H, m.nu))
        return _native_rate(task, self.data, state, act)

    def close(self):
        pass


def _native_rate(task, data, state, act: np.ndarray, threads: int = 1) -> float:
    """Env steps per second of native stepping: the n episodes starting at ``state``
    ([n]), each holding action ``act[i, h]`` ([n, H, nu]) for the frame skip; one
    ``MjData`` on the calling thread, or ``threads`` of them on rollout's pool (one
    episode per work item)."""
    m, fs = task.model, task.frame_skip
    n, H = act.shape[0], act.shape[1]
    nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    x0 = np.zeros((n, nstate))
    x0[:, 1:1 + m.nq], x0[:, 1 + m.nq:1 + m.nq + m.nv] = state.qpos, state.qvel
    control = np.repeat(np.asarray(act, dtype=np.float64), fs, axis=1)
    out = np.zeros((n, H * fs, nstate))
    sensor = np.zeros((n, H * fs, m.nsensordata))
    datas = [data] if threads <= 1 else [mujoco.MjData(m) for _ in range(threads)]
    with mj_rollout.Rollout(nthread=0 if threads <= 1 else threads) as pool:
        t = time.perf_counter()
        pool.rollout([m] * n, datas, x0, control, skip_checks=True, nstep=H * fs,
                     state=out, sensordata=sensor, chunk_size=1)
        dt = time.perf_counter() - t
    return n * H / dt


class WorkloadLimit:
    """The physics limit of the sampler's own workload: mjrl's last sample
    (the same N initial states and the N x H actions it took) replayed open
    loop by native single-thread stepping, one MjData, no Python in the loop.

    mj_step's cost depends on the states visited (contacts), so this is the
    like-for-like limit for the mjrl rows; `PhysicsLimit` steps one long
    random-action episode instead.
    """

    def __init__(self, sampler: MjrlSampler, threads: int = 1):
        self.sampler, self.threads = sampler, threads
        self.data = mujoco.MjData(sampler.task.model)

    def run(self) -> float:
        task = self.sampler.task
        seed, act = self.sampler.last
        state = task.initial_batch(np.random.default_rng(seed), act.shape[1])  # as sim.reset
        return _native_rate(task, self.data, state, act.transpose(1, 0, 2), self.threads)

    def close(self):
        pass


# --- measurement ---------------------------------------------------------------------


def interleaved(methods: dict, repeats: int, cpu: dict | None = None) -> dict[str, list[float]]:
    """Run every method once per repeat, rotating the order; rates per method.

    ``cpu`` (if given) collects the process CPU time (all threads) per env step,
    in microseconds: a measure of work done that shared cores disturb less.
    """
    names = list(methods)
    rates = {k: [] for k in names}
    for r in range(repeats):
        order = names[r % len(names):] + names[:r % len(names)]
        for k in order:
            gc.collect()
            c0, t0 = time.process_time(), time.perf_counter()
            rate = methods[k].run()
            steps = rate * (time.perf_counter() - t0)
            rates[k].append(rate)
            if cpu is not None:
                cpu.setdefault(k, []).append((time.process_time() - c0) / steps * 1e6)
    return rates


def spread(values) -> tuple[float, float, float]:
    v = np.asarray(values, dtype=float)
    return float(np.median(v)), float(v.min()), float(v.max())


def fmt_rate(values) -> str:
    med, lo, hi = spread(values)
    return f"{med:>10,.0f}  [{lo:,.0f} .. {hi:,.0f}]"


def fmt_ratio(values) -> str:
    med, lo, hi = spread(values)
    return f"{med:5.2f}  [{lo:.2f} .. {hi:.2f}]"


def main_table(kind: str, n: int, threads: int, repeats: int, seconds: float,
               engines: bool, envpool_ok: bool, envpool_msg: str) -> dict:
    task = bench_task(kind)
    _, gym_id = TASKS[kind]
    methods = {"mjrl": MjrlSampler(task, n, threads, "rollout", seconds)}
    if engines:
        methods["mjrl (batch engine)"] = MjrlSampler(task, n, threads, "batch", seconds)
    methods["gymnasium"] = GymSync(task, gym_id, n, seconds)
    if envpool_ok:
        methods["envpool"] = EnvPoolSync(task, gym_id, n, threads, seconds)
    slots = methods["mjrl"].sampling == "slots"
    if not slots:  # slots restart episodes: no one open-loop workload to replay
        methods["limit"] = WorkloadLimit(methods["mjrl"])
    methods["limit (long episode)"] = PhysicsLimit(task, seconds)
    if threads > 1 and not slots:  # what the threads deliver natively: the real ceiling
        methods["native threads"] = WorkloadLimit(methods["mjrl"], threads)
    cpu = {}
    try:
        rates = interleaved(methods, repeats, cpu)
    finally:
        for m in methods.values():
            m.close()
    for k in ("limit", "limit (long episode)"):
        if k in rates:
            rates[k] = [r * threads for r in rates[k]]
    ratios = {}
    for peer in ("gymnasium", "envpool", "limit", "limit (long episode)", "native threads"):
        if peer in rates:
            ratios[peer] = [a / b for a, b in zip(rates["mjrl"], rates[peer], strict=True)]
            if "mjrl (batch engine)" in rates:
                ratios[peer + " (batch engine)"] = [
                    a / b for a, b in zip(rates["mjrl (batch engine)"], rates[peer], strict=True)]
    mode = ", every slot kept busy" if slots else ""
    labels = {
        "mjrl": f"mjrl BatchSim sampler, rollout engine ({threads} threads{mode})",
        "mjrl (batch engine)": f"mjrl BatchSim sampler, batch engine ({threads} threads{mode})",
        "gymnasium": f"gymnasium {gymnasium.__version__} SyncVectorEnv {gym_id} (1 thread)",
        "envpool": f"{envpool_msg} {gym_id} sync ({threads} threads)",
        "limit": f"physics limit: mjrl's episodes replayed by 1-thread native mj_step "
                 f"x {threads}",
        "limit (long episode)": f"physics limit (one long random-action episode, 1-thread "
                                f"native mj_step) x {threads}",
        "native threads": f"mjrl's episodes replayed natively on {threads} threads (rollout's "
                          f"pool, no Python in the loop)",
    }
    print(f"\n## {kind}: {task.name} ({Path(str(task.xml)).name}, frame skip {task.frame_skip}), "
          f"N = {n}, {threads} threads, {repeats} repeats of ~{seconds:g} s per method\n")
    print("| method | env steps/s median [min .. max] | CPU us per env step (median) |")
    print("|---|---|---|")
    for k, v in rates.items():
        print(f"| {labels[k]} | {fmt_rate(v)} | {np.median(cpu[k]):.1f} |")
    if not envpool_ok:
        print(f"| EnvPool {gym_id} | n/a: {envpool_msg} | - |")
    print("\n| ratio | median [min .. max] | target |\n|---|---|---|")
    for k, v in ratios.items():
        engine = " (batch engine)" if "batch engine" in k else ""
        peer = k.replace(" (batch engine)", "")
        target = TARGETS.get(kind, {}).get(peer) if n >= 64 else None
        med = spread(v)[0]
        verdict = "-" if target is None else f">= {target} {'met' if med >= target else 'NOT met'}"
        print(f"| mjrl{engine} / {peer} | {fmt_ratio(v)} | {verdict} |")
    if not envpool_ok:
        print(f"| mjrl / envpool | n/a: {envpool_msg} | - |")
    limit = "limit (long episode)" if slots else "limit"
    eff = ", ".join(f"{k} {np.median(cpu[limit]) / np.median(cpu[k]):.2f}"
                    for k in cpu if not k.startswith("limit"))
    print(f"\nCPU efficiency ({limit} CPU time / method CPU time per env step; 1 = no "
          f"overhead over bare mj_step): {eff}")
    if slots:
        print("\nmjrl keeps every slot busy here (an ended episode is replaced at the next "
              "step, `mjrl.slots`), as gymnasium and EnvPool reset theirs; the env steps "
              "counted are the steps of running episodes.")
    return {"task": kind, "n": n, "threads": threads, "rates": rates, "ratios": ratios,
            "cpu_us_per_step": cpu, "sampling": methods["mjrl"].sampling,
            "limit_workload": None if slots else {
                "seed": methods["mjrl"].last[0],
                "horizon": int(methods["mjrl"].last[1].shape[0]),
                "episodes": int(methods["mjrl"].last[1].shape[1])}}


def scaling_table(ns, threads_list, repeats, seconds, envpool_ok) -> list[dict]:
    task = bench_task("half-cheetah")
    gym_id = TASKS["half-cheetah"][1]
    rows = []
    print(f"\n## scaling: half-cheetah, mjrl sampler (rollout engine) vs the physics limit "
          f"and EnvPool, {repeats} repeats of ~{seconds:g} s\n")
    head = "| N | threads | mjrl env steps/s | mjrl / limit | mjrl CPU efficiency |"
    head += " EnvPool env steps/s | mjrl / EnvPool |" if envpool_ok else ""
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for n in ns:
        for t in threads_list:
            sampler = MjrlSampler(task, n, t, "rollout", seconds)
            methods = {"mjrl": sampler, "limit": WorkloadLimit(sampler)}
            if envpool_ok:
                methods["envpool"] = EnvPoolSync(task, gym_id, n, t, seconds)
            cpu = {}
            try:
                rates = interleaved(methods, repeats, cpu)
            finally:
                for k, m in methods.items():
                    if k != "limit":
                        m.close()
            lim = [r * t for r in rates["limit"]]
            row = {"n": n, "threads": t, "mjrl": rates["mjrl"], "limit": lim,
                   "mjrl/limit": [a / b for a, b in zip(rates["mjrl"], lim, strict=True)],
                   "cpu_us_per_step": cpu}
            eff = np.median(cpu["limit"]) / np.median(cpu["mjrl"])
            line = (f"| {n} | {t} | {fmt_rate(rates['mjrl'])} | {fmt_ratio(row['mjrl/limit'])} "
                    f"| {eff:.2f} |")
            if envpool_ok:
                row["envpool"] = rates["envpool"]
                row["mjrl/envpool"] = [a / b for a, b in
                                       zip(rates["mjrl"], rates["envpool"], strict=True)]
                line += f" {fmt_rate(rates['envpool'])} | {fmt_ratio(row['mjrl/envpool'])} |"
            print(line, flush=True)
            rows.append(row)
    return rows


def _paired(methods: dict, repeats: int) -> tuple[dict, list[float]]:
    """Two samplers measured interleaved, then closed: their rates and, per repeat,
    the first's rate over the second's."""
    try:
        rates = interleaved(methods, repeats)
    finally:
        for m in methods.values():
            m.close()
    first, second = rates.values()
    return rates, [a / b for a, b in zip(first, second, strict=True)]


def ended_table(ns, threads: int, repeats: int, seconds: float) -> list[dict]:
    """Terminating tasks: the sampler holding ended episodes still against simulating
    them to the end of the batch. The untrained policy's episodes end early and at
    different steps, as in the first iterations of training. N = 32 is hopper's and
    walker2d's training batch (one lane on the thread pool); N = 64 runs two lanes."""
    print(f"\n## terminating tasks: ended episodes held still vs simulated on, mjrl sampler "
          f"(rollout engine), untrained policy, {threads} threads, {repeats} repeats "
          f"of ~{seconds:g} s\n")
    print("| task | N | lanes | running share of the simulated-on episode steps | held env "
          "steps/s | simulated-on env steps/s | held / simulated on |\n"
          "|---|---|---|---|---|---|---|")
    rows = []
    for task in (bench_task("cartpole"), registry.make("hopper")):
        for n in ns:
            methods = {"held": MjrlSampler(task, n, threads, "rollout", seconds,
                                           sampling="episodes"),
                       "simulated on": MjrlSampler(task, n, threads, "rollout", seconds,
                                                   sim_cls=SimulateEnded, sampling="episodes")}
            rates, ratio = _paired(methods, repeats)
            share = methods["held"].env_steps / methods["held"].simulated
            lanes = methods["held"].sim.lanes
            print(f"| {task.name} | {n} | {lanes} | {share:.2f} | {fmt_rate(rates['held'])} | "
                  f"{fmt_rate(rates['simulated on'])} | {fmt_ratio(ratio)} |")
            rows.append({"task": task.name, "n": n, "lanes": lanes, "running_share": share,
                         "rates": rates, "held/simulated": ratio})
    return rows


@contextlib.contextmanager
def competing_process():
    """One busy process (``python -c 'while True: pass'``, at this process's nice) on
    the machine meanwhile, ended by its PID afterwards; yields the PID."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield proc.pid
    finally:
        proc.kill()
        proc.wait()


def competitor_table(n: int, threads: int, repeats: int, seconds: float, envpool_ok: bool,
                     envpool_msg: str) -> dict:
    """Robustness under load: half-cheetah, mjrl's sampler (lanes on thread pools of the
    parent's size, the default), the former lanes pinned to one thread each, and
    EnvPool, measured interleaved without and then with one competing busy process."""
    task = bench_task("half-cheetah")
    gym_id = TASKS["half-cheetah"][1]
    print(f"\n## with one competing busy process: half-cheetah, N = {n}, {threads} threads, "
          f"{repeats} repeats of ~{seconds:g} s per method, quiet then with the competitor\n")
    methods = {"mjrl": MjrlSampler(task, n, threads, "rollout", seconds),
               "mjrl, lanes pinned to one thread": MjrlSampler(task, n, threads, "rollout",
                                                               seconds, sim_cls=PinnedLanes)}
    if envpool_ok:
        methods["envpool"] = EnvPoolSync(task, gym_id, n, threads, seconds)
    lanes = methods["mjrl"].sim.lanes
    try:
        quiet = interleaved(methods, repeats)
        with competing_process() as pid:
            busy = interleaved(methods, repeats)
    finally:
        for m in methods.values():
            m.close()
    print(f"(mjrl: {lanes} lane(s); the competitor was PID {pid})\n")
    print("| method | quiet env steps/s | with the competitor | with / quiet |\n"
          "|---|---|---|---|")
    for k in methods:
        ratio = [b / q for b, q in zip(busy[k], quiet[k], strict=True)]
        print(f"| {k} | {fmt_rate(quiet[k])} | {fmt_rate(busy[k])} | {fmt_ratio(ratio)} |")
    out = {"n": n, "threads": threads, "lanes": lanes, "quiet": quiet, "busy": busy}
    if envpool_ok:
        print("\n| ratio | quiet | with the competitor | target |\n|---|---|---|---|")
        for k in (m for m in methods if m != "envpool"):
            rq = [a / b for a, b in zip(quiet[k], quiet["envpool"], strict=True)]
            rb = [a / b for a, b in zip(busy[k], busy["envpool"], strict=True)]
            target = "-"
            if k == "mjrl":
                target = f">= 1.0 {'met' if spread(rb)[0] >= 1.0 else 'NOT met'}"
            print(f"| {k} / envpool | {fmt_ratio(rq)} | {fmt_ratio(rb)} | {target} |")
            out[f"{k}/envpool"] = {"quiet": rq, "busy": rb}
    else:
        print(f"\nEnvPool: n/a: {envpool_msg}")
    return out


def turns_table(ns, threads: int, repeats: int, seconds: float) -> list[dict]:
    """Lanes taking turns at Python (the default) against interleaving it: the same
    episodes, another schedule. Needs two or more lanes, so threads >= 2 and
    N >= 64. half-cheetah at every N of ``ns``, the cart-pole at the first."""
    print(f"\n## lanes: taking turns at Python vs interleaving it, mjrl sampler (rollout "
          f"engine), {threads} threads, {repeats} repeats of ~{seconds:g} s\n")
    if threads < 2:
        print("(skipped: one thread samples in one lane)")
        return []
    print("| task | N | lanes | turns env steps/s | interleaved env steps/s | "
          "turns / interleaved |\n|---|---|---|---|---|---|")
    rows = []
    for kind, kind_ns in (("half-cheetah", ns), ("cartpole", ns[:1])):
        task = bench_task(kind)
        for n in kind_ns:
            methods = {"turns": MjrlSampler(task, n, threads, "rollout", seconds),
                       "interleaved": Interleaving(
                           MjrlSampler(task, n, threads, "rollout", seconds))}
            rates, ratio = _paired(methods, repeats)
            lanes = methods["turns"].sim.lanes
            print(f"| {task.name} | {n} | {lanes} | {fmt_rate(rates['turns'])} | "
                  f"{fmt_rate(rates['interleaved'])} | {fmt_ratio(ratio)} |")
            rows.append({"task": task.name, "n": n, "lanes": lanes, "rates": rates,
                         "turns/interleaved": ratio})
    return rows


# --- dm_control suite tasks: the mirrors against EnvPool and the dmc: adapter -----------

# benchmark name -> (mjrl mirror, mjrl adapter of the genuine suite task, EnvPool id)
DMC_TASKS = {
    "cheetah-run": ("dmc-cheetah-run", "dmc:cheetah-run", "CheetahRun-v1"),
    "walker-walk": ("dmc-walker-walk", "dmc:walker-walk", "WalkerWalk-v1"),
    "humanoid-walk": ("dmc-humanoid-walk", "dmc:humanoid-walk", "HumanoidWalk-v1"),
}
DMC_TARGETS = {"envpool": 1.3}


class EpisodeSampler(MjrlSampler):
    """`sample` over whole episodes of ``horizon`` steps on the task's own simulator
    (`mjrl.sim.make_sim`: `BatchSim` for a mirror, `mjrl.adapters.EnvSim` of N genuine
    environments stepped in Python for an adapter). A reset's cost is then counted
    once per episode, as EnvPool's auto-reset counts it: the suite's cheetah settles
    for 200 physics steps at every reset, which a short calibrated horizon would
    charge many times over. ``workload``: run once more, for `WorkloadLimit`."""

    sampling = "episodes"

    def __init__(self, task, n, threads, horizon, workload=True):
        self.task, self.n = task, n
        with _absl_warnings_off():  # the suite's cheetah.xml warns at every load
            self.sim = make_sim(task, n, nthread=threads)
        self.policy = make_policy(task)
        self.norm = ObsNormalizer(task.obs_dim)
        self.gen = torch.Generator().manual_seed(0)
        self.seed, self.horizon = 0, min(10, horizon)
        self.run(warmup=True)
        self.horizon = horizon
        if workload:
            self.run()


@contextlib.contextmanager
def _absl_warnings_off():
    """dm_control logs MuJoCo's warnings through absl: off while its envs are made."""
    from absl import logging as absl_logging

    level = absl_logging.get_verbosity()
    absl_logging.set_verbosity(absl_logging.ERROR)
    try:
        yield
    finally:
        absl_logging.set_verbosity(level)


class EnvPoolDmc(_PolicyInTheLoop):
    """EnvPool's synchronous dm_control task, its dict observation flattened in the
    suite's order (EnvPool's HumanoidWalk-v1 adds ``position``, which the suite's
    humanoid walk does not observe; it is left out so the policy is the same). Each
    run steps ``steps`` times: with the time limit's 1000, one episode per env and
    its auto-reset, as an `EpisodeSampler` run samples one episode and its reset."""

    def __init__(self, task, envpool_id, keys, n, threads, steps):
        import envpool

        self.n, self.keys = n, keys
        self.env = envpool.make(envpool_id, env_type="gymnasium", num_envs=n, batch_size=n,
                                num_threads=threads, seed=0)
        self.policy = make_policy(task)
        self.obs = self._flat(self.env.reset()[0])
        self.steps = 10
        self.run()  # warm up
        self.steps = steps

    def _flat(self, obs) -> np.ndarray:
        return np.concatenate([np.asarray(obs[k]).reshape(self.n, -1) for k in self.keys],
                              axis=1)

    def run(self) -> float:
        t = time.perf_counter()
        obs = self.obs
        for _ in range(self.steps):
            out, _, _, _, _ = self.env.step(_policy_actions(self.policy, obs).astype(np.float64))
            obs = self._flat(out)
        self.obs = obs
        return self.n * self.steps / (time.perf_counter() - t)


def suite_observation_keys(adapter) -> list[str]:
    """The suite task's observation names, in its OrderedDict order."""
    env = adapter.new_env()
    keys = list(env.observation_spec())
    env.close()
    return keys


def dmc_table(kinds, n: int, threads: int, repeats: int, envpool_ok: bool, envpool_msg: str,
              horizon: int = 1000) -> list[dict]:
    """dm_control suite tasks: mjrl's mirror (BatchSim sampler) against EnvPool's C++
    task and mjrl's ``dmc:`` adapter of dm_control itself (the same policy network on
    the same observation), and the physics limit of the mirror's own episodes. Every
    method runs ``horizon`` steps per env and repeat (1000: one whole episode of the
    suite's time limit and its reset)."""
    print(f"\n## dm_control suite: the mirrors vs EnvPool and the dmc: adapter, N = {n}, "
          f"{threads} threads, {repeats} repeats of {horizon} steps per env and method\n")
    head = "| task | obs | mjrl env steps/s | dmc: adapter env steps/s | mjrl / adapter |"
    head += " EnvPool env steps/s | mjrl / EnvPool (target >= 1.3) |" if envpool_ok else ""
    head += " mjrl / limit |"
    print(head + "\n|" + "---|" * (head.count("|") - 1))
    rows = []
    for kind in kinds:
        mirror, adapter_name, envpool_id = DMC_TASKS[kind]
        task = registry.make(mirror)
        with _absl_warnings_off():
            adapter = registry.make(adapter_name)
            keys = suite_observation_keys(adapter)
        methods = {"mjrl": EpisodeSampler(task, n, threads, horizon),
                   "dmc adapter": EpisodeSampler(adapter, n, 1, horizon, workload=False)}
        if envpool_ok:
            methods["envpool"] = EnvPoolDmc(task, envpool_id, keys, n, threads, horizon)
        methods["limit"] = WorkloadLimit(methods["mjrl"])
        try:
            rates = interleaved(methods, repeats)
        finally:
            for m in methods.values():
                m.close()
        rates["limit"] = [r * threads for r in rates["limit"]]
        ratios = {peer: [a / b for a, b in zip(rates["mjrl"], rates[peer], strict=True)]
                  for peer in rates if peer != "mjrl"}
        line = (f"| {kind} | {task.obs_dim} | {fmt_rate(rates['mjrl'])} | "
                f"{fmt_rate(rates['dmc adapter'])} | {fmt_ratio(ratios['dmc adapter'])} |")
        if envpool_ok:
            med = spread(ratios["envpool"])[0]
            verdict = "met" if med >= DMC_TARGETS["envpool"] else "NOT met"
            line += (f" {fmt_rate(rates['envpool'])} | {fmt_ratio(ratios['envpool'])} "
                     f"{verdict} |")
        print(line + f" {fmt_ratio(ratios['limit'])} |")
        rows.append({"task": kind, "mirror": mirror, "envpool_id": envpool_id, "n": n,
                     "threads": threads, "rates": rates, "ratios": ratios})
    if not envpool_ok:
        print(f"\nEnvPool: n/a: {envpool_msg}")
    return rows


def memory_probe(n: int, horizon: int, threads: int) -> dict:
    """Peak resident memory of sampling n episodes of horizon steps, in a fresh process."""
    # VmHWM, the peak resident set of this process image: ru_maxrss would inherit
    # the parent's peak across fork + exec on Linux.
    code = (
        "import sys, time, json\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM'):\n"
        "            return int(line.split()[1]) / 1024\n"
        "sys.path.insert(0, %r)\n"
        "import numpy as np, torch\n"
        "from throughput import bench_task, make_policy\n"
        "from mjrl.normalizer import ObsNormalizer\n"
        "from mjrl.rollout import sample\n"
        "from mjrl.sim import BatchSim\n"
        "task = bench_task('half-cheetah'); pol = make_policy(task)\n"
        "sim = BatchSim(task, %d, nthread=%d)\n"
        "sample(pol, sim, ObsNormalizer(task.obs_dim), np.random.default_rng(0), horizon=2)\n"
        "base = hwm()\n"
        "t = time.perf_counter()\n"
        "tr = sample(pol, sim, ObsNormalizer(task.obs_dim), np.random.default_rng(1),"
        " horizon=%d, record_qpos=%s)\n"
        "dt = time.perf_counter() - t\n"
        "peak = hwm()\n"
        "nbytes = sum(v.numel() * v.element_size() for v in (tr.obs, tr.raw_obs, tr.act,"
        " tr.cost, tr.mask)) + tr.time.nbytes + (tr.qpos.nbytes if tr.qpos is not None else 0)\n"
        "print(json.dumps({'peak_mb': peak, 'before_mb': base, 'traj_mb': nbytes / 2**20,"
        " 'seconds': dt}))\n"
    )
    out = {}
    for record in (True, False):
        proc = subprocess.run([sys.executable, "-c", code % (str(Path(__file__).parent), n,
                                                              threads, horizon, record)],
                              capture_output=True, text=True, check=True)
        out["with qpos" if record else "without qpos"] = json.loads(proc.stdout.strip()
                                                                    .splitlines()[-1])
    print(f"\n## memory: sampling N = {n} episodes of H = {horizon} steps on half-cheetah "
          "(fresh process, peak resident set)\n")
    print("| Trajectories | peak RSS MB | RSS before sampling MB | trajectory arrays MB | "
          "seconds |\n|---|---|---|---|---|")
    for k, v in out.items():
        print(f"| {k} (record_qpos={'True' if k == 'with qpos' else 'False'}) | "
              f"{v['peak_mb']:.0f} | {v['before_mb']:.0f} | {v['traj_mb']:.1f} | "
              f"{v['seconds']:.1f} |")
    return out


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} logical CPUs ({available_cores()} available), "
            f"load average {load:.1f} at start; Python {platform.python_version()}, "
            f"mujoco {mujoco.__version__}, torch {torch.__version__}, numpy {np.__version__}, "
            f"gymnasium {gymnasium.__version__}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mjrl bench throughput", description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=64, help="episodes N for the main tables (64)")
    p.add_argument("--threads", type=int, default=None,
                   help="threads T for the main tables (default: the cores available)")
    p.add_argument("--repeats", type=int, default=3, help="interleaved repeats (3)")
    p.add_argument("--seconds", type=float, default=1.5, help="seconds per method per repeat")
    p.add_argument("--tasks", default="half-cheetah,cartpole,ant,humanoid",
                   help="main-table tasks")
    p.add_argument("--scaling-n", default="1,8,64,256,1024", help="N values of the scaling table")
    p.add_argument("--scaling-threads", default="1,2", help="thread counts of the scaling table")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling table")
    p.add_argument("--no-engines", action="store_true", help="skip the batch-engine rows")
    p.add_argument("--no-ended", action="store_true",
                   help="skip the terminating-task table (ended episodes held vs simulated on)")
    p.add_argument("--no-turns", action="store_true",
                   help="skip the lanes table (taking turns at Python vs interleaving it)")
    p.add_argument("--no-competitor", action="store_true",
                   help="skip the table with one competing busy process")
    p.add_argument("--dmc-tasks", default=",".join(DMC_TASKS),
                   help="dm_control table tasks (" + ", ".join(DMC_TASKS) + ")")
    p.add_argument("--no-dmc", action="store_true",
                   help="skip the dm_control table (mirrors vs EnvPool and the dmc: adapter)")
    p.add_argument("--memory", action="store_true",
                   help="also measure peak memory of N=256 x H=1000 half-cheetah sampling")
    p.add_argument("--quick", action="store_true",
                   help="1 repeat of 0.5 s, scaling over N = 8, 64, 256 only")
    p.add_argument("--json", help="write all rates and ratios to this JSON file")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="ray: training iterations, local vs Ray with 1 and T workers "
                   "(bench/ray_throughput.py; uses --n, --threads, --repeats, --quick, --json)")
    return p


def ray_main(args) -> int:
    """``--backend ray``: the local-vs-Ray table of bench/ray_throughput.py."""
    import runpy

    script = Path(__file__).with_name("ray_throughput.py")
    argv = ["--episodes", str(args.n), "--repeats", str(args.repeats)]
    argv += ["--workers", str(args.threads)] if args.threads else []
    argv += ["--quick"] if args.quick else []
    argv += ["--json", args.json] if args.json else []
    return runpy.run_path(str(script))["main"](argv)


def _checked(args) -> None:
    """Bad option values end the run before anything is measured."""
    unknown = [k for k in args.tasks.split(",") if k.strip() not in TASKS]
    if unknown:
        raise SystemExit(f"throughput: --tasks {args.tasks!r}: unknown task {unknown[0]!r}; "
                         f"the benchmark has {', '.join(TASKS)}")
    for flag, text in (("--scaling-n", args.scaling_n), ("--scaling-threads",
                                                         args.scaling_threads)):
        try:
            ok = all(int(v) >= 1 for v in text.split(","))
        except ValueError:
            ok = False
        if not ok:
            raise SystemExit(f"throughput: {flag} {text!r} is invalid: give integers >= 1 "
                             "like 1,8,64")
    unknown = [k for k in args.dmc_tasks.split(",") if k.strip() not in DMC_TASKS]
    if unknown and not args.no_dmc:
        raise SystemExit(f"throughput: --dmc-tasks {args.dmc_tasks!r}: unknown task "
                         f"{unknown[0]!r}; the dm_control table has {', '.join(DMC_TASKS)}")
    if args.n < 1 or (args.threads is not None and args.threads < 1) or args.repeats < 1 \
            or not args.seconds > 0:
        raise SystemExit("throughput: --n, --threads and --repeats must be at least 1 and "
                         "--seconds positive")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _checked(args)
    if args.backend == "ray":
        return ray_main(args)
    sys.stdout.reconfigure(line_buffering=True)  # tables appear as they are measured
    if args.quick:
        args.repeats, args.seconds, args.scaling_n = 1, 0.5, "8,64,256"
    threads = args.threads or available_cores()
    torch.set_num_threads(1)
    ok, msg = envpool_status()
    print(f"# mjrl sampling throughput\n\nmachine: {machine()}\n")
    print(f"command: {' '.join(['python bench/throughput.py', *(argv or sys.argv[1:])])}")
    if not ok:
        print(f"\nEnvPool: {msg} (install it with `pip install -e \".[bench]\"`)")
    result = {"machine": machine(), "tables": [], "scaling": None}
    for kind in args.tasks.split(","):
        result["tables"].append(main_table(kind.strip(), args.n, threads, args.repeats,
                                           args.seconds, not args.no_engines, ok, msg))
    if not args.no_scaling:
        result["scaling"] = scaling_table([int(v) for v in args.scaling_n.split(",")],
                                          [int(v) for v in args.scaling_threads.split(",")],
                                          max(1, args.repeats - 1), args.seconds / 2, ok)
    if not args.no_ended:
        result["ended"] = ended_table(sorted({32, args.n}), threads, args.repeats,
                                      args.seconds)
    if not args.no_turns:
        # many short repeats: the gain is a few per cent, the noise of one repeat ~10%
        result["turns"] = turns_table(sorted({64, 256, args.n}), threads, 10 * args.repeats,
                                      args.seconds / 3)
    if not args.no_competitor:
        result["competitor"] = competitor_table(args.n, threads, args.repeats, args.seconds,
                                                ok, msg)
    if not args.no_dmc:
        result["dmc"] = dmc_table([k.strip() for k in args.dmc_tasks.split(",")], args.n,
                                  threads, args.repeats, ok, msg,
                                  horizon=50 if args.quick else 1000)
    if args.memory:
        result["memory"] = memory_probe(256, 1000, threads)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(user_error_exit("throughput", main))
