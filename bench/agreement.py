"""How closely each mirror agrees with its original, per BatchSim engine.

Two measurements per mirror and engine (``rollout``, the training default, and
``batch``, which the gymnasium and dm_env exports use):

* **test states**: the mirror tests' comparison (tests/test_mirrors.py). States
  along a random-action trajectory of the original env; from each, both sides
  take one control step with the same action, the original carrying its own
  solver warm start, the mirror starting from the state. Largest difference in
  qpos, qvel, observation and reward.
* **free-running**: one long episode from the original's reset state, both
  sides stepped on their own, open loop (the same bang-bang actions, held for
  10 control steps, so joint limits and contacts are active) and closed loop
  (each side's action a fixed feedback tanh(G o) of its own observation, as a
  policy acts; feedback amplifies any difference). Largest difference in qpos,
  qvel, observation and reward over the episode, the first step where it
  exceeds 1e-9, and the share of steps with an active constraint (``nefc > 0``
  in the original: contacts or joint limits).

    python bench/agreement.py [--tasks half-cheetah,swimmer,dmc-cartpole-swingup]
"""

from __future__ import annotations

import argparse
import sys

import mujoco
import numpy as np

from mjrl import registry
from mjrl.model import forward_states
from mjrl.sim import BatchSim

GYM = {"half-cheetah": "HalfCheetah-v5", "hopper": "Hopper-v5", "walker2d": "Walker2d-v5",
       "swimmer": "Swimmer-v5"}
DMC = {"dmc-cartpole-swingup": ("cartpole", "swingup"),
       "dmc-pendulum-swingup": ("pendulum", "swingup")}
ENGINES = ("rollout", "batch")
PARTED = 1e-9


class Gym:
    """The original gymnasium env: reset, set a state, step; costs are -reward."""

    def __init__(self, env_id: str):
        import gymnasium

        self.env = gymnasium.make(env_id)
        self.u = self.env.unwrapped

    def reset(self, seed: int):
        obs, _ = self.env.reset(seed=seed)
        return self.u.data.qpos.copy(), self.u.data.qvel.copy(), obs

    def set_state(self, qpos, qvel):
        self.u.set_state(qpos, qvel)
        return self.u._get_obs()

    def step(self, action):
        obs, reward, terminated, _, _ = self.env.step(action)
        return obs, -reward, terminated

    @property
    def data(self):
        return self.u.data


class Dmc:
    """The original dm_control suite task; costs are 1 - reward."""

    def __init__(self, domain: str, task: str):
        from dm_control import suite

        self.env = suite.load(domain, task, task_kwargs={"random": 0})

    def reset(self, seed: int):
        self.env.task.random.seed(seed)
        ts = self.env.reset()
        return self.data.qpos.copy(), self.data.qvel.copy(), self._flat(ts.observation)

    def set_state(self, qpos, qvel):
        with self.env.physics.reset_context():
            self.data.qpos[:], self.data.qvel[:] = qpos, qvel
        return self._flat(self.env.task.get_observation(self.env.physics))

    def step(self, action):
        ts = self.env.step(action)
        return self._flat(ts.observation), 1.0 - ts.reward, False

    @property
    def data(self):
        return self.env.physics.data.ptr

    @staticmethod
    def _flat(obs):
        return np.concatenate([np.asarray(v, float).ravel() for v in obs.values()])


def original(name: str):
    return Gym(GYM[name]) if name in GYM else Dmc(*DMC[name])


def _step_all(task, engine: str, qpos, qvel, action):
    """One control step of every state in the batch: (obs, cost, qpos, qvel) after it."""
    state = forward_states(task.model, qpos, qvel, step=0)
    sim = BatchSim(task, len(qpos), nthread=1, engine=engine)
    try:
        sim.set_state(state)
        nxt = sim.step(action)
        return (task.observe(nxt), task.transition_cost(state, action, nxt), nxt.qpos,
                nxt.qvel)
    finally:
        sim.close()


