"""Spec of `moh.py`: the paper's section "Mixture of Horizons" (Eq. 9-17).

Action chunk rearrangement (the horizon mask), the gated mixture (Eq. 12-13), the balance loss
(Eq. 14-16) and the per-horizon losses of Eq. (17), each against a slow loop reference.
"""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from moh import (balance_loss, check_horizons, fuse, gate_softmax, horizon_mask, horizons_from_stride,
                 implicit_step_weights, per_horizon_loss, uniform_alpha)
from strategies import action_chunks, gate_logits, horizon_problems, horizon_sets

# -- slow, obviously correct references --------------------------------------------------


def loop_gate_softmax(logits, horizons):
    B, N, H = logits.shape
    out = torch.zeros_like(logits, dtype=torch.float64)
    for b in range(B):
        for k in range(H):
            valid = [n for n in range(N) if k < horizons[n]]
            m = max(float(logits[b, n, k]) for n in valid)
            z = sum(math.exp(float(logits[b, n, k]) - m) for n in valid)
            for n in valid:
                out[b, n, k] = math.exp(float(logits[b, n, k]) - m) / z
    return out


def loop_balance_loss(alpha, horizons, eps=1e-10):
    B = alpha.shape[0]
    bounds = (0,) + tuple(horizons)
    cvs = []
    for i in range(1, len(bounds)):
        steps = range(bounds[i - 1], bounds[i])  # 0-based indices of (h_{i-1}, h_i]
        active = [n for n, h in enumerate(horizons) if h > bounds[i - 1]]
        if len(active) < 2 or not steps:  # one horizon, or the empty interval of a repeat
            continue
        usage = [sum(float(alpha[b, n, k]) for b in range(B) for k in steps) / (B * len(steps))
                 for n in active]
        mean = sum(usage) / len(usage)
        var = sum((u - mean) ** 2 for u in usage) / (len(usage) - 1)
        cvs.append(var / (mean**2 + eps))
    return sum(cvs) / len(cvs) if cvs else 0.0


# -- horizon sets and the mask -----------------------------------------------------------


@given(horizon_sets())
def test_horizon_mask_row_has_exactly_h_leading_trues(hs):
    mask = horizon_mask(hs)
    assert mask.shape == (len(hs), hs[-1]) and mask.dtype == torch.bool
    for n, h in enumerate(hs):
        assert mask[n, :h].all() and not mask[n, h:].any(), f"horizon_mask row {n} for h={h}"


@given(st.integers(1, 60), st.integers(1, 60))
def test_horizons_from_stride_is_every_multiple_up_to_h_max(h_max, stride):
    if h_max % stride:
        with pytest.raises(ValueError, match="stride"):
            horizons_from_stride(h_max, stride)
    else:
        hs = horizons_from_stride(h_max, stride)
        assert hs == tuple(range(stride, h_max + 1, stride)) and hs[-1] == h_max
        assert check_horizons(hs) == hs


def test_paper_default_horizon_set():
    assert horizons_from_stride(30, 3) == (3, 6, 9, 12, 15, 18, 21, 24, 27, 30)


# -- the gate (Eq. 12) -------------------------------------------------------------------


@given(st.data())
def test_gate_weights_are_a_distribution_over_valid_horizons(data):
    hs = data.draw(horizon_sets())
    alpha = gate_softmax(data.draw(gate_logits(hs)), hs)
    mask = horizon_mask(hs)
    assert (alpha >= 0).all()
    assert (alpha[:, ~mask] == 0).all(), "gate_softmax: invalid horizons must get exactly 0"
    torch.testing.assert_close(alpha.sum(1), torch.ones(alpha.shape[0], hs[-1]))


@given(st.data())
def test_gate_softmax_equals_loop_reference(data):
    hs = data.draw(horizon_sets())
    logits = data.draw(gate_logits(hs))
    torch.testing.assert_close(gate_softmax(logits, hs).double(), loop_gate_softmax(logits, hs))


