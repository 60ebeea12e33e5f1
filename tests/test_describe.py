"""describe_algorithm names what a config runs; `mjrl train` prints it and config.toml holds it."""

from __future__ import annotations

import pytest

from mjrl import registry
from mjrl.config import TrainConfig, describe_algorithm, for_task, is_plain_reinforce

TINY = ["--iterations", "2", "--batch-episodes", "2", "--horizon", "10", "--threads", "1",
        "--eval-episodes", "1", "--record-episodes", "0", "--no-progress"]


@pytest.mark.parametrize("config, says", [
    (TrainConfig(discount=0.99),
     "REINFORCE: cost-to-go minus an MLP baseline (standardized), Adam (lr 0.003); "
     "discount 0.99 from each step"),
    (TrainConfig(estimator="total", optimizer="sgd", lr=1e-3, discount_from="start",
                 discount=0.9),
     "REINFORCE: total cost (form 1), SGD (lr 0.001); discount 0.9 from the start (the "
     "discounted objective's gradient)"),
    (TrainConfig(estimator="cost-to-go", discount=1.0, lr=0.01, lr_schedule="linear"),
     "REINFORCE: cost-to-go (form 2), Adam (lr 0.01, linear decay to 0); undiscounted"),
    (TrainConfig(baseline="none", discount=1.0),
     "REINFORCE: cost-to-go (form 2; standardized), Adam (lr 0.003); undiscounted"),
    (TrainConfig(baseline="time-mean", normalize_advantages=False, max_grad_norm=1.0,
                 log_std_lr=0.01),
     "REINFORCE: cost-to-go minus a time-mean baseline, Adam (lr 0.003, log-std lr 0.01, "
     "gradient norm clipped at 1); the task's discount from each step"),
    (TrainConfig(optimizer="npg", baseline="linear", npg_delta=0.02),
     "natural-gradient REINFORCE: cost-to-go minus a linear baseline (standardized), natural "
     "gradient (KL step 0.02); the task's discount from each step"),
    (TrainConfig(optimizer="npg", gae_lambda=0.95, discount=0.98),
     "policy gradient with GAE(0.95) advantages from an MLP baseline (standardized; biased: "
     "lambda < 1), natural gradient (KL step 0.05); discount 0.98 from each step"),
    (TrainConfig(gae_lambda=0.5, baseline="none", normalize_advantages=False),
     "policy gradient with GAE(0.5) advantages with b = 0 (biased: lambda < 1), Adam "
     "(lr 0.003); the task's discount from each step"),
])
def test_describe_names_the_estimator_the_update_and_the_discount(config, says):
    assert describe_algorithm(config.validate()) == says


def test_plain_reinforce_is_lambda_one_with_adam_or_sgd():
    assert is_plain_reinforce(TrainConfig())
    assert is_plain_reinforce(TrainConfig(optimizer="sgd", estimator="total"))
    assert not is_plain_reinforce(TrainConfig(gae_lambda=0.95))
    assert not is_plain_reinforce(TrainConfig(optimizer="npg"))


def test_the_task_gives_the_discount_a_config_leaves_unset():
    """The default task's tuned defaults are not REINFORCE: GAE(0.95) and npg."""
    task = registry.make("cartpole-swingup")
    cfg = for_task("cartpole-swingup")
    text = describe_algorithm(cfg, task)
    assert text.startswith("policy gradient with GAE(0.95)") and "natural gradient" in text
    assert text.endswith("discount 0.98 from each step")  # the tuned discount
    unset = TrainConfig(task="cartpole-swingup")
    assert describe_algorithm(unset, task).endswith(f"discount {task.discount:g} from each step")
    assert not is_plain_reinforce(cfg)


def test_train_prints_the_algorithm_first_and_config_toml_names_it(run_mjrl, tmp_path):
    proc = run_mjrl("train", "pendulum-swingup", "--optimizer", "adam", "--gae-lambda", "1",
                    "--out", "run", *TINY, check=True)
    line = ("algorithm: REINFORCE: cost-to-go minus an MLP baseline (standardized), Adam "
            "(lr 0.003); discount 0.95 from each step")
    assert proc.stdout.splitlines()[0] == line
    assert (tmp_path / "run" / "config.toml").read_text().splitlines()[1] == "# " + line
    proc = run_mjrl("train", "--resume", "run", "--iterations", "3", "--no-progress",
                    check=True)
    assert proc.stdout.splitlines()[0] == line
    proc = run_mjrl("train", "pendulum-swingup", "--out", "npg", *TINY, check=True)
    assert proc.stdout.splitlines()[0].startswith(
        "algorithm: policy gradient with GAE(0.95) advantages")