def test_states(name: str, engine: str, steps: int = 150, seed: int = 3) -> float:
    """The mirror tests' comparison: the largest difference over one step from each state."""
    task, env = registry.make(name), original(name)
    rng = np.random.default_rng(seed)
    qpos, qvel, _ = env.reset(seed)
    rows = {k: [] for k in ("q0", "v0", "a", "obs", "cost", "q", "v")}
    for _ in range(steps):
        a = rng.uniform(-1.3, 1.3, task.act_dim)
        env.set_state(qpos, qvel)
        obs, cost, terminated = env.step(a)
        for k, v in zip(rows, (qpos, qvel, a, obs, cost, env.data.qpos.copy(),
                               env.data.qvel.copy()), strict=True):
            rows[k].append(v)
        qpos, qvel = (env.reset(int(rng.integers(1 << 30)))[:2] if terminated
                      else (env.data.qpos.copy(), env.data.qvel.copy()))
    ref = {k: np.array(v) for k, v in rows.items()}
    out = _step_all(task, engine, ref["q0"], ref["v0"], ref["a"])
    return max(float(np.abs(np.asarray(m, float) - ref[k]).max())
               for m, k in zip(out, ("obs", "cost", "q", "v"), strict=True))


def free_running(name: str, engine: str, closed_loop: bool, horizon: int = 1000,
                 seed: int = 0):
    """One episode run freely on both sides: (largest difference, first step it exceeds
    `PARTED` or None, share of steps with an active constraint, steps run)."""
    task, env = registry.make(name), original(name)
    rng = np.random.default_rng(seed)
    qpos, qvel, obs = env.reset(seed)
    held = np.sign(rng.uniform(-1, 1, (horizon // 10 + 1, task.act_dim)))
    actions = np.repeat(held, 10, axis=0)[:horizon]
    gain = rng.normal(0, 0.5, (task.act_dim, task.obs_dim))
    sim = BatchSim(task, 1, nthread=1, engine=engine)
    state = sim.set_state(forward_states(task.model, qpos[None], qvel[None], step=0))
    my_obs = task.observe(state)[0]
    largest, parted, constrained, h = 0.0, None, 0, 0
    try:
        for h in range(horizon):
            a, b = ((np.tanh(gain @ obs), np.tanh(gain @ my_obs)) if closed_loop
                    else (actions[h], actions[h]))
            obs, cost, terminated = env.step(a)
            constrained += int(env.data.nefc > 0)
            nxt = sim.step(b[None])
            my_obs = task.observe(nxt)[0]
            mine = (my_obs, task.transition_cost(state, b[None], nxt)[0],
                    nxt.qpos[0], nxt.qvel[0])
            theirs = (obs, cost, env.data.qpos, env.data.qvel)
            d = max(float(np.abs(np.asarray(m, float) - t).max())
                    for m, t in zip(mine, theirs, strict=True))
            largest = max(largest, d)
            if parted is None and d > PARTED:
                parted = h + 1
            state = nxt
            if terminated:
                break
    finally:
        sim.close()
    return largest, parted, constrained / (h + 1), h + 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default=",".join([*GYM, *DMC]), help="comma-separated mirrors")
    p.add_argument("--horizon", type=int, default=1000, help="free-running control steps")
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    for t in tasks:
        if t not in GYM and t not in DMC:
            raise SystemExit(f"agreement: {t!r} is not a mirror; choose from "
                             f"{', '.join([*GYM, *DMC])}")
    print(f"# mirrors vs their originals, per engine (mujoco {mujoco.__version__})\n")
    print("| mirror | engine | test states | open loop: largest (steps) | first > 1e-9 "
          "| constrained | closed loop: largest (steps) | first > 1e-9 | constrained |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in tasks:
        for engine in ENGINES:
            cells = [name, engine, f"{test_states(name, engine):.1e}"]
            for closed in (False, True):
                largest, parted, share, steps = free_running(name, engine, closed,
                                                             args.horizon)
                cells += [f"{largest:.1e} ({steps})", "-" if parted is None else str(parted),
                          f"{share:.0%}"]
            print("| " + " | ".join(cells) + " |", flush=True)
    print("\nlargest |difference| over qpos, qvel, the observation and the reward (cost)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
