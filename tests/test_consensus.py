"""Spec of `consensus.py`: section "Dynamic Inference via Horizon Consensus" (Algorithm 1)
and CogACT's adaptive temporal ensemble (section "Comparison with Temporal Ensemble Strategy")."""

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from consensus import AdaptiveTemporalEnsemble, consensus_length, disagreement
from moh import fuse, gate_softmax
from strategies import action_chunks, gate_logits, horizon_problems, horizon_sets


def loop_disagreement(per_h, fused, alpha, horizons):
    B, N, H, D = per_h.shape
    out = torch.zeros(B, H)
    for b in range(B):
        for k in range(H):
            for n, h in enumerate(horizons):
                if k < h:  # Alg. 1, line 4: the active horizons H_k
                    out[b, k] += alpha[b, n, k] * (fused[b, k] - per_h[b, n, k]).abs().sum()
    return out


def loop_consensus_length(d, horizons, n, m, r):
    """Algorithm 1, lines 7-14, with the paper's 1-based k."""
    H = horizons[-1]
    thres = sum(d[:n]) / n * r
    K = n
    for k in range(n + 1, H + 1):
        active = sum(1 for h in horizons if k <= h)
        if active < m or d[k - 1] > thres:
            break
        K = k
    return K


@st.composite
def consensus_problems(draw):
    hs = draw(horizon_sets(max_h=16, max_n=6))
    H = hs[-1]
    B = draw(st.integers(1, 4))
    d = torch.tensor(draw(st.lists(st.floats(0, 5, width=32), min_size=B * H, max_size=B * H)))
    n = draw(st.integers(1, H))
    m = draw(st.integers(1, len(hs) + 1))
    r = draw(st.floats(0.1, 3.0))
    return hs, d.reshape(B, H), n, m, r


@given(horizon_problems())
def test_disagreement_equals_loop_reference_and_ignores_padded_slots(problem):
    hs, alpha, per_h = problem
    fused = fuse(per_h, alpha)
    torch.testing.assert_close(disagreement(per_h, fused, alpha),
                               loop_disagreement(per_h, fused, alpha, hs), rtol=1e-4, atol=1e-3)


@given(st.data())
def test_disagreement_is_zero_when_all_horizons_agree(data):
    hs = data.draw(horizon_sets())
    alpha = gate_softmax(data.draw(gate_logits(hs, batch=1)), hs)
    common = data.draw(action_chunks((1, hs[-1], 2)))
    per_h = common[:, None].expand(-1, len(hs), -1, -1)
    assert disagreement(per_h, fuse(per_h, alpha), alpha).abs().max() < 1e-4


@given(consensus_problems())
def test_consensus_length_equals_loop_reference_row_by_row(problem):
    hs, d, n, m, r = problem
    K = consensus_length(d, hs, n, m, r)
    assert K.dtype == torch.long and K.shape == (d.shape[0],)
    for b in range(d.shape[0]):
        assert K[b].item() == loop_consensus_length(d[b].tolist(), hs, n, m, r)


@given(consensus_problems())
def test_consensus_length_lies_between_n_and_H(problem):
    hs, d, n, m, r = problem
    K = consensus_length(d, hs, n, m, r)
    assert ((K >= n) & (K <= hs[-1])).all()


@given(consensus_problems(), st.floats(1.0, 3.0))
def test_consensus_length_is_monotone_in_r(problem, factor):
    hs, d, n, m, r = problem
    assert (consensus_length(d, hs, n, m, r * factor) >= consensus_length(d, hs, n, m, r)).all()


@given(consensus_problems())
def test_consensus_never_extends_past_n_into_steps_with_fewer_than_m_horizons(problem):
    hs, d, n, m, _ = problem
    K = consensus_length(d, hs, n, m, r=1e9)  # no disagreement limit: only |H_k| >= m counts
    for b in range(d.shape[0]):
        k = K[b].item()
        if k > n:  # every executed step past n has at least m active horizons (1-based k <= h)
            assert sum(1 for h in hs if k <= h) >= m