@given(st.data())
def test_gate_weights_stay_finite_under_extreme_logits(data):
    hs = data.draw(horizon_sets())
    logits = data.draw(gate_logits(hs, elements=st.sampled_from([-1e4, 1e4, 0.0, 3e4, -3e4])))
    alpha = gate_softmax(logits, hs)
    assert torch.isfinite(alpha).all()
    torch.testing.assert_close(alpha.sum(1), torch.ones(alpha.shape[0], hs[-1]))


def test_uniform_alpha_is_one_over_active_count():
    alpha = uniform_alpha((1, 3), batch=2)
    assert torch.equal(alpha[0, :, 0], torch.tensor([0.5, 0.5]))
    assert torch.equal(alpha[1, :, 2], torch.tensor([0.0, 1.0]))


# -- the fusion (Eq. 13) -----------------------------------------------------------------


@given(horizon_problems())
def test_fusion_is_a_convex_combination_of_valid_horizons(problem):
    hs, alpha, per_h = problem
    fused = fuse(per_h, alpha)
    mask = horizon_mask(hs)[None, :, :, None]
    lo = torch.where(mask, per_h, torch.tensor(float("inf"))).amin(1)
    hi = torch.where(mask, per_h, torch.tensor(float("-inf"))).amax(1)
    assert (fused >= lo - 1e-4).all() and (fused <= hi + 1e-4).all()


@given(horizon_problems())
def test_fusion_equals_loop_reference(problem):
    hs, alpha, per_h = problem
    B, N, H, D = per_h.shape
    ref = torch.zeros(B, H, D)
    for b in range(B):
        for k in range(H):
            for n in range(N):
                if k < hs[n]:
                    ref[b, k] += alpha[b, n, k] * per_h[b, n, k]
    torch.testing.assert_close(fuse(per_h, alpha), ref, rtol=1e-5, atol=1e-4)


@given(st.data())
def test_fusion_of_agreeing_horizons_is_the_common_prediction(data):
    hs = data.draw(horizon_sets())
    alpha = gate_softmax(data.draw(gate_logits(hs, batch=2)), hs)
    common = data.draw(action_chunks((2, hs[-1], 2)))
    per_h = common[:, None].expand(-1, len(hs), -1, -1).clone()
    per_h[:, ~horizon_mask(hs)] = float("nan")  # padded slots must not leak, even as NaN
    torch.testing.assert_close(fuse(per_h, alpha), common, rtol=1e-5, atol=1e-4)


# -- the balance loss (Eq. 14-16) --------------------------------------------------------


@given(horizon_problems())
def test_balance_loss_equals_loop_reference_and_is_nonnegative(problem):
    hs, alpha, _ = problem
    loss = balance_loss(alpha, hs)
    assert loss.dim() == 0 and loss >= 0
    assert math.isclose(loss.item(), loop_balance_loss(alpha.double(), hs), rel_tol=1e-4, abs_tol=1e-6)


@given(horizon_sets(), st.integers(1, 4))
def test_balance_loss_is_zero_for_uniform_usage(hs, B):
    assert balance_loss(uniform_alpha(hs, B), hs).item() == pytest.approx(0.0, abs=1e-9)


@given(horizon_problems(), st.randoms())
def test_balance_loss_is_invariant_to_permuting_the_batch(problem, rnd):
    hs, alpha, _ = problem
    perm = list(range(alpha.shape[0]))
    rnd.shuffle(perm)
    torch.testing.assert_close(balance_loss(alpha[perm], hs), balance_loss(alpha, hs))


def test_balance_loss_penalises_a_collapsed_gate():
    hs = (2, 4)
    alpha = gate_softmax(torch.tensor([[[10.0] * 4, [-10.0] * 4]]), hs)
    assert balance_loss(alpha, hs) > 1.0  # one horizon takes everything: CV^2 = 2 for N = 2


def test_balance_loss_of_a_single_horizon_is_zero_with_a_graph():
    logits = torch.randn(2, 1, 5, requires_grad=True)
    loss = balance_loss(gate_softmax(logits, (5,)), (5,))
    loss.backward()
    assert loss.item() == 0.0 and logits.grad is not None


