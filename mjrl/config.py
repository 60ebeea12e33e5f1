"""Training configuration: a dataclass with a docstring for every field.

Load from TOML with :func:`load_toml`, override from the command line, save
into the run directory with :func:`to_toml`. Values are validated; a mistake
raises `ConfigError` naming the key and the fix. Configs are never ``eval``-ed.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib.resources
import json
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from mjrl.baselines import BASELINES
from mjrl.errors import ConfigError
from mjrl.estimators import DISCOUNT_FROM, ESTIMATORS
from mjrl.policies import ACTIVATIONS, POLICIES
from mjrl.reinforce import OPTIMIZERS, SCHEDULES
from mjrl.samplers import BACKENDS, SAMPLING

# Sections of TrainConfig's fields, in the order --help and config.toml show them.
SECTIONS = {
    "task": "the task",
    "policy": "the policy",
    "estimator": "the gradient estimator",
    "baseline": "the baseline",
    "optimizer": "the policy update",
    "sampling": "sampling",
    "run": "the run",
}


def _f(section: str, default, help: str, **kw):
    """A TrainConfig field: its default, its help, its section (`SECTIONS`) and, for a
    field whose default is None ("the task's value"), its ``type``."""
    if section not in SECTIONS:
        raise ValueError(f"unknown config section {section!r}")
    metadata = {"help": help, "section": section, **kw}
    if isinstance(default, list):
        return field(default_factory=lambda d=default: list(d), metadata=metadata)
    return field(default=default, metadata=metadata)


# Options added after runs were first written, with the value that gives the
# algorithm those runs were trained with: a resumed old run (its checkpoint and its
# config.toml) samples and steps as it did.
BEFORE_OPTIONS = {"sampling": "episodes", "npg_fisher_fraction": 1.0}


@dataclass
class TrainConfig:
    """Everything a training run depends on. Saved as ``config.toml`` in the run.

    A flat dataclass: the Python API, ``tasks/<task>.toml`` and the ``[train]``
    table of ``config.toml`` name every option directly; each field's section
    (``metadata["section"]``, `SECTIONS`) groups them in ``mjrl train --help``
    and in the written ``config.toml``. ``horizon`` and ``discount`` are None
    for the task's own value.
    """

    task: str = _f("task", "cartpole-swingup", "task name (see `mjrl tasks`)")
    task_file: str = _f("task", "", "Python file defining the task (a mjrl.Task subclass); "
                        "'' = built-in or installed plugin tasks only")
    task_options: list = _f("task", [], "task options as key=value, e.g. obs=positions, "
                            "obs_noise=0.05, actuator_failure=0.5, process_noise=0.1, "
                            "randomize.mass=0.2", item=str)
    iterations: int = _f("run", 150, "number of policy-gradient iterations")
    max_env_steps: int = _f("run", 0, "also stop once this many env steps have been sampled "
                            "(the iteration that reaches it completes); 0 = no step budget. "
                            "With a budget, lr_schedule runs over the steps, not the "
                            "iterations")
    batch_episodes: int = _f("sampling", 64, "episodes N sampled per iteration; with "
                             "sampling slots, the slots S, each running H steps")
    sampling: str = _f("sampling", "auto", "episodes (N whole episodes of up to H steps), "
                       "slots (S = batch_episodes slots run H steps each, an ended episode "
                       "replaced at once by a fresh one: S x H env steps per iteration), or "
                       "auto (slots for tasks that terminate, where the policy and simulator "
                       "allow, else episodes)", choices=SAMPLING)
    horizon: int | None = _f("task", None, "control steps H per episode; unset (or 'task') = "
                             "the task's horizon", type=int)
    discount: float | None = _f("task", None, "discount gamma in [0, 1]; unset (or 'task') = "
                                "the task's discount", type=float)
    seed: int = _f("run", 0, "seed of every random number in the run")
    lr: float = _f("optimizer", 3e-3, "policy learning rate eta")
    optimizer: str = _f("optimizer", "adam", "policy update rule: adam, sgd (theta <- theta - "
                        "eta g), or npg (natural gradient: conjugate gradient on Fisher-vector "
                        "products, step of KL npg_delta)", choices=OPTIMIZERS)
    lr_schedule: str = _f("optimizer", "constant", "step-size schedule over the run's "
                          "iterations: constant, linear (decays to 0 over the run) or cosine; "
                          "scales lr (adam, sgd) or npg_delta (npg)", choices=SCHEDULES)
    npg_delta: float = _f("optimizer", 0.05, "npg: the KL divergence between successive "
                          "policies each step aims at (normalized step size)")
    npg_cg_iters: int = _f("optimizer", 10, "npg: conjugate-gradient iterations solving "
                           "F x = g")
    npg_damping: float = _f("optimizer", 1e-4, "npg: damping lambda added to the Fisher, "
                            "(F + lambda I) x = g")
    npg_fisher_fraction: float = _f("optimizer", 0.2, "npg: share of the batch's steps the "
                                    "Fisher-vector products use, drawn at random each "
                                    "iteration (at least 4096 steps, or all); 1 = every step")
    policy: str = _f("policy", "mlp", "policy class: mlp, linear, time-varying, open-loop, gru "
                     "or lstm", choices=POLICIES)
    hidden: list = _f("policy", [64, 64], "policy hidden layer sizes (mlp, time-varying)",
                      item=int)
    activation: str = _f("policy", "tanh", "policy activation: tanh, relu or elu",
                         choices=tuple(ACTIVATIONS))
    rnn_size: int = _f("policy", 64, "recurrent state size of the gru and lstm policies")
    init_log_std: float = _f("policy", -0.5, "initial log standard deviation of the policy")
    min_log_std: float = _f("policy", -5.0, "lower bound of the policy's log standard "
                            "deviation")
    max_log_std: float = _f("policy", 2.0, "upper bound of the policy's log standard deviation")
    log_std_lr: float = _f("optimizer", 0.0, "learning rate of the state-independent log std "
                           "(adam, sgd); 0 = lr; scaled by lr_schedule like lr")
    noise_correlation: float = _f("policy", 0.0, "phi of exploration noise correlated in time, "
                                  "e_h = phi e_(h-1) + sqrt(1 - phi^2) xi_h (an AR(1) "
                                  "process; mlp policy, adam or sgd); 0 = white noise")
    state_dependent_std: bool = _f("policy", False, "log std from a linear head on the "
                                   "policy's last hidden layer instead of a free vector (not "
                                   "open-loop)")
    estimator: str = _f("estimator", "advantage", "gradient form: total (c(tau) x all scores), "
                        "cost-to-go, or advantage (cost-to-go minus baseline); see "
                        "docs/estimators.md", choices=ESTIMATORS)
    discount_from: str = _f("estimator", "step", "discount gamma^(j-h) from the current step "
                            "(heuristic) or gamma^(j-1) from the start (exact discounted "
                            "objective)", choices=DISCOUNT_FROM)
    baseline: str = _f("baseline", "mlp", "baseline of the advantage estimator: none, "
                       "time-mean, linear or mlp", choices=BASELINES)
    gae_lambda: float = _f("estimator", 1.0, "GAE lambda in [0, 1] for the advantage; 1 = "
                           "cost-to-go minus baseline")
    baseline_reg: float = _f("baseline", 1e-5, "ridge regularization of the linear baseline")
    normalize_obs: bool = _f("policy", True, "normalize observations with running statistics")
    normalize_advantages: bool = _f("estimator", True, "standardize advantages in each batch "
                                    "(estimator advantage only)")
    max_grad_norm: float = _f("optimizer", 0.0, "clip the policy gradient norm to this; 0 = "
                              "no clipping")
    baseline_hidden: list = _f("baseline", [64, 64], "value baseline hidden layer sizes",
                               item=int)
    baseline_lr: float = _f("baseline", 1e-3, "value baseline learning rate (Adam)")
    baseline_epochs: int = _f("baseline", 5, "regression epochs fitting the baseline each "
                              "iteration")
    threads: int = _f("sampling", 0, "simulator threads; 0 = the cores available")
    update_threads: int = _f("optimizer", 1, "torch threads for the policy and baseline "
                             "update; 1 keeps the results independent of the number of cores, "
                             "more (0 = the cores available) updates faster but rounds "
                             "differently")
    backend: str = _f("sampling", "local", "where episodes are sampled: local (this process) "
                      "or ray (Ray actors; needs mjrl[ray])", choices=BACKENDS)
    address: str = _f("sampling", "", "Ray cluster address for --backend ray (ray start "
                      "--head prints it); empty = start a local Ray with the cores available")
    workers: int = _f("sampling", 0, "Ray actors sampling in parallel; 0 = one per CPU of the "
                      "cluster")
    eval_episodes: int = _f("run", 10, "episodes of the deterministic policy evaluated at the "
                            "end")
    record_episodes: int = _f("run", 3, "evaluation episodes per recording into episodes.rrd; "
                              "0 = none")
    record_every: int = _f("run", 0, "record episodes every this many iterations; 0 = final "
                           "policy only")
    checkpoint_every: int = _f("run", 10, "write checkpoint.pt every this many iterations")
    max_skipped_updates: int = _f("run", 5, "stop after this many consecutive updates skipped "
                                  "for a non-finite loss or gradient")

    def validate(self) -> TrainConfig:
        def need(ok: bool, key: str, what: str):
            if not ok:
                raise ConfigError(f"{key} = {getattr(self, key)!r} is invalid: {what}")

        for f in fields(self):
            if isinstance(getattr(self, f.name), float):
                need(math.isfinite(getattr(self, f.name)), f.name, "it must be a finite number")
        need(self.iterations >= 1, "iterations", "it must be at least 1")
        need(self.max_env_steps >= 0, "max_env_steps", "it must be 0 (no budget) or more")
        need(self.batch_episodes >= 1, "batch_episodes", "it must be at least 1")
        need(self.horizon is None or self.horizon >= 1, "horizon",
             "it must be at least 1, or unset for the task's (None; \"task\" in a file or "
             "flag)")
        need(self.discount is None or 0.0 <= self.discount <= 1.0, "discount",
             "it must lie in [0, 1], or be unset for the task's (None; \"task\" in a file "
             "or flag)")
        need(self.lr > 0, "lr", "the learning rate must be positive")
        need(self.baseline_lr > 0, "baseline_lr", "the learning rate must be positive")
        need(self.baseline_epochs >= 0, "baseline_epochs", "it must be 0 or more")
        need(all(h >= 1 for h in self.hidden), "hidden", "layer sizes must be positive")
        need(all(h >= 1 for h in self.baseline_hidden), "baseline_hidden",
             "layer sizes must be positive")
        need(0.0 <= self.gae_lambda <= 1.0, "gae_lambda", "it must lie in [0, 1]")
        need(self.gae_lambda == 1.0 or self.estimator == "advantage", "gae_lambda",
             "GAE applies to --estimator advantage only; set gae_lambda = 1 or use it")
        need(self.min_log_std < self.max_log_std, "min_log_std",
             "it must be below max_log_std")
        need(self.rnn_size >= 1, "rnn_size", "it must be at least 1")
        need(self.baseline_reg >= 0, "baseline_reg", "it must be 0 or more")
        need(not (self.policy == "open-loop" and self.state_dependent_std),
             "state_dependent_std", "an open-loop policy has no state; set it false")
        need(self.max_grad_norm >= 0, "max_grad_norm", "it must be 0 (off) or positive")
        need(self.log_std_lr >= 0, "log_std_lr", "it must be 0 (the same as lr) or positive")
        need(self.log_std_lr == 0 or self.optimizer != "npg", "log_std_lr",
             "npg has no learning rates; set log_std_lr = 0 with --optimizer npg")
        need(self.log_std_lr == 0 or not self.state_dependent_std, "log_std_lr",
             "a state-dependent std has no separate log-std parameter; set log_std_lr = 0")
        need(0.0 <= self.noise_correlation < 1.0, "noise_correlation",
             "it must lie in [0, 1) (0 = white noise)")
        if self.noise_correlation:
            need(self.policy == "mlp", "noise_correlation",
                 "correlated noise applies to --policy mlp only; set it to 0")
            need(self.optimizer != "npg", "noise_correlation",
                 "npg's KL step assumes white noise; use --optimizer adam or sgd")
            need(not self.state_dependent_std, "noise_correlation",
                 "correlated noise needs a state-independent std; set state_dependent_std "
                 "false")
        need(self.npg_delta > 0, "npg_delta", "the KL step size must be positive")
        need(self.npg_cg_iters >= 1, "npg_cg_iters", "it must be at least 1")
        need(self.npg_damping >= 0, "npg_damping", "it must be 0 or more")
        need(0.0 < self.npg_fisher_fraction <= 1.0, "npg_fisher_fraction",
             "it must lie in (0, 1] (1 = every step)")
        need(not (self.optimizer == "npg" and self.max_grad_norm > 0), "max_grad_norm",
             "npg bounds its step by npg_delta; set max_grad_norm = 0 with --optimizer npg")
        need(self.threads >= 0, "threads", "it must be 0 (all cores) or positive")
        need(self.update_threads >= 0, "update_threads", "it must be 0 (all cores) or positive")
        need(self.workers >= 0, "workers", "it must be 0 (one per CPU) or positive")
        need(not self.address or self.backend == "ray", "address",
             "a Ray address needs --backend ray")
        need(self.eval_episodes >= 1, "eval_episodes", "it must be at least 1")
        need(self.record_episodes >= 0, "record_episodes", "it must be 0 or more")
        need(self.record_every >= 0, "record_every", "it must be 0 (final policy only) or more")
        need(self.checkpoint_every >= 1, "checkpoint_every", "it must be at least 1")
        need(self.max_skipped_updates >= 1, "max_skipped_updates", "it must be at least 1")
        need(self.seed >= 0, "seed", "it must be 0 or more")
        need(self.task.isprintable() and self.task.strip() == self.task != "", "task",
             "give a task name as `mjrl tasks` lists it")
        need("\x00" not in self.task_file, "task_file",
             "a file name cannot contain a NUL character")
        for f in fields(self):
            choices = f.metadata.get("choices")
            if choices and getattr(self, f.name) not in choices:
                raise ConfigError(
                    f"{f.name} = {getattr(self, f.name)!r} is invalid: choose one of "
                    + ", ".join(choices)
                )
        return self

    def with_overrides(self, values: dict[str, Any], origin: str = "config") -> TrainConfig:
        """A copy with ``values`` applied, each coerced to the field's type."""
        by_name = {f.name: f for f in fields(self)}
        out = {}
        for key, value in values.items():
            if key not in by_name:
                close = difflib.get_close_matches(key, list(by_name), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ConfigError(f"{origin}: unknown config key {key!r}{hint}")
            out[key] = coerce(by_name[key], value, origin)
        return dataclasses.replace(self, **out)


# How a config file or the command line says None ("the task's value") for the
# fields whose default is None, and the values that meant it in configs and
# checkpoints written before those fields took None.
TASK_VALUE = "task"
LEGACY_UNSET = {"horizon": 0, "discount": -1.0}


def coerce(f: dataclasses.Field, value: Any, origin: str = "config") -> Any:
    """Convert ``value`` to the type of field ``f`` or raise `ConfigError`.

    A field whose default is None (the task's value) takes None, the word
    ``"task"``, or a value of its ``type``; its `LEGACY_UNSET` value becomes None.
    """
    if f.default is None:
        if value is None or (isinstance(value, str) and value.strip().lower() == TASK_VALUE):
            return None
        kind = f.metadata["type"]
        try:
            out = _scalar(kind, value)
        except (TypeError, ValueError, OverflowError):
            example = "1000" if kind is int else "0.99"
            raise ConfigError(
                f"{origin}: {f.name} = {value!r} is not a valid {kind.__name__}; give one "
                f"like {f.name} = {example}, or {f.name} = \"{TASK_VALUE}\" for the task's"
            ) from None
        return None if f.name in LEGACY_UNSET and out == LEGACY_UNSET[f.name] else out
    kind = type(f.default) if f.default is not dataclasses.MISSING else list
    try:
        if kind is bool:
            if isinstance(value, bool):
                return value
            if str(value).lower() in ("true", "1", "yes", "on"):
                return True
            if str(value).lower() in ("false", "0", "no", "off"):
                return False
            raise ValueError
        if kind is list:
            item = f.metadata.get("item", int)
            if isinstance(value, str):
                value = [v for v in value.replace(",", " ").split() if v]
            if not isinstance(value, (list, tuple)):
                raise TypeError
            return [_scalar(item, v) for v in value]
        return _scalar(kind, value)
    except (TypeError, ValueError, OverflowError):
        example = _toml_value(f.default_factory() if kind is list else f.default)
        raise ConfigError(
            f"{origin}: {f.name} = {value!r} is not a valid {kind.__name__}; "
            f"give one like {f.name} = {example}"
        ) from None


def _scalar(kind: type, value: Any) -> Any:
    if kind in (int, float) and isinstance(value, bool):
        raise ValueError
    if kind is int and isinstance(value, float) and not value.is_integer():
        raise ValueError
    if kind in (int, float) and not isinstance(value, (int, float, str)):
        raise TypeError
    if kind is str and not isinstance(value, str):
        raise TypeError
    return kind(value)


def load_toml(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a TOML file of TrainConfig keys (flat, or under a [train] table)."""
    return (base or TrainConfig()).with_overrides(read_toml(path), origin=str(path))


def read_toml(path: str | Path | Traversable) -> dict:
    """The keys a TOML config file sets (flat, or under a [train] table), unvalidated."""
    path = path if hasattr(path, "read_text") else Path(path)  # a file or package data
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc}") from None
    if isinstance(data.get("train"), dict):
        outside = [k for k in data if k != "train"]
        if outside:
            key = outside[0]
            what = f"table [{key}]" if isinstance(data[key], dict) else f"key {key!r}"
            raise ConfigError(
                f"config file {path}: {what} is outside the [train] table, where every "
                "option goes; move it under [train] (or remove it)")
        data = data["train"]
    return data


def task_defaults_dir() -> Traversable:
    """Where the built-in tasks' tuned defaults ship: ``<task>.toml`` files, package
    data of `mjrl.tasks` (the checkout's ``tasks/`` folder; see docs/results/)."""
    return importlib.resources.files("mjrl.tasks")


def task_defaults_path(task: str, task_file: str | None = None) -> Traversable | None:
    """The tuned-defaults file of ``task``, or None if it has none: ``<task>.toml`` in
    `task_defaults_dir` (the built-in tasks'), else, for a plugin's or a task file's
    task, beside the module that defines its class (package data, or the file's
    folder)."""
    from mjrl import registry

    if not re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*", task or ""):
        return None  # not a file name (a mistyped task fails later, naming the tasks)
    folders = [task_defaults_dir]
    cls = _task_class(task, task_file)
    if cls is not None and registry.source_of(task) != registry.BUILTIN:
        from mjrl.model import model_dir

        folders.append(lambda: model_dir(cls))
    for folder in folders:
        try:
            path = folder().joinpath(f"{task}.toml")
            if path.is_file():
                return path
        except (OSError, ValueError, ModuleNotFoundError):
            continue
    return None


def _task_class(task: str, task_file: str | None):
    from mjrl import registry

    return registry.task_class(task, task_file or None)


def task_default_layers(task: str, task_file: str | None = None) -> list[tuple[dict, str]]:
    """The tuned defaults of ``task``, lowest precedence first, each with where it comes
    from: the task class's ``defaults`` attribute (a dict; a plugin's way to ship
    defaults in code), then its ``<task>.toml`` file (`task_defaults_path`)."""
    layers = []
    cls = _task_class(task, task_file)
    attr = getattr(cls, "defaults", None) if cls is not None else None
    if attr:
        origin = f"{cls.__module__}:{cls.__qualname__}.defaults"
        if not isinstance(attr, dict):
            raise ConfigError(f"{origin} must be a dict of TrainConfig options, not "
                              f"{type(attr).__name__}")
        layers.append((dict(attr), origin))
    path = task_defaults_path(task, task_file)
    if path is not None:
        layers.append((read_toml(path), str(path)))
    for values, origin in layers:
        if "task" in values:
            raise ConfigError(f"{origin}: a task's tuned defaults must not set 'task'; "
                              "remove it")
    return layers


def task_defaults(task: str, task_file: str | None = None) -> dict:
    """The keys ``task``'s tuned defaults set ({} when it has none), merged."""
    out = {}
    for values, _ in task_default_layers(task, task_file):
        out.update(values)
    return out


def for_task(task: str, **overrides: Any) -> TrainConfig:
    """``TrainConfig`` for ``task`` with its tuned defaults applied, then ``overrides``.

    Precedence: the dataclass defaults < the task's tuned defaults (its class's
    ``defaults``, then ``<task>.toml``: `task_default_layers`) < ``overrides``; a
    ``task_file`` among the overrides is where the task is found.
    (``TrainConfig(task=...)`` alone does not read the tuned defaults.)
    """
    cfg = TrainConfig(task=task)
    for values, origin in task_default_layers(task, overrides.get("task_file")):
        cfg = cfg.with_overrides(values, origin=origin)
    return fit_task_defaults(cfg.with_overrides(overrides, origin="overrides"), overrides)


def fit_task_defaults(cfg: TrainConfig, given: dict) -> TrainConfig:
    """Drop tuned defaults that the options in ``given`` (set by the user) rule out.

    A tuned GAE lambda applies to the advantage estimator only: with another
    ``estimator`` given and no ``gae_lambda``, lambda returns to 1.
    """
    if "gae_lambda" not in given and cfg.estimator != "advantage":
        cfg = dataclasses.replace(cfg, gae_lambda=1.0)
    return cfg


def npg_ignores_lr(cfg: TrainConfig, given: dict, origins: list[tuple[dict, str]]) -> str | None:
    """Where ``optimizer = "npg"`` came from, when ``given`` (set by the user) has an
    ``lr`` that npg would silently ignore (its step is ``npg_delta``); else None.

    ``origins``: (keys, name) pairs, most specific first, that may have set the
    optimizer; otherwise it came from the task's tuned defaults.
    """
    if "lr" not in given or cfg.optimizer != "npg":
        return None
    builtin = str(task_defaults_dir().joinpath(f"{cfg.task}.toml"))
    layers = [(keys, f"tasks/{cfg.task}.toml" if name == builtin else name)
              for keys, name in task_default_layers(cfg.task, cfg.task_file or None)]
    return next((name for keys, name in [*origins, *reversed(layers)] if "optimizer" in keys),
                f"the tuned defaults of {cfg.task}")


# The baselines' names in a sentence ("cost-to-go minus an MLP baseline").
_BASELINE_NAMES = {"time-mean": "a time-mean", "linear": "a linear", "mlp": "an MLP"}
_UPDATE_NAMES = {"adam": "Adam", "sgd": "SGD"}


def is_plain_reinforce(cfg: TrainConfig) -> bool:
    """Whether ``cfg`` trains with REINFORCE itself: an unbiased estimator of its
    discount convention's gradient (form 1, form 2, or form 2 minus a learned
    baseline, GAE lambda = 1) stepped by Adam or SGD, not by the natural gradient."""
    return cfg.gae_lambda == 1.0 and cfg.optimizer in _UPDATE_NAMES


def describe_algorithm(cfg: TrainConfig, task=None) -> str:
    """The algorithm ``cfg`` runs, in one line named from the math: the gradient's
    estimator (Psi), the update, and the discount (``task``'s when ``cfg`` leaves it
    unset and a task is given). For example "REINFORCE: cost-to-go minus an MLP
    baseline (standardized), Adam (lr 0.003); discount 0.99 from each step".

    REINFORCE names the unbiased estimators (GAE lambda = 1) with Adam or SGD steps
    (`is_plain_reinforce`); natural-gradient steps and GAE(lambda < 1) advantages,
    biased unless the baseline is the exact value, are named as such.
    """
    lam = cfg.gae_lambda
    notes = ["standardized"] if cfg.estimator == "advantage" and cfg.normalize_advantages else []
    baseline = _BASELINE_NAMES.get(cfg.baseline)
    if cfg.estimator == "total":
        psi = "total cost"
        notes.insert(0, "form 1")
    elif cfg.estimator == "cost-to-go" or (baseline is None and lam == 1.0):
        psi = "cost-to-go"
        notes.insert(0, "form 2")
    elif lam == 1.0:
        psi = f"cost-to-go minus {baseline} baseline"
    else:
        psi = (f"GAE({lam:g}) advantages from {baseline} baseline" if baseline
               else f"GAE({lam:g}) advantages with b = 0")
        notes.append("biased: lambda < 1")
    if notes:
        psi += f" ({'; '.join(notes)})"
    step = [f"KL step {cfg.npg_delta:g}"] if cfg.optimizer == "npg" else [f"lr {cfg.lr:g}"]
    if cfg.log_std_lr:
        step.append(f"log-std lr {cfg.log_std_lr:g}")
    if cfg.lr_schedule != "constant":
        step.append(f"{cfg.lr_schedule} decay to 0")
    if cfg.max_grad_norm:
        step.append(f"gradient norm clipped at {cfg.max_grad_norm:g}")
    update = (f"{_UPDATE_NAMES.get(cfg.optimizer, 'natural gradient')} ({', '.join(step)})")
    discount = cfg.discount if cfg.discount is not None or task is None else task.discount
    frame = ("from each step" if cfg.discount_from == "step"
             else "from the start (the discounted objective's gradient)")
    gamma = ("the task's discount " + frame if discount is None
             else "undiscounted" if discount == 1.0 else f"discount {discount:g} {frame}")
    if lam < 1.0:
        return f"policy gradient with {psi}, {update}; {gamma}"
    name = "REINFORCE" if cfg.optimizer != "npg" else "natural-gradient REINFORCE"
    return f"{name}: {psi}, {update}; {gamma}"


RUN_CONFIG_HEADER = "# mjrl training configuration"


def to_toml(cfg: TrainConfig) -> str:
    """Serialize as flat TOML that `load_toml` reads back to an equal config.

    The ``[train]`` table lists the options section by section (`SECTIONS`), each
    under its help as a comment. TOML has no null: an option that is None (the
    task's value) is left out, with a comment saying so.
    """
    lines = [RUN_CONFIG_HEADER, f"# algorithm: {describe_algorithm(cfg)}", "[train]"]
    for section, title in SECTIONS.items():
        lines += ["", f"# --- {title} ---"]
        for f in fields(cfg):
            if f.metadata["section"] != section:
                continue
            value = getattr(cfg, f.name)
            lines.append(f"# {f.metadata.get('help', '')}")
            if value is None:
                lines.append(f"# {f.name}: unset, the task's value")
            else:
                lines.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def is_run_config(path: str | Path) -> bool:
    """Whether ``path`` is a ``config.toml`` that `to_toml` wrote: it lists every
    option of its run, so an option it leaves out is unset (None), not a default."""
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().rstrip("\n") == RUN_CONFIG_HEADER
    except (OSError, UnicodeDecodeError):
        return False


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):  # JSON's escapes are TOML's; TOML also forbids a raw DEL
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")