@given(consensus_problems(), st.integers(0, 3))
def test_consensus_rows_are_independent(problem, row):
    hs, d, n, m, r = problem
    row = row % d.shape[0]
    other = d.clone()
    other[torch.arange(d.shape[0]) != row] = torch.rand_like(d[torch.arange(d.shape[0]) != row]) * 9
    assert consensus_length(other, hs, n, m, r)[row] == consensus_length(d, hs, n, m, r)[row]


def test_paper_default_allows_at_most_18_steps():
    hs = tuple(range(3, 31, 3))
    assert consensus_length(torch.zeros(1, 30), hs, n=5, m=5, r=1.1).item() == 18


def test_consensus_errors_name_the_argument():
    hs, d = (2, 4), torch.zeros(1, 4)
    for kwargs, name in [({"n": 0}, "n"), ({"n": 5}, "n"), ({"n": 1, "m": 0}, "m"),
                         ({"n": 1, "r": 0.0}, "r"), ({"n": 1, "r": float("nan")}, "r")]:
        with pytest.raises(ValueError, match=f"^{name}:"):
            consensus_length(d, hs, **kwargs)
    with pytest.raises(ValueError, match="disagreement"):
        consensus_length(torch.zeros(1, 3), hs, n=1)
    with pytest.raises(ValueError, match="disagreement"):
        consensus_length(torch.full((1, 4), float("nan")), hs, n=1)
    with pytest.raises(ValueError, match="fused"):
        disagreement(torch.zeros(1, 2, 4, 1), torch.zeros(1, 3, 1), torch.zeros(1, 2, 4))


def test_ate_weights_agreeing_predictions_by_cosine_similarity():
    ate = AdaptiveTemporalEnsemble(alpha=0.1, k=2)
    a = torch.tensor([[[1.0, 0.0], [2.0, 0.0]]])  # (B=1, H=2, D=2), predicted at t
    b = torch.tensor([[[0.0, 1.0], [0.0, 3.0]]])  # predicted at t+1
    assert torch.equal(ate(a), a[:, 0])  # one chunk: its first action
    out = ate(b)  # now: b[0] (newest, cos 1) and a[1] (one step old, cos 0)
    w_new = torch.softmax(torch.tensor([0.1 * 1.0, 0.1 * 0.0]), 0)
    torch.testing.assert_close(out, w_new[0] * b[:, 0] + w_new[1] * a[:, 1])
    ate.reset()
    assert torch.equal(ate(b), b[:, 0])


def test_ate_rollout_executes_one_ensembled_action_per_policy_call():
    """rollout.evaluate with ATE: the policy is queried every step (throughput 1)."""
    import toy_env
    from policy import MoHPolicy, PolicyConfig
    from experiment.data import NormalizedPolicy
    from experiment.rollout import evaluate

    torch.manual_seed(0)
    policy = MoHPolicy(PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=2, horizons=(2, 4), width=8, depth=1, heads=2))
    stats = {"obs_mean": torch.zeros(toy_env.OBS_DIM), "obs_std": torch.ones(toy_env.OBS_DIM),
             "act_mean": torch.zeros(2), "act_std": torch.ones(2)}
    res = evaluate(NormalizedPolicy(policy, stats), "reach", [0, 1], ate={"alpha": 0.1, "k": 2})
    assert res.executed and set(res.executed) == {1} and res.throughput == 1.0
    # every call steps each running episode once, so the calls add up to the episodes' lengths
    assert len(res.executed) <= 2 * toy_env.MAX_STEPS["reach"]
    if not res.success.any():
        assert len(res.executed) == 2 * toy_env.MAX_STEPS["reach"]


# -- known answers, computed by hand ---------------------------------------------------------


def test_known_answer_disagreement_is_the_gate_weighted_l1_distance_alg_1_line_5():
    # horizons (1, 2), D = 2; step 0: both at weight 1/2, fused (2, 2), l1 distances 3 and 3 -> 3
    per_h = torch.tensor([[[[1.0, 0.0], [9.0, 9.0]], [[3.0, 4.0], [5.0, 5.0]]]])  # [9, 9]: padded
    alpha = torch.tensor([[[0.5, 0.0], [0.5, 1.0]]])
    fused = torch.tensor([[[2.0, 2.0], [5.0, 5.0]]])
    torch.testing.assert_close(disagreement(per_h, fused, alpha), torch.tensor([[3.0, 0.0]]))