# -- per-horizon losses (Eq. 17) ---------------------------------------------------------


@given(st.data())
def test_per_horizon_loss_averages_the_first_h_steps_only(data):
    hs = data.draw(horizon_sets())
    err = data.draw(action_chunks((2, len(hs), hs[-1], 2))).abs()
    ref = torch.stack([err[:, n, :h].mean() for n, h in enumerate(hs)])
    err_padded = err.clone()
    err_padded[:, ~horizon_mask(hs)] = float("nan")
    torch.testing.assert_close(per_horizon_loss(err_padded, hs), ref, rtol=1e-5, atol=1e-5)


@given(st.data(), st.floats(0.0, 3.0))
def test_implicit_step_weights_reproduce_the_moh_objective_when_all_horizons_agree(data, lam):
    """The derivation in implicit_step_weights' docstring, checked: if every horizon makes the
    same per-step error, L_mix + lam * L_ind equals the reweighted mean error times (1 + lam N)."""
    hs = data.draw(horizon_sets())
    B, N, H, D = 2, len(hs), hs[-1], 2
    err = data.draw(action_chunks((B, H, D))).abs()
    moh_objective = err.mean() + lam * per_horizon_loss(err[:, None].expand(B, N, H, D), hs).sum()
    w = implicit_step_weights(hs, lam)
    reweighted = (w[:, None] * err).mean() * (1 + lam * N)
    torch.testing.assert_close(reweighted, moh_objective, rtol=1e-4, atol=1e-4)
    assert w.mean().item() == pytest.approx(1.0, abs=1e-5)
    assert (w[1:] <= w[:-1] + 1e-6).all(), "later steps never weigh more than earlier ones"


def test_implicit_step_weights_of_the_paper_set_favour_the_first_three_steps():
    w = implicit_step_weights(horizons_from_stride(30, 3))
    assert w[:3].tolist() == pytest.approx([2.7536] * 3, abs=1e-3)  # (1/30 + (1/3)(1 + ... + 1/10)) * 30/11
    assert w[-3:].tolist() == pytest.approx([0.1818] * 3, abs=1e-3)  # (1/30 + 1/30) * 30/11
    torch.testing.assert_close(implicit_step_weights((30,)), torch.ones(30))  # one horizon: unweighted


def test_a_repeated_horizon_adds_no_interval_to_the_balance_loss():
    hs = (30,) * 3
    alpha = gate_softmax(torch.tensor([[[2.0] * 30, [0.0] * 30, [0.0] * 30]]), hs)
    usage = alpha.mean(dim=(0, 2))
    expected = usage.var() / usage.mean() ** 2  # one interval (0, 30] with three active copies
    torch.testing.assert_close(balance_loss(alpha, hs), expected)


# -- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [(), (3, 2), (5, 2), (0, 4), (1.0, 2), (True, 2), "abc", None])
def test_check_horizons_rejects_bad_sets_naming_the_argument(bad):
    with pytest.raises(ValueError, match="horizons"):
        check_horizons(bad)


@pytest.mark.parametrize("h_max, stride, name", [(0, 1, "h_max"), (6, 0, "stride"), (7, 2, "stride")])
def test_horizons_from_stride_rejects_bad_values(h_max, stride, name):
    with pytest.raises(ValueError, match=name):
        horizons_from_stride(h_max, stride)


def test_shape_and_finiteness_errors_name_the_argument():
    hs = (2, 4)
    with pytest.raises(ValueError, match="logits"):
        gate_softmax(torch.zeros(1, 3, 4), hs)
    with pytest.raises(ValueError, match="logits"):
        gate_softmax(torch.full((1, 2, 4), float("nan")), hs)
    with pytest.raises(ValueError, match="alpha"):
        fuse(torch.zeros(1, 2, 4, 2), torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="alpha"):
        balance_loss(torch.zeros(1, 2, 5), hs)
    with pytest.raises(ValueError, match="error"):
        per_horizon_loss(torch.zeros(1, 2, 4), hs)
    with pytest.raises(ValueError, match="lambda_ind"):
        implicit_step_weights(hs, -1.0)


