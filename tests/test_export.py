"""mjrl export: ONNX and TorchScript files that act as the trained policy does."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from test_deploy import trained_checkpoint

import mjrl
from mjrl import cli
from mjrl.errors import ExportError
from mjrl.export import FORMATS, export

onnxruntime = pytest.importorskip("onnxruntime")


def runner(path):
    """The file run by its own runtime: onnxruntime or torch.jit.load."""
    if path.suffix == ".onnx":
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]
        return names, lambda *xs: session.run(None, dict(zip(names, xs, strict=True)))
    module = torch.jit.load(str(path))
    names = [a.name for a in module.forward.schema.arguments[1:]]

    def run(*xs):
        out = module(*(torch.from_numpy(x) for x in xs))
        return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]

    return names, run


@pytest.mark.parametrize("kind,fmt", [
    ("mlp", "onnx"), ("time-varying", "onnx"), ("lstm", "onnx"),
    ("mlp", "torchscript"), ("linear", "torchscript"), ("time-varying", "torchscript"),
    ("open-loop", "torchscript"), ("gru", "torchscript"), ("lstm", "torchscript"),
])
def test_file_gives_the_policys_actions_over_an_episode(tmp_path, kind, fmt):
    """Raw observations in (the normalizer is in the file), the mean action out, to 1e-5,
    over 25 steps of a batch of 7 episodes; the step index or the memory is the file's
    input, and its memory output is fed back."""
    trained_checkpoint(tmp_path, task="reacher", policy=kind, horizon=40, hidden=[32, 32],
                       rnn_size=16)
    policy = mjrl.load_policy(tmp_path)
    path = export(policy, tmp_path / f"policy{FORMATS[fmt]}", fmt)
    names, run = runner(path)
    rng = np.random.default_rng(0)
    mean, std = policy.normalizer.mean.numpy(), np.sqrt(policy.normalizer.var.numpy())
    memory = [np.zeros((7, 16), np.float32) for n in names if n in ("memory", "cell")]
    policy.reset()
    for h in range(25):
        obs = mean + 2 * std * rng.standard_normal((7, policy.obs_dim))
        want = policy.act(obs)
        extra = [np.full(7, h, dtype=np.int64)] if "step" in names else memory
        got = run(obs, *extra)
        memory = got[1:]
        np.testing.assert_allclose(got[0], want, rtol=1e-5, atol=1e-5)
    assert names[0] == "obs" and np.abs(want).max() > 0.1


def test_the_command_writes_and_checks_the_file(tmp_path, capsys):
    trained_checkpoint(tmp_path, task="pendulum-swingup", hidden=[8])
    assert cli.main(["export", str(tmp_path), "--format", "torchscript"]) == 0
    out = capsys.readouterr().out
    assert f"{tmp_path}/policy.torchscript.pt" in out and "obs -> action" in out
    assert cli.main(["export", str(tmp_path / "checkpoint.pt"), "--out",
                     str(tmp_path / "p.onnx")]) == 0
    assert "largest difference" in capsys.readouterr().out
    names, run = runner(tmp_path / "p.onnx")
    assert names == ["obs"] and run(np.zeros((3, 3)))[0].shape == (3, 1)
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "p.onnx")).metadata_props}
    assert meta["mjrl.task"] == "pendulum-swingup" and meta["mjrl.policy"] == "mlp"


def test_missing_exporter_and_bad_runs_are_one_line(tmp_path, capsys, monkeypatch):
    trained_checkpoint(tmp_path, task="pendulum-swingup", hidden=[8])
    monkeypatch.setitem(sys.modules, "onnxscript", None)  # as if not installed
    with pytest.raises(ExportError, match=r"mjrl\[export\]"):
        export(mjrl.load_policy(tmp_path), tmp_path / "p.onnx", "onnx")
    assert cli.main(["export", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'mjrl[export]'" in err
    assert cli.main(["export", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err