@pytest.mark.parametrize("d, expected", [
    # threshold r * mean(d_1, d_2) = 1.5 * 2 = 3 (line 7). k = 3: 2 horizons >= m and 3.0 <= 3 (line 10,
    # a tie passes); k = 4: 0.5 <= 3; k = 5: only h = 6 left, |H_5| = 1 < m: stop, K = 4
    ([1.0, 3.0, 3.0, 0.5, 0.0, 0.0], 4),
    # k = 3: 3.5 > 3: stop at once, K = n = 2 (a threshold from the largest of d_1, d_2 would pass it)
    ([1.0, 3.0, 3.5, 0.0, 0.0, 0.0], 2),
    # k = 3: 2.0 <= 3; k = 4: 3.1 > 3: stop, K = 3
    ([1.0, 3.0, 2.0, 3.1, 0.0, 0.0], 3),
])
def test_known_answer_consensus_length_alg_1_lines_7_to_14(d, expected):
    hs = (2, 4, 6)  # |H_k| = 3, 3, 2, 2, 1, 1 for k = 1 .. 6
    assert consensus_length(torch.tensor([d]), hs, n=2, m=2, r=1.5).item() == expected


# -- what mutation testing found the suite let through (benchmarks/mutate.py, docs/mutation.md) --


def test_whatever_a_padded_slot_holds_never_reaches_the_disagreement():
    hs = (1, 2)
    alpha = gate_softmax(torch.zeros(1, 2, 2), hs)  # step 0: (1/2, 1/2); step 1: h=2 alone
    per_h = torch.tensor([[[[1.0], [float("nan")]], [[3.0], [5.0]]]])  # h=1's step 1 is padding
    fused = fuse(per_h, alpha)
    assert disagreement(per_h, fused, alpha).tolist() == [[1.0, 0.0]]  # |2 - 1| / 2 + |2 - 3| / 2


def test_known_answer_algorithm_1_defaults_are_the_papers_n_5_m_5_r_1_1():
    hs = tuple(range(3, 31, 3))
    # d = 1 on the first five steps (threshold 1.1), 1.5 from the sixth: K = n = 5 (n = 6 gives 6, r = 2.2 more)
    d = torch.tensor([[1.0] * 5 + [1.5] * 25])
    assert consensus_length(d, hs).tolist() == [5]
    # d = 1 everywhere: K stops where fewer than m = 5 horizons cover the step: step 18 is the last
    # with five (18, 21, 24, 27, 30), so K = 18 (m = 6 would give 15)
    assert consensus_length(torch.ones(1, 30), hs).tolist() == [18]


def test_known_answer_ate_defaults_alpha_0_1_over_the_last_two_chunks():
    ate = AdaptiveTemporalEnsemble()
    ate(torch.tensor([[[9.0, 9.0], [9.0, 9.0], [-1.0, 0.0]]]))  # three chunks ago: outside k = 2
    ate(torch.tensor([[[9.0, 9.0], [0.0, 1.0], [9.0, 9.0]]]))  # its step 1 is "now"
    out = ate(torch.tensor([[[1.0, 0.0], [9.0, 9.0], [9.0, 9.0]]]))
    # cosine similarities with the newest prediction (1, 0): 1 and 0; weights softmax(0.1, 0)
    w = torch.tensor([0.1, 0.0]).softmax(0)
    torch.testing.assert_close(out, torch.tensor([[w[0].item(), w[1].item()]]))


def test_ate_skips_chunks_too_short_to_hold_the_current_step():
    ate = AdaptiveTemporalEnsemble(k=3)
    ate(torch.tensor([[[5.0, 5.0]]]))  # H = 1: one step old, it has no prediction for now
    torch.testing.assert_close(ate(torch.tensor([[[1.0, 2.0]]])), torch.tensor([[1.0, 2.0]]))
