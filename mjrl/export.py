"""A trained policy as a file that runs without mjrl: ONNX or TorchScript.

The file maps raw observations to the deterministic (mean) action, the
observation normalizer included, for a batch of any size:

============================  ==================================================
policy                        inputs -> outputs
============================  ==================================================
mlp, linear (any noise)       ``obs [N, obs_dim] float64`` -> ``action [N, act_dim] float32``
time-varying, open-loop       ``obs``, ``step [N] int64`` (the control step h of the
                              episode, from 0) -> ``action``
gru                           ``obs``, ``memory [N, size] float32`` (zeros at the
                              episode start) -> ``action``, ``next_memory``
lstm                          ``obs``, ``memory``, ``cell [N, size]`` -> ``action``,
                              ``next_memory``, ``next_cell``
============================  ==================================================

Observations are float64, as the simulator gives them; the normalizer works in
float64 as in training, then the policy in float32. The layers are the
policy's own (``torch.nn.functional.linear`` on the whole batch), so the file
agrees with `mjrl.deploy.TrainedPolicy.act` to float32 rounding (`check_file`
measures it over an episode). ONNX needs the ``export`` extra (``pip install
'mjrl[export]'``: onnx, onnxscript, onnxruntime); TorchScript needs only torch
(torch 2.13 marks ``torch.jit`` deprecated; the file still loads with
``torch.jit.load``). The correlated-noise MLP's mean action is the MLP's, so it
exports as one.
"""

from __future__ import annotations

import contextlib
import copy
import io
import logging
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mjrl.deploy import TrainedPolicy
from mjrl.errors import ExportError
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import OpenLoopGaussian, RecurrentGaussian, TimeVaryingGaussian

FORMATS = {"onnx": ".onnx", "torchscript": ".torchscript.pt"}
EXTRA = "pip install 'mjrl[export]'"


class _Normalize(nn.Module):
    """The normalizer's map, float64 in, float32 out (`ObsNormalizer.forward`)."""

    def __init__(self, normalizer: ObsNormalizer):
        super().__init__()
        self.active = bool(normalizer.enabled and float(normalizer.count) > 0)
        self.register_buffer("mean", normalizer.mean.detach().clone())
        self.register_buffer("std", torch.sqrt(normalizer.var.detach() + normalizer.eps))
        self.clip = float(normalizer.clip)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.active:
            obs = ((obs - self.mean) / self.std).clamp(-self.clip, self.clip)
        return obs.float()


class MeanAction(nn.Module):
    """A memoryless policy: obs -> mu(normalize(obs))."""

    inputs, outputs = ("obs",), ("action",)

    def __init__(self, trained: TrainedPolicy):
        super().__init__()
        self.normalize, self.policy = _Normalize(trained.normalizer), trained.policy

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy.distribution(self.normalize(obs))[0]


