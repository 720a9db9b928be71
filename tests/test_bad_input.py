"""Bad input gets a clear error (the project's promise for every public function): each case
raises a ValueError (or gymnasium's ResetNeeded) naming the argument, before any silent NaN,
broadcast or deep reshape error; and a training run that diverges says so in its own words."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from evidence import tables
import experts
import toy_env
from experiment import training
from experiment.data import build_dataset
from flow import euler_sample
from moh import NonFiniteError, balance_loss, per_horizon_loss
from policy import MoHPolicy, PolicyConfig

HS = (2, 4)


def policy(objective="flow"):
    torch.manual_seed(0)
    return MoHPolicy(PolicyConfig(obs_dim=3, act_dim=2, horizons=HS, width=8, depth=1, heads=2, objective=objective))


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_an_empty_batch_is_refused_by_predict_and_loss(objective):
    p = policy(objective)
    with pytest.raises(ValueError, match=r"obs: expected shape \(B >= 1"):
        p.predict(torch.zeros(0, 3))
    with pytest.raises(ValueError, match=r"obs: expected shape \(B >= 1"):
        p.loss(torch.zeros(0, 3), torch.zeros(0, 4, 2))


def test_a_float64_observation_is_refused_naming_obs():
    with pytest.raises(ValueError, match="obs: expected dtype torch.float32"):
        policy().predict(torch.zeros(2, 3, dtype=torch.float64))


def test_obs_and_actions_of_different_batch_sizes_are_refused():
    with pytest.raises(ValueError, match="obs, actions: expected the same batch size, got 3 and 2"):
        policy().loss(torch.zeros(3, 3), torch.zeros(2, 4, 2))


def test_a_huge_observation_is_reported_as_obs_not_as_the_gate_logits():
    with pytest.raises(NonFiniteError, match=r"^obs: its encoding contains NaN or inf \(max \|obs\| = 1e\+30\)"):
        policy().predict(torch.full((1, 3), 1e30))


def test_only_non_finite_values_raise_the_error_a_trainer_reads_as_divergence():
    with pytest.raises(NonFiniteError, match="^obs: contains NaN or inf"):
        policy().predict(torch.full((1, 3), float("nan")))
    with pytest.raises(ValueError, match="obs: expected 2 dims") as shape_error:
        policy().predict(torch.zeros(3))
    assert not isinstance(shape_error.value, NonFiniteError) and issubclass(NonFiniteError, ValueError)


def test_regression_predict_refuses_noise_it_would_ignore():
    with pytest.raises(ValueError, match="noise: a regression policy"):
        policy("regression").predict(torch.zeros(1, 3), noise=torch.zeros(1, 4, 2))


def test_balance_loss_and_per_horizon_loss_refuse_empty_batches_and_actions():
    with pytest.raises(ValueError, match="alpha: expected a batch of at least 1 row"):
        balance_loss(torch.zeros(0, 2, 4), HS)
    for shape in [(0, 2, 4, 2), (3, 2, 4, 0)]:
        with pytest.raises(ValueError, match="error: expected B >= 1 and D >= 1"):
            per_horizon_loss(torch.zeros(shape), HS)


def test_euler_sample_refuses_a_velocity_of_the_wrong_shape_instead_of_broadcasting():
    with pytest.raises(ValueError, match=r"velocity_fn: expected a tensor of the noise's shape \(2, 4, 1\)"):
        euler_sample(lambda x, tau: torch.zeros(2, 4, 3), torch.zeros(2, 4, 1))


def test_render_before_reset_and_step_after_the_end_need_a_reset():
    env = toy_env.make("reach", render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded, match="render"):
        env.render()
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        done = terminated or truncated
    with pytest.raises(gym.error.ResetNeeded, match="after the episode ended"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=1)
    env.step(np.zeros(2, np.float32))  # a reset makes it usable again


def test_the_average_of_an_all_zero_row_has_a_real_interval():
    run = {"name": "x", "execution": "fixed", "r": None, "n_exec": 5, "episodes_per_task": 100,
           "success": {"a": 0.0, "b": 0.0}, "avg_success": 0.0, "throughput": 5.0}
    row = tables.success_table([run], ["a", "b"]).splitlines()[-1]
    assert row.split(" | ")[3] == "0.0 [0, 2]", row  # Wilson on the 200 pooled episodes: [0, 1.9 %]


def test_a_diverging_run_ends_with_its_own_non_finite_loss_line():
    class Cfg:
        lr, min_lr, warmup_steps, train_steps, batch_size = 1e4, 1e-5, 1, 40, 8
        weight_decay, grad_clip, balance_stats, ema, tau_dist = 0.0, 1e9, "global", 0.0, "beta"

    demos = experts.collect_demos("reach", 2)
    obs, chunks = build_dataset(demos, 4)
    pcfg = PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=2, horizons=HS, width=8, depth=1, heads=2)
    with pytest.raises(FloatingPointError, match=r"x: loss became non-finite at step \d+ .*lower --lr"):
        training.train_policy(pcfg, obs, chunks, Cfg(), seed=0, name="x", log=training.Log(main=False))
