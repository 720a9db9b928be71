"""Spec of `flow.py`: the paper's "Flow-matching policies" preliminaries (Eq. 2-5)."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from flow import euler_sample, interpolate, sample_tau, target_velocity, time_embedding
from strategies import action_chunks


@given(st.data(), st.integers(1, 4), st.integers(1, 6))
def test_straight_path_starts_at_noise_and_ends_at_data(data, B, H):
    noise = data.draw(action_chunks((B, H, 2)))
    actions = data.draw(action_chunks((B, H, 2)))
    torch.testing.assert_close(interpolate(noise, actions, torch.zeros(B)), noise)
    torch.testing.assert_close(interpolate(noise, actions, torch.ones(B)), actions)
    half = interpolate(noise, actions, torch.full((B,), 0.5))
    torch.testing.assert_close(half, (noise + actions) / 2)


@given(st.data(), st.integers(1, 25))
def test_euler_sampler_lands_on_the_data_along_the_straight_path(data, steps):
    noise = data.draw(action_chunks((2, 3, 2)))
    actions = data.draw(action_chunks((2, 3, 2)))
    u = target_velocity(noise, actions)
    taus = []

    def velocity(x, tau):
        taus.append(tau[0].item())
        return u

    out = euler_sample(velocity, noise, steps)
    torch.testing.assert_close(out, actions, rtol=1e-5, atol=1e-4)
    assert taus == pytest.approx([i / steps for i in range(steps)])


@given(st.data(), st.integers(1, 25))
def test_euler_sampler_follows_the_conditional_field_to_the_data(data, steps):
    """The field (A - x) / (1 - tau) of the straight path is followed exactly by Euler."""
    noise = data.draw(action_chunks((1, 4, 2)))
    actions = data.draw(action_chunks((1, 4, 2)))
    out = euler_sample(lambda x, tau: (actions - x) / (1 - tau[:, None, None]), noise, steps)
    torch.testing.assert_close(out, actions, rtol=1e-5, atol=1e-3)


def test_training_times_lie_in_the_open_unit_interval_skewed_to_noise():
    tau = sample_tau(20000, torch.Generator().manual_seed(0))
    assert tau.min() >= 0.0 and tau.max() <= 0.999
    # t ~ Beta(1.5, 1) has mean 0.6, so tau = 1 - (0.999 t + 0.001) has mean about 0.4
    assert abs(tau.mean().item() - (1 - (0.999 * 0.6 + 0.001))) < 0.01


def test_time_embedding_separates_nearby_times():
    e = time_embedding(torch.tensor([0.0, 0.01, 1.0]), 32)
    assert e.shape == (3, 32) and torch.isfinite(e).all()
    assert (e[0] - e[1]).abs().max() > 0.1


def test_flow_errors_name_the_argument():
    x = torch.zeros(2, 3, 1)
    with pytest.raises(ValueError, match="noise"):
        interpolate(torch.zeros(2, 4, 1), x, torch.zeros(2))
    with pytest.raises(ValueError, match="tau"):
        interpolate(x, x, torch.zeros(3))
    with pytest.raises(ValueError, match="steps"):
        euler_sample(lambda x, t: x, x, steps=0)
    with pytest.raises(ValueError, match="actions"):
        target_velocity(x, torch.full((2, 3, 1), float("inf")))


# -- known answers, computed by hand ---------------------------------------------------------


def test_known_answer_straight_path_eq_2_and_velocity_eq_3():
    noise, actions = torch.tensor([[[2.0]]]), torch.tensor([[[6.0]]])
    assert interpolate(noise, actions, torch.tensor([0.25])).item() == 3.0  # 0.75 * 2 + 0.25 * 6
    assert target_velocity(noise, actions).item() == 4.0


def test_known_answer_euler_steps_eq_5():
    # dx/dtau = x from x = 1 in two steps of 1/2: 1 -> 1.5 -> 2.25
    assert euler_sample(lambda x, tau: x, torch.ones(1, 1, 1), 2).item() == 2.25
    # dx/dtau = tau, evaluated at tau = 0 and 1/2: 0 + 0 + 0.5 * 0.5 = 0.25
    assert euler_sample(lambda x, tau: tau[:, None, None].expand_as(x), torch.zeros(1, 1, 1), 2).item() == 0.25


def test_known_answer_training_time_median_and_embedding():
    # the median of t ~ Beta(1.5, 1) is 0.5^(2/3) = 0.62996, so tau's is 1 - (0.999 * 0.62996 + 0.001) = 0.37067
    assert sample_tau(40001, torch.Generator().manual_seed(1)).median().item() == pytest.approx(0.37067, abs=0.005)
    # one frequency of period 4e-3: tau = 1e-3 is a quarter turn (sin 1, cos 0)
    torch.testing.assert_close(time_embedding(torch.tensor([1e-3]), 2), torch.tensor([[1.0, 0.0]]), atol=1e-6, rtol=0)


def test_known_answer_training_times_are_one_minus_the_shifted_beta_draw():
    # t = u^(1/1.5) * 0.999 + 0.001 on the generator's own uniform draws, tau = 1 - t: so tau <= 0.999
    u = torch.rand(6, generator=torch.Generator().manual_seed(3)).double()
    tau = sample_tau(6, torch.Generator().manual_seed(3))
    torch.testing.assert_close(tau.double(), 1 - (u ** (2 / 3) * 0.999 + 0.001), atol=1e-6, rtol=0)


def test_uniform_training_times_are_one_minus_the_shifted_uniform_draw_on_the_same_stream():
    u = torch.rand(6, generator=torch.Generator().manual_seed(3)).double()
    tau = sample_tau(6, torch.Generator().manual_seed(3), "uniform")
    torch.testing.assert_close(tau.double(), 1 - (u * 0.999 + 0.001), atol=1e-6, rtol=0)
    big = sample_tau(40001, torch.Generator().manual_seed(1), "uniform")
    assert big.min() >= 0.0 and big.max() <= 0.999 and big.median().item() == pytest.approx(0.4995, abs=0.005)
    with pytest.raises(ValueError, match="^dist: expected one of"):
        sample_tau(2, dist="normal")


def test_the_euler_sampler_takes_the_papers_ten_steps_by_default():
    taus = []
    euler_sample(lambda a, tau: taus.append(tau.flatten()[0].item()) or torch.zeros_like(a), torch.zeros(1, 2, 1))
    assert taus == pytest.approx([k / 10 for k in range(10)])


def test_known_answer_time_embedding_periods_run_geometrically_from_4e_3_to_4():
    # dim 6: periods 4e-3, sqrt(4e-3 * 4) = 0.12649 and 4. At tau = 1 the shortest has turned 250
    # times (sin 0, cos 1) and the longest a quarter (sin 1, cos 0); the middle one 7.9057 times.
    e = time_embedding(torch.tensor([1.0], dtype=torch.float64), 6)[0]
    middle = 2 * math.pi / (4e-3 * 4.0) ** 0.5
    expected = [0.0, math.sin(middle), 1.0, 1.0, math.cos(middle), 0.0]
    assert e.tolist() == pytest.approx(expected, abs=1e-6)