# -- known answers, computed by hand (one per equation, whatever hypothesis draws) -------------


def test_known_answer_horizon_mask_and_active_counts_eq_10():
    from moh import active_counts

    assert horizon_mask((2, 4)).tolist() == [[True, True, False, False], [True, True, True, True]]
    assert active_counts((1, 3, 3)).tolist() == [3, 2, 2]


def test_known_answer_gate_softmax_eq_12_and_fusion_eq_13():
    # horizons (1, 3): step 0 has both horizons, steps 1-2 only h = 3
    logits = torch.tensor([[[0.0, 5.0, 5.0], [math.log(3.0), 7.0, -2.0]]])
    alpha = gate_softmax(logits, (1, 3))
    torch.testing.assert_close(alpha, torch.tensor([[[0.25, 0.0, 0.0], [0.75, 1.0, 1.0]]]))
    per_h = torch.tensor([[[4.0, 99.0, 99.0], [8.0, 2.0, -1.0]]])[..., None]  # 99: padded, ignored
    torch.testing.assert_close(fuse(per_h, alpha), torch.tensor([[[7.0], [2.0], [-1.0]]]))  # 0.25*4 + 0.75*8


def test_known_answer_balance_loss_eq_14_to_16():
    # horizons (1, 2, 3), one sample. Interval (0, 1]: usage (0.2, 0.3, 0.5), mean 1/3, unbiased
    # variance 0.02333, CV^2 = 0.21; (1, 2]: usage (0.25, 0.75), variance 0.125, CV^2 = 0.5;
    # (2, 3] has one active horizon and is skipped; L_bal = mean(0.21, 0.5) = 0.355 (Eq. 15).
    alpha = torch.tensor([[[0.2, 0.0, 0.0], [0.3, 0.25, 0.0], [0.5, 0.75, 1.0]]])
    assert balance_loss(alpha, (1, 2, 3)).item() == pytest.approx(0.355, abs=1e-6)
    # the usage of Eq. (14) is a mean over the batch: (0.25, 0.75) and (0.5, 0.5) at step 0 give
    # usage (0.375, 0.625), variance 0.03125 over mean^2 0.25: CV^2 = 0.125
    two = torch.tensor([[[0.25, 0.0], [0.75, 1.0]], [[0.5, 0.0], [0.5, 1.0]]])
    assert balance_loss(two, (1, 2)).item() == pytest.approx(0.125, abs=1e-6)


def test_known_answer_per_horizon_loss_and_step_weights_eq_17():
    err = torch.tensor([[[3.0, 100.0, 100.0], [1.0, 2.0, 6.0]]])[..., None]  # horizons (1, 3)
    torch.testing.assert_close(per_horizon_loss(err, (1, 3)), torch.tensor([3.0, 3.0]))
    # (2, 4): step weights 1/4 + (1/2 + 1/4, 1/2 + 1/4, 1/4, 1/4) = (1, 1, 0.5, 0.5), mean 0.75
    torch.testing.assert_close(implicit_step_weights((2, 4)), torch.tensor([4 / 3, 4 / 3, 2 / 3, 2 / 3]))


def test_known_answer_gate_head_is_a_bias_free_linear_map_without_noise_at_eval():
    from moh import GateHead

    gate = GateHead(2).eval()
    with torch.no_grad():
        gate.logit.weight.copy_(torch.tensor([[2.0, -1.0]]))
    assert gate(torch.tensor([[3.0, 4.0]])).tolist() == [2.0]


# -- what mutation testing found the suite let through (benchmarks/mutate.py, docs/mutation.md) --


