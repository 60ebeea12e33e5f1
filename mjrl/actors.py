"""How a rollout's policy picks its actions: one actor per rollout.

`make_actor` chooses how a policy is driven, so the sampler's loop only asks
``actor(obs_h, h) -> a_h``:

* `MeanPlusNoise`: a memoryless `GaussianMLP` with a state-independent sigma
  and the noise known up front (or none): a_h = mu(o_h) + (sigma eps)_h, with
  sigma eps formed once for all steps. The same arithmetic as
  ``policy.act(o_h, noise=eps_h)``, without its per-step overhead.
* `SequentialActor`: a policy with ``sequential = True`` (time-varying,
  open-loop, recurrent, correlated noise), driven by ``step(obs, h, memory)``,
  its memory starting from ``initial_memory(N)``.
* `Actor`: any other policy, through ``act(obs)``.
* `SlotActor`: with every slot busy (`mjrl.slots`) the slots stand at different
  steps h_s of their episodes: a_s = mu(o_s, h_s) + sigma eps_s for a policy
  whose action depends only on the step's observation and index
  (`supports_slots`: the MLP, linear, time-varying and open-loop policies).

The noise eps ``[H, N, act_dim]`` is passed on as ``noise=eps_h`` only when it
is given, so a policy without that keyword still samples from ``generator``.
"""

from __future__ import annotations

import inspect

import torch

from mjrl.policies import GaussianMLP, OpenLoopGaussian


class Actor:
    """``policy.act(obs_h)`` at every step (a memoryless policy)."""

    def __init__(self, policy, generator: torch.Generator | None, deterministic: bool,
                 noise: torch.Tensor | None):
        self.policy, self.generator, self.deterministic = policy, generator, deterministic
        self.noise = noise

    def _noise(self, h: int) -> dict:
        return {} if self.noise is None else {"noise": self.noise[h]}

    def __call__(self, obs: torch.Tensor, h: int) -> torch.Tensor:
        return self.policy.act(obs, generator=self.generator, deterministic=self.deterministic,
                               **self._noise(h))


class SequentialActor(Actor):
    """``policy.step(obs_h, h, memory)`` at every step, carrying the memory."""

    def __init__(self, policy, n: int, generator, deterministic, noise):
        super().__init__(policy, generator, deterministic, noise)
        self.memory = policy.initial_memory(n)

    def __call__(self, obs: torch.Tensor, h: int) -> torch.Tensor:
        a, self.memory = self.policy.step(obs, h, self.memory, generator=self.generator,
                                          deterministic=self.deterministic, **self._noise(h))
        return a


class MeanPlusNoise:
    """a_h = mu(o_h) + (sigma eps)_h for a memoryless MLP with a state-independent sigma."""

    def __init__(self, policy: GaussianMLP, deterministic: bool, noise: torch.Tensor | None):
        self.policy = policy
        self.scaled = None if deterministic else torch.exp(policy.log_std) * noise

    def __call__(self, obs: torch.Tensor, h: int) -> torch.Tensor:
        a = self.policy.mean_features(obs)[0]
        if self.scaled is not None:
            a = a + self.scaled[h]
        return a


def make_actor(policy, n: int, generator: torch.Generator | None = None,
               deterministic: bool = False, noise: torch.Tensor | None = None):
    """The actor that drives ``policy`` over ``n`` episodes (see the module docstring)."""
    sequential = getattr(policy, "sequential", False)
    if (isinstance(policy, GaussianMLP) and type(policy).act is GaussianMLP.act
            and not sequential and not policy.state_dependent_std
            and (deterministic or noise is not None)):
        return MeanPlusNoise(policy, deterministic, noise)
    if sequential:
        return SequentialActor(policy, n, generator, deterministic, noise)
    return Actor(policy, generator, deterministic, noise)


def takes_noise(policy) -> bool:
    """Whether the policy's acting method (``step`` or ``act``) accepts ``noise=``."""
    fn = policy.step if getattr(policy, "sequential", False) else policy.act
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return "noise" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def supports_slots(policy) -> bool:
    """Whether `SlotActor` can drive ``policy``: its action at a step depends only on
    that step's observation and index (no memory across steps)."""
    return bool(getattr(policy, "rowwise", False)) and isinstance(
        policy, (GaussianMLP, OpenLoopGaussian))


class SlotActor:
    """a_s = mu(o_s, h_s) + sigma(o_s, h_s) eps_s, each slot s at its own step h_s.

    The MLP family acts through its blocked layers (`GaussianMLP.mean_features`),
    so a block of 32 slots gets the same actions in any batch.
    """

    def __init__(self, policy):
        if not supports_slots(policy):
            raise ValueError(f"{type(policy).__name__} has memory across steps; it cannot be "
                             "sampled with every slot busy")
        self.policy, self.mlp = policy, isinstance(policy, GaussianMLP)

    def __call__(self, obs: torch.Tensor, steps: torch.Tensor,
                 noise: torch.Tensor) -> torch.Tensor:
        if self.mlp:
            return self.policy._act(obs, steps, None, False, noise)
        mean, log_std = self.policy.distribution(obs, steps)
        return mean + torch.exp(log_std) * noise