class TimedMeanAction(MeanAction):
    """A time-indexed policy: (obs, step h) -> mu(normalize(obs), h)."""

    inputs = ("obs", "step")

    def forward(self, obs: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        return self.policy.distribution(self.normalize(obs), step)[0]


class RecurrentMeanAction(MeanAction):
    """A GRU or LSTM policy, one step: (obs, memory[, cell]) -> (action, memory'[, cell'])."""

    def __init__(self, trained: TrainedPolicy):
        super().__init__(trained)
        self.lstm = self.policy.cell == "lstm"
        self.inputs = ("obs", "memory", "cell") if self.lstm else ("obs", "memory")
        self.outputs = (("action", "next_memory", "next_cell") if self.lstm
                        else ("action", "next_memory"))

    def forward(self, obs: torch.Tensor, memory: torch.Tensor,
                cell: torch.Tensor | None = None):
        p, rnn = self.policy, self.policy.rnn
        gi = nn.functional.linear(self.normalize(obs), rnn.weight_ih_l0, rnn.bias_ih_l0)
        gh = nn.functional.linear(memory, rnn.weight_hh_l0, rnn.bias_hh_l0)
        z, c, _ = p._cell_update(gi, gh, memory, cell if self.lstm else None)
        action = p.mean_layer(z)
        return (action, z, c) if self.lstm else (action, z)


def deterministic_module(trained: TrainedPolicy) -> MeanAction:
    """The module a file holds: raw observations (and the step or memory) -> mean action.
    Its weights are a copy without gradients: the file is for acting only."""
    policy = trained.policy
    if isinstance(policy, RecurrentGaussian):
        module = RecurrentMeanAction(trained)
    elif isinstance(policy, (TimeVaryingGaussian, OpenLoopGaussian)):
        module = TimedMeanAction(trained)
    else:
        module = MeanAction(trained)
    module.policy = copy.deepcopy(policy).requires_grad_(False)
    return module.eval()


def example_inputs(module: MeanAction, trained: TrainedPolicy, n: int,
                   rng: np.random.Generator | None = None) -> tuple[torch.Tensor, ...]:
    """Inputs for ``n`` rows: observations spread over the normalizer's statistics
    (mean +- 2 std), steps in [0, 50), memories in (-1, 1)."""
    rng = rng or np.random.default_rng(0)
    norm = trained.normalizer
    scale = torch.sqrt(norm.var).numpy() if float(norm.count) > 0 else np.ones(trained.obs_dim)
    obs = norm.mean.numpy() + 2.0 * scale * rng.uniform(-1, 1, (n, trained.obs_dim))
    out = [torch.from_numpy(obs)]
    for name in module.inputs[1:]:
        if name == "step":
            out.append(torch.from_numpy(rng.integers(0, 50, n)))
        else:
            size = trained.policy.size
            out.append(torch.from_numpy(rng.uniform(-1, 1, (n, size)).astype(np.float32)))
    return tuple(out)


@contextlib.contextmanager
def _quiet():
    """The exporters' progress lines and deprecation notes, kept off the user's terminal."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        try:
            yield
        finally:
            logger.setLevel(level)


def export(trained: TrainedPolicy, path: str | Path, fmt: str) -> Path:
    """Write ``trained`` as an ONNX (``fmt="onnx"``) or TorchScript file at ``path``."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    module = deterministic_module(trained)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    example = example_inputs(module, trained, 2)  # 2 rows: a batch axis, not a constant 1
    with torch.no_grad(), _quiet():
        if fmt == "torchscript":
            torch.jit.trace(module, example).save(str(path))
        else:
            _export_onnx(module, example, path, trained)
    return path


def _export_onnx(module: MeanAction, example, path: Path, trained: TrainedPolicy) -> None:
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError:
        raise ExportError(f"--format onnx needs the onnx exporter: {EXTRA}") from None
    batch = torch.export.Dim("batch")
    shapes = tuple({0: batch} for _ in module.inputs)
    program = torch.onnx.export(module, example, dynamo=True, input_names=list(module.inputs),
                                output_names=list(module.outputs), dynamic_shapes=shapes,
                                verbose=False)
    program.model.metadata_props.update({
        "mjrl.task": trained.task, "mjrl.iteration": str(trained.iteration),
        "mjrl.policy": trained.config.policy})
    program.save(str(path))


def load_file(path: str | Path):
    """An exported file as a function of its inputs (tensors) returning its outputs
    (numpy arrays): onnxruntime for a ``.onnx`` file, ``torch.jit.load`` otherwise."""
    path = Path(path)
    if path.suffix == ".onnx":
        try:
            import onnxruntime
        except ImportError:
            raise ExportError(f"running an ONNX file needs onnxruntime: {EXTRA}") from None
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]
        return lambda *xs: session.run(None, {n: x.numpy() for n, x in zip(names, xs,
                                                                           strict=True)})
    loaded = torch.jit.load(str(path))

    def run(*xs):
        with torch.no_grad():
            out = loaded(*xs)
        return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]

    return run


def check_file(path: str | Path, trained: TrainedPolicy, n: int = 16, steps: int = 20
               ) -> float:
    """The largest difference between the file's actions and `TrainedPolicy.act`'s over
    an episode of ``steps`` control steps of ``n`` rows (observations spread over the
    normalizer's statistics; the file's memory carried from step to step), relative
    for actions larger than 1: max |a_file - a| / max(1, |a|), float32 rounding
    when the file is sound."""
    module = deterministic_module(trained)
    run = load_file(path)
    rng = np.random.default_rng(1)
    memory = [torch.zeros(n, trained.policy.size) for _ in module.inputs[1:]
              if isinstance(module, RecurrentMeanAction)]
    largest = 0.0
    trained.reset()
    try:
        for h in range(steps):
            obs = example_inputs(module, trained, n, rng)[0]
            want = trained.act(obs.numpy())
            extra = ([torch.full((n,), h, dtype=torch.long)]
                     if isinstance(module, TimedMeanAction) else memory)
            got = run(obs, *extra)
            memory = [torch.from_numpy(m) for m in got[1:]]
            scale = np.maximum(1.0, np.abs(want))
            largest = max(largest, float((np.abs(got[0] - want) / scale).max()))
    finally:
        trained.reset()
    return largest


__all__ = ["FORMATS", "check_file", "deterministic_module", "example_inputs", "export",
           "load_file"]