def test_known_answer_an_empty_interval_between_repeated_horizons_is_not_averaged_in():
    # horizons (1, 1, 2, 3): the interval (1, 1] between the repeats has no step but two active
    # horizons (2 and 3); it must not enter the mean of Eq. (15) as a CV^2 of 0. (0, 1]: usage
    # (0.1, 0.1, 0.4, 0.4), variance 0.03 over mean^2 0.0625: 0.48; (1, 2]: (0.25, 0.75): 0.5.
    alpha = torch.tensor([[[0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [0.4, 0.25, 0.0], [0.4, 0.75, 1.0]]])
    assert balance_loss(alpha, (1, 1, 2, 3)).item() == pytest.approx((0.48 + 0.5) / 2, abs=1e-6)


def test_known_answer_eps_enters_the_cv2_denominator_eq_16():
    # usage (0.25, 0.75): variance 0.125, mean^2 0.25; with eps = 0.25, CV^2 = 0.125 / 0.5
    alpha = torch.tensor([[[0.25, 0.0], [0.75, 1.0]]])
    assert balance_loss(alpha, (1, 2), eps=0.25).item() == pytest.approx(0.25, abs=1e-6)


def test_the_losses_gradients_match_finite_differences():
    # an analytic gradient with a term cut from the graph (a detached mean, a detached sum) fails here
    hs = (2, 3, 5)
    logits = torch.randn(2, 3, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(0), requires_grad=True)
    assert torch.autograd.gradcheck(lambda g: balance_loss(gate_softmax(g, hs), hs), (logits,))
    # and in alpha itself, off the softmax's simplex, where the mean usage of an interval moves too
    alpha = gate_softmax(logits.detach(), hs).clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: balance_loss(a, hs), (alpha,))
    err = torch.rand(2, 3, 5, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1), requires_grad=True)
    assert torch.autograd.gradcheck(lambda e: per_horizon_loss(e, hs), (err,))


def test_known_answer_gate_noise_in_training_is_softplus_plus_a_floor_times_a_normal_draw():
    from moh import GateHead

    gate = GateHead(2).train()
    with torch.no_grad():
        gate.logit.weight.copy_(torch.tensor([[2.0, -1.0]]))
        gate.noise_std.weight.copy_(torch.tensor([[0.5, 0.0]]))
        gate.noise_std.bias.fill_(0.2)
    hidden = torch.tensor([[3.0, 4.0], [1.0, -2.0]])
    torch.manual_seed(7)
    g = gate(hidden)
    torch.manual_seed(7)
    draw = torch.randn(2)
    std = torch.nn.functional.softplus(torch.tensor([1.7, 0.7])) + 0.01  # 0.5 * x_0 + 0.2, plus the floor
    torch.testing.assert_close(g, torch.tensor([2.0, 4.0]) + std * draw)


def test_known_answer_interval_matrix_eq_14():
    from moh import interval_matrix

    # horizons (2, 3, 3): intervals (0, 2] (two steps, each 1/2), (2, 3] (one step), and the empty (3, 3]
    steps, active = interval_matrix((2, 3, 3))
    torch.testing.assert_close(steps, torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]))
    assert active.tolist() == [[True, True, True], [False, True, True], [False, False, False]]


def test_known_answer_the_usage_handed_to_reduce_usage_is_the_batch_mean_of_eq_14():
    # (1, 2), two samples: step 0 weights (0.25, 0.75) and (0.5, 0.5) -> usage row (0.375, 0.625);
    # step 1 is h=2 alone -> (0, 1)
    alpha = torch.tensor([[[0.25, 0.0], [0.75, 1.0]], [[0.5, 0.0], [0.5, 1.0]]])
    seen = []
    balance_loss(alpha, (1, 2), reduce_usage=lambda u: seen.append(u.detach().clone()) or u)
    torch.testing.assert_close(seen[0], torch.tensor([[0.375, 0.625], [0.0, 1.0]]))


def test_the_balance_loss_keeps_its_gradient_through_reduce_usage():
    # under data parallelism the all-reduced usage must still carry the gradient to the gate
    hs = (2, 3, 5)
    logits = torch.randn(2, 3, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(2), requires_grad=True)
    assert torch.autograd.gradcheck(lambda g: balance_loss(gate_softmax(g, hs), hs, reduce_usage=lambda u: 1.0 * u),
                                    (logits,))
