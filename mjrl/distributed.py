"""Sampling on Ray: W actors, each with a `BatchSim` for its share of the episodes.

The learner stays in the driver. Each iteration it puts the policy weights and
the observation-normalizer statistics into Ray's object store once (so each
node fetches them once), sends every actor its contiguous share of the
iteration's episode seeds, and concatenates the returned `Trajectories` in
episode order::

    driver:  ray.put(theta, normalizer)  ->  actor w: sample(seeds[e_w .. e_{w+1}])
             <- Trajectories [H, n_w, ...]  (w = 0 .. W-1)  ->  cat along N

Seeds are per episode (`mjrl.seeding`), so the batch, and therefore the
trained parameters, are the same as the local sampler's for any W.

An actor that dies (its process killed, its node lost) is replaced by a new
actor and its share is sampled again from the same seeds, so the result is the
same as if nothing had happened. After ``max_restarts`` replacements within one
iteration the iteration fails with `TrainingError`.

Requires the optional extra: ``pip install "mjrl[ray]"``. On a cluster every
node needs mjrl (and any task plugin) installed; see docs/distributed.md.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import numpy as np
import torch

from mjrl.errors import ConfigError, MjrlError, TrainingError
from mjrl.seeding import EpisodeSeeds, SlotSeeds
from mjrl.sim import available_cores, make_sim
from mjrl.slots import sample_share
from mjrl.trajectories import Trajectories, concat

# Each actor samples at least this many episodes: a batched torch forward of
# fewer than 4 rows takes a different MKL kernel whose float32 rounding differs,
# which would break the bit-for-bit agreement with the local sampler.
MIN_SHARE = 4

# Ray starts workers at nice 15; the local sampler's threads run at 0, and so
# should the actors of the local Ray that replaces them.
LOCAL_RAY_CONFIG = {"worker_niceness": 0}


def import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "backend 'ray' needs Ray, which is not installed; install it with "
            "pip install \"mjrl[ray]\" (or use --backend local)"
        ) from None
    return ray


def nbytes(obj) -> int:
    """Bytes of the arrays in a (nested) state dict or `Trajectories`."""
    if isinstance(obj, torch.Tensor):
        return obj.element_size() * obj.nelement()
    if isinstance(obj, np.ndarray):
        return obj.nbytes
    if isinstance(obj, dict):
        return sum(nbytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(nbytes(v) for v in obj)
    if dataclasses.is_dataclass(obj):
        return sum(nbytes(getattr(obj, f.name)) for f in dataclasses.fields(obj))
    return 0


class SamplerWorker:
    """The body of one Ray actor: a task, a policy copy and a `BatchSim` per share size."""

    def __init__(self, task_spec: dict, policy, normalizer, threads: int = 1):
        torch.set_num_threads(1)
        from mjrl import registry

        self.task = registry.make(task_spec["name"], task_file=task_spec["task_file"],
                                  options=task_spec["options"])
        self.policy, self.normalizer = policy, normalizer
        self.threads = threads
        self.sims: dict[int, object] = {}

    def sample(self, weights: tuple[dict, dict], seeds: EpisodeSeeds | SlotSeeds,
               horizon: int) -> tuple[Trajectories, float]:
        """Load theta and the normalizer statistics, sample the share; (trajectories, seconds)."""
        t0 = time.perf_counter()
        self.policy.load_state_dict(weights[0])
        self.normalizer.load_state_dict(weights[1])
        if seeds.n not in self.sims:
            self.sims[seeds.n] = make_sim(self.task, seeds.n, nthread=self.threads)
        traj = sample_share(self.policy, self.sims[seeds.n], self.normalizer, seeds, horizon)
        return traj, time.perf_counter() - t0

    def ready(self) -> bool:
        return True


class RaySampler:
    """Sample each iteration's episodes on ``workers`` Ray actors.

    Args:
        task: the task; actors rebuild it with ``registry.make(task.name,
            task_file=task_file, options=task_options)``, so a task file must
            be at the same path on every node.
        n: episodes N per iteration.
        policy, normalizer: the learner's modules; the actors get a copy once,
            then only ``state_dict``s every iteration.
        workers: actors W; 0 = one per CPU of the Ray cluster. Capped so each
            actor samples at least `MIN_SHARE` episodes.
        address: a running Ray cluster (``ray start --head`` prints it); None
            connects to the cluster this process already joined, or starts a
            local one with the cores available.
        max_restarts: actor replacements allowed within one iteration.
    """

    def __init__(self, task, n: int, policy, normalizer, workers: int = 0,
                 address: str | None = None, max_restarts: int = 3,
                 task_file: str | None = None, task_options=None):
        from mjrl.adapters import AdapterTask

        if isinstance(task, AdapterTask):
            raise ConfigError(
                f"task {task.name!r} is a gymnasium/dm_control adapter, which the Ray backend "
                "cannot seed per episode; use --backend local, or a native mjrl task"
            )
        ray = self.ray = import_ray()
        self.owns_ray = False
        if not ray.is_initialized():
            try:
                if address:
                    _check_reachable(address)
                    ray.init(address=address, logging_level=logging.WARNING)
                else:
                    ray.init(num_cpus=available_cores(), include_dashboard=False,
                             logging_level=logging.WARNING, _system_config=LOCAL_RAY_CONFIG)
            except ConnectionError as exc:
                raise ConfigError(
                    f"cannot connect to the Ray cluster at address {address!r}: {exc}; "
                    "start it with `ray start --head` and pass the address it prints"
                ) from None
            self.owns_ray = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        wanted = int(workers) or max(1, cpus)
        if wanted > cpus:  # each actor takes one CPU: the rest would wait forever
            raise ConfigError(
                f"workers = {wanted} is more than the {cpus} CPUs of the Ray cluster; "
                f"use --workers {cpus} or fewer (0 = one per CPU), or add nodes"
            )
        self.workers = max(1, min(wanted, n // MIN_SHARE))
        if self.workers < wanted:
            logging.getLogger(__name__).warning(
                "using %d Ray workers instead of %d: each samples at least %d of the %d episodes",
                self.workers, wanted, MIN_SHARE, n)
        self.task, self.n, self.max_restarts = task, int(n), int(max_restarts)
        self.task_spec = {"name": task.name, "task_file": task_file, "options": task_options}
        if self.workers > 1 and in_episode_noise(task):
            logging.getLogger(__name__).warning(
                "task options %s draw noise for the whole share of episodes at once: "
                "results will differ from --backend local and from other --workers",
                task.options.to_strings())
        self._actor_cls = ray.remote(num_cpus=1)(SamplerWorker)
        self._modules = ray.put((policy, normalizer))
        self.actors = [self._new_actor() for _ in range(self.workers)]
        self.on_dispatch: Callable[[RaySampler], None] | None = None  # fault-injection hook
        self.restarts = 0
        self.last: dict = {}

    def _new_actor(self):
        policy, normalizer = self.ray.get(self._modules)
        return self._actor_cls.options(scheduling_strategy="SPREAD").remote(
            self.task_spec, policy, normalizer)

    def _replace(self, w: int) -> None:
        try:  # an actor that is only unreachable could come back: make sure it is gone
            self.ray.kill(self.actors[w])
        except Exception:  # noqa: BLE001 - it is already dead, which is the point
            pass
        self.actors[w] = self._new_actor()

    def wait_ready(self) -> None:
        """Block until every actor has started (tasks, torch and MuJoCo imported)."""
        self.ray.get([a.ready.remote() for a in self.actors])

    def sample(self, policy, normalizer, seeds: EpisodeSeeds | SlotSeeds,
               horizon: int) -> Trajectories:
        """The ``seeds.n`` episodes (or slots) of ``seeds``, sampled by the actors, in
        episode (slot) order."""
        ray = self.ray
        t0 = time.perf_counter()
        weights = (policy.state_dict(), normalizer.state_dict())
        ref = ray.put(weights)
        shares = seeds.split(self.workers)
        pending = {self.actors[w].sample.remote(ref, s, horizon): w for w, s in enumerate(shares)}
        t_dispatch = time.perf_counter() - t0
        if self.on_dispatch is not None:
            self.on_dispatch(self)
        results: list = [None] * len(shares)
        restarts = 0
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            w = pending.pop(done[0])
            try:
                results[w] = ray.get(done[0])
            except _lost_worker_errors(ray) as exc:
                restarts += 1
                if restarts > self.max_restarts:
                    raise TrainingError(
                        f"Ray workers died {restarts} times in one iteration (last: "
                        f"{type(exc).__name__}); check the cluster (`ray status`) or "
                        "use fewer --workers"
                    ) from None
                self._replace(w)
                pending[self.actors[w].sample.remote(ref, shares[w], horizon)] = w
            except ray.exceptions.RayTaskError as exc:
                if isinstance(exc.cause, MjrlError):
                    raise exc.cause from None
                raise
        t_wait = time.perf_counter() - t0 - t_dispatch
        t1 = time.perf_counter()
        traj = concat([r[0] for r in results])
        self.restarts += restarts
        worker_seconds = [r[1] for r in results]
        self.last = {
            "workers": len(shares),
            "worker_restarts": restarts,
            "dispatch_seconds": t_dispatch,
            "wait_seconds": t_wait,
            "gather_seconds": time.perf_counter() - t1,
            "worker_sample_seconds_max": max(worker_seconds),
            "weights_bytes": nbytes(weights),
            "trajectory_bytes": nbytes(traj),
        }
        return traj

    def close(self) -> None:
        for a in self.actors:
            self.ray.kill(a)
        self.actors = []
        if self.owns_ray:
            self.ray.shutdown()
            self.owns_ray = False


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a ``host:port`` nobody listens on (Ray itself retries for minutes)."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if address == "auto" or not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(
            f"no Ray cluster answers at address {address!r} ({exc.strerror or exc}); "
            "start one with `ray start --head` and pass the address it prints"
        ) from None


def in_episode_noise(task) -> bool:
    """Whether task options draw noise per step for the batch (not per episode)."""
    o = getattr(task, "options", None)
    return bool(o is not None and any(getattr(o, k, 0) for k in
                                      ("obs_noise", "actuator_failure", "process_noise")))


def _lost_worker_errors(ray) -> tuple[type, ...]:
    ex = ray.exceptions
    names = ("RayActorError", "ActorUnavailableError", "WorkerCrashedError",
             "NodeDiedError", "ObjectLostError", "OwnerDiedError")
    return tuple(getattr(ex, name) for name in names if hasattr(ex, name))
