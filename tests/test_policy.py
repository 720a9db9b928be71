"""Spec of `policy.py`: the shared action transformer of section "Mixture of Horizons"
(action chunk rearrangement, horizon-specific attention masks, gated mixture, Eq. 9-17)
and the flow and one-step (pi_reg, appendix "Design of pi_reg") policies built on it."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.nn import functional as F

from flow import interpolate, target_velocity, time_embedding
from moh import balance_loss, fuse
from policy import MoHPolicy, PolicyConfig
from strategies import horizon_sets

OBS, ACT = 5, 2


def make_policy(horizons, objective="flow", seed=0, **kw):
    torch.manual_seed(seed)
    return MoHPolicy(PolicyConfig(obs_dim=OBS, act_dim=ACT, horizons=horizons, objective=objective,
                                  width=16, depth=2, heads=2, **kw)).eval()


def tokens_for(policy, B, gen):
    H = policy.horizons[-1]
    if policy.config.objective == "flow":
        return policy.flow_tokens(torch.randn(B, H, ACT, generator=gen), torch.rand(B, generator=gen))
    return policy.query_tokens(B)


def joint_hidden(policy, obs, tokens):
    """One horizon the obvious way: [context | actions] in one sequence, context rows blind to
    actions, full attention otherwise; returns the final hidden states of the actions (B, h, W)."""
    B, h, W = tokens.shape
    C = policy.config.context_tokens
    x = torch.cat([policy.obs_encoder(obs).view(B, C, W), tokens], dim=1)
    allowed = torch.ones(C + h, C + h, dtype=torch.bool)
    allowed[:C, C:] = False
    for block in policy.blocks:
        q, k, v = block._qkv(x)
        x = block._finish(x, F.scaled_dot_product_attention(q, k, v, attn_mask=allowed))
    return policy.ln_f(x[:, C:])


def joint_reference(policy, obs, tokens):
    """joint_hidden's action outputs (B, h, D)."""
    return policy.action_out(joint_hidden(policy, obs, tokens))


def fused_reference(policy, obs, tokens):
    """Eq. (11-13) copy by copy, with loops: each horizon's output from its own pass, the gate's
    softmax over the horizons valid at each step, and their weighted sum (B, H, D)."""
    hs, (B, H, _) = policy.horizons, tokens.shape
    outs, logits = [], []
    for h in hs:
        z = joint_hidden(policy, obs, tokens[:, :h])
        outs.append(policy.action_out(z))
        logits.append(policy.gate.logit(z).squeeze(-1))
    fused = torch.zeros(B, H, ACT)
    for k in range(H):
        valid = [n for n, h in enumerate(hs) if k < h]
        w = torch.stack([logits[n][:, k] for n in valid], dim=1).softmax(dim=1)  # (B, |H_k|)
        for j, n in enumerate(valid):
            fused[:, k] += w[:, j, None] * outs[n][:, k]
    return fused


@settings(max_examples=15)
@given(horizon_sets(max_h=8, max_n=4), st.sampled_from(["flow", "regression"]), st.integers(1, 3))
def test_padded_and_pad_free_paths_equal_the_per_horizon_reference(hs, objective, B):
    policy = make_policy(hs, objective)
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(B, OBS, generator=gen)
    tokens = tokens_for(policy, B, gen)
    with torch.no_grad():
        kvs = policy.encode(obs)
        padded, alpha_p = policy.mix(kvs, tokens, "padded")
        packed, alpha_q = policy.mix(kvs, tokens, "packed")
        torch.testing.assert_close(padded, packed, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(alpha_p, alpha_q, atol=1e-5, rtol=1e-5)
        for n, h in enumerate(hs):
            ref = joint_reference(policy, obs, tokens[:, :h])
            torch.testing.assert_close(padded[:, n, :h], ref, atol=1e-5, rtol=1e-5)
            assert (padded[:, n, h:] == 0).all() and (packed[:, n, h:] == 0).all()


@settings(max_examples=15)
@given(horizon_sets(max_h=8, max_n=4), st.sampled_from(["padded", "packed"]))
def test_padded_positions_never_change_valid_outputs(hs, execution):
    policy = make_policy(hs, "flow")
    gen = torch.Generator().manual_seed(2)
    obs = torch.randn(2, OBS, generator=gen)
    x = torch.randn(2, hs[-1], ACT, generator=gen)
    tau = torch.rand(2, generator=gen)
    with torch.no_grad():
        kvs = policy.encode(obs)
        base, alpha = policy.mix(kvs, policy.flow_tokens(x, tau), execution)
        for n, h in enumerate(hs):
            changed = x.clone()
            changed[:, h:] = torch.randn_like(changed[:, h:]) * 100
            out, alpha2 = policy.mix(kvs, policy.flow_tokens(changed, tau), execution)
            torch.testing.assert_close(out[:, n, :h], base[:, n, :h], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(alpha2[:, n, :h] > 0, alpha[:, n, :h] > 0)


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_one_horizon_is_exactly_the_plain_single_horizon_policy(objective):
    policy = make_policy((6,), objective)
    gen = torch.Generator().manual_seed(3)
    obs = torch.randn(3, OBS, generator=gen)
    tokens = tokens_for(policy, 3, gen)
    with torch.no_grad():
        out, alpha = policy.mix(policy.encode(obs), tokens)
        assert torch.equal(alpha, torch.ones(3, 1, 6))
        torch.testing.assert_close(out[:, 0], joint_reference(policy, obs, tokens), atol=1e-5, rtol=1e-5)
        pred = policy.predict(obs, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(pred.fused, pred.per_horizon[:, 0])
    assert (pred.disagreement.abs() < 1e-6).all()


@pytest.mark.parametrize("objective", ["flow", "regression"])
@pytest.mark.parametrize("hs", [(2, 4, 6), (6,)])
def test_batched_prediction_equals_one_sample_at_a_time(objective, hs):
    policy = make_policy(hs, objective, execution="auto")
    B = 10  # above the auto threshold: the batch runs pad-free, single rows run padded
    gen = torch.Generator().manual_seed(4)
    obs = torch.randn(B, OBS, generator=gen)
    noise = torch.randn(B, hs[-1], ACT, generator=gen) if objective == "flow" else None
    batched = policy.predict(obs, noise=noise)
    for b in range(B):
        row = policy.predict(obs[b:b + 1], noise=None if noise is None else noise[b:b + 1])
        for name, full, single in zip(batched._fields, batched, row):
            torch.testing.assert_close(full[b:b + 1], single, atol=1e-5, rtol=1e-5, msg=name)


def test_flow_disagreement_accumulates_over_euler_steps():
    policy = make_policy((2, 4), "flow", flow_steps=1)
    obs, noise = torch.randn(2, OBS), torch.randn(2, 4, ACT)
    pred = policy.predict(obs, noise=noise)
    from consensus import disagreement
    # with one Euler step (dt = 1) the accumulated disagreement is that of the final chunks
    torch.testing.assert_close(pred.disagreement, disagreement(pred.per_horizon, pred.fused, pred.alpha))
    # with three, the sum over the steps of dt times each step's velocity disagreement, by hand
    policy = make_policy((2, 4), "flow", flow_steps=3)
    x, d = noise, torch.zeros(2, 4)
    with torch.no_grad():
        kvs = policy.encode(obs)
        for i in range(3):
            per_v, alpha = policy.mix(kvs, policy.flow_tokens(x, torch.full((2,), i / 3)))
            v = fuse(per_v, alpha)
            d, x = d + disagreement(per_v, v, alpha) / 3, x + v / 3
    torch.testing.assert_close(policy.predict(obs, noise=noise).disagreement, d, rtol=1e-4, atol=1e-5)


def test_gate_noise_only_acts_in_training():
    policy = make_policy((2, 4), "regression", gate_noise=True)
    obs = torch.randn(4, OBS)
    a, b = policy.predict(obs), policy.predict(obs)
    assert torch.equal(a.alpha, b.alpha)
    policy.train()
    kvs = policy.encode(obs)
    z = policy.hidden(kvs, policy.query_tokens(4), "padded")
    assert not torch.equal(policy.gate(z), policy.gate(z))


def test_mean_fusion_gives_uniform_weights():
    policy = make_policy((2, 4), "regression", fusion="mean")
    alpha = policy.predict(torch.randn(3, OBS)).alpha
    assert torch.equal(alpha[:, :, :2], torch.full((3, 2, 2), 0.5))
    assert torch.equal(alpha[:, 1, 2:], torch.ones(3, 2))


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_short_training_lowers_every_loss_term(objective):
    # lambda_bal = 1 so that the balance term's own gradient is visible in a short run
    policy = make_policy((2, 4, 6), objective, lambda_bal=1.0, gate_noise=False)
    gen = torch.Generator().manual_seed(5)
    obs = torch.randn(32, OBS, generator=gen)
    actions = torch.tanh(obs[:, :ACT, None].transpose(1, 2).expand(-1, 6, -1)
                         * torch.linspace(0.5, 1.5, 6)[None, :, None])
    with torch.no_grad():  # skew the gate so that L_bal starts well above 0
        policy.gate.logit.weight.normal_(0, 2.0, generator=gen)

    def terms():
        with torch.no_grad():
            return {k: v.item() for k, v in policy.loss(obs, actions, torch.Generator().manual_seed(9))[1].items()}

    before = terms()
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    policy.train()
    for step in range(150):
        loss, _ = policy.loss(obs, actions, torch.Generator().manual_seed(step))
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    after = terms()
    for name in before:
        assert after[name] < before[name], f"{name}: {before[name]:.4f} -> {after[name]:.4f}"


@pytest.mark.parametrize("execution", ["padded", "packed"])
def test_identical_horizons_predict_identical_chunks(execution):
    """A shared transformer gives every copy of a repeated horizon the same input: the paper's
    identical-horizon ablation is an ensemble of one model, whatever the gate does."""
    policy = make_policy((4, 4, 4), execution=execution)
    pred = policy.predict(torch.randn(3, OBS), generator=torch.Generator().manual_seed(0))
    for n in (1, 2):
        torch.testing.assert_close(pred.per_horizon[:, n], pred.per_horizon[:, 0], rtol=0, atol=1e-6)
    torch.testing.assert_close(pred.fused, pred.per_horizon[:, 0], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_reweighted_loss_weights_each_step_error(objective):
    from moh import implicit_step_weights

    plain, weighted = make_policy((6,), objective), make_policy((6,), objective, reweight_as=(2, 4, 6))
    weighted.load_state_dict(plain.state_dict())
    obs, actions = torch.randn(4, OBS), torch.randn(4, 6, ACT)
    noise, tau = torch.randn(4, 6, ACT), torch.rand(4)
    if objective == "flow":
        tokens, target = plain.flow_tokens(interpolate(noise, actions, tau), tau), target_velocity(noise, actions)
    else:
        tokens, target = plain.query_tokens(4), actions
    per_h, _ = plain.mix(plain.encode(obs), tokens)
    err = (per_h[:, 0] - target).square() if objective == "flow" else (per_h[:, 0] - target).abs()
    w = implicit_step_weights((2, 4, 6))[None, :, None]
    _, terms = weighted.loss(obs, actions, noise=noise, tau=tau)
    torch.testing.assert_close(terms["loss/mix"], (w * err).mean(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(terms["loss/ind"], (w * err).mean(), rtol=1e-5, atol=1e-6)


def test_policy_errors_name_the_argument():
    with pytest.raises(ValueError, match="objective"):
        PolicyConfig(obs_dim=OBS, act_dim=ACT, objective="diffusion")
    with pytest.raises(ValueError, match="horizons"):
        PolicyConfig(obs_dim=OBS, act_dim=ACT, horizons=(4, 2))
    with pytest.raises(ValueError, match="execution"):
        PolicyConfig(obs_dim=OBS, act_dim=ACT, execution="fast")
    with pytest.raises(ValueError, match="reweight_as"):
        PolicyConfig(obs_dim=OBS, act_dim=ACT, horizons=(6,), reweight_as=(2, 4))
    with pytest.raises(ValueError, match="lambda_bal"):
        PolicyConfig(obs_dim=OBS, act_dim=ACT, lambda_bal=-1.0)
    policy = make_policy((2, 4))
    with pytest.raises(ValueError, match="obs"):
        policy.predict(torch.randn(2, OBS + 1))
    with pytest.raises(ValueError, match="obs"):
        policy.predict(torch.full((2, OBS), float("nan")))
    with pytest.raises(ValueError, match="actions"):
        policy.loss(torch.randn(2, OBS), torch.randn(2, 5, ACT))
    with pytest.raises(ValueError, match="noise"):
        policy.predict(torch.randn(2, OBS), noise=torch.randn(2, 3, ACT))


# -- the composition: Eq. (17) and the fused inference of Eq. (13) and (5) ----------------


def loss_inputs(policy, B=4, seed=11):
    gen = torch.Generator().manual_seed(seed)
    H = policy.horizons[-1]
    obs, actions = torch.randn(B, OBS, generator=gen), torch.randn(B, H, ACT, generator=gen)
    noise, tau = torch.randn(B, H, ACT, generator=gen), torch.rand(B, generator=gen)
    return obs, actions, noise, tau


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_the_loss_terms_recombine_to_eq_17_with_the_configured_lambdas(objective):
    policy = make_policy((2, 4, 6), objective, lambda_ind=0.7, lambda_bal=0.3, gate_noise=False)
    with torch.no_grad():  # a skewed gate, so that L_bal is far from 0
        policy.gate.logit.weight.normal_(0, 3.0, generator=torch.Generator().manual_seed(0))
    obs, actions, noise, tau = loss_inputs(policy)
    total, terms = policy.loss(obs, actions, noise=noise, tau=tau)
    # every term recomputed from the pieces, independently of policy.loss
    if objective == "flow":
        tokens, target, err = policy.flow_tokens(interpolate(noise, actions, tau), tau), target_velocity(noise, actions), torch.square
    else:
        tokens, target, err = policy.query_tokens(4), actions, torch.abs
    per_h, alpha = policy.mix(policy.encode(obs), tokens)
    l_mix = err(fuse(per_h, alpha) - target).mean()
    l_ind = sum(err(per_h[:, n, :h] - target[:, :h]).mean() for n, h in enumerate(policy.horizons))
    l_bal = balance_loss(alpha, policy.horizons)
    assert l_bal > 0.05, "the test needs a balance term that matters"
    for name, value in (("loss/mix", l_mix), ("loss/ind", l_ind), ("loss/bal", l_bal)):
        torch.testing.assert_close(terms[name], value, rtol=1e-5, atol=1e-6, msg=name)
    torch.testing.assert_close(total, l_mix + 0.7 * l_ind + 0.3 * l_bal, rtol=1e-5, atol=1e-6)  # Eq. (17)
    torch.testing.assert_close(terms["loss"], total)


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_l_mix_trains_the_gate_the_heads_and_the_shared_transformer_and_l_bal_the_gate(objective):
    policy = make_policy((2, 4, 6), objective, gate_noise=False)
    obs, actions, noise, tau = loss_inputs(policy)
    reaches = {"gate": policy.gate.logit.weight, "action head": policy.action_out.weight,
               "shared transformer": policy.blocks[0].qkv.weight, "observation encoder": policy.obs_encoder[0].weight,
               "position tokens": policy.pos,
               "input tokens": policy.action_in.weight if objective == "flow" else policy.query}
    for term, must_reach in (("loss/mix", list(reaches)), ("loss/bal", ["gate", "shared transformer"]),
                             ("loss/ind", [p for p in reaches if p != "gate"])):
        policy.zero_grad()
        policy.loss(obs, actions, noise=noise, tau=tau)[1][term].backward()
        for part in must_reach:
            grad = reaches[part].grad
            assert grad is not None and grad.abs().sum() > 0, f"{term} does not reach the {part}"
    policy.zero_grad()
    policy.loss(obs, actions, noise=noise, tau=tau)[1]["loss/bal"].backward()
    assert policy.action_out.weight.grad is None or policy.action_out.weight.grad.abs().sum() == 0, \
        "L_bal depends on the gate weights only, not on the action head"


@pytest.mark.parametrize("execution", ["padded", "packed"])
def test_flow_predict_integrates_the_fused_velocity_of_every_copy(execution):
    policy = make_policy((2, 4, 6), "flow", flow_steps=3, execution=execution)
    gen = torch.Generator().manual_seed(12)
    obs, noise = torch.randn(3, OBS, generator=gen), torch.randn(3, 6, ACT, generator=gen)
    x = noise
    with torch.no_grad():
        for i in range(3):  # Eq. (5) by hand: x <- x + dt * v_fused(x, tau), tau = 0, 1/3, 2/3
            tau = torch.full((3,), i / 3)
            x = x + fused_reference(policy, obs, policy.flow_tokens(x, tau)) / 3
    torch.testing.assert_close(policy.predict(obs, noise=noise).fused, x, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("execution", ["padded", "packed"])
def test_regression_predict_is_the_gate_weighted_sum_of_every_copy(execution):
    policy = make_policy((2, 4, 6), "regression", execution=execution)
    obs = torch.randn(3, OBS, generator=torch.Generator().manual_seed(13))
    with torch.no_grad():
        expected = fused_reference(policy, obs, policy.query_tokens(3))
    torch.testing.assert_close(policy.predict(obs).fused, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("objective", ["flow", "regression"])
def test_no_horizon_copy_is_ignored_at_inference(objective):
    """Shifting copy n's output moves the prediction at every step that copy covers (for
    regression by exactly alpha[n, k] times the shift, Eq. 13, and nowhere else)."""
    policy = make_policy((2, 4, 6), objective, flow_steps=2)
    obs = torch.randn(2, OBS, generator=torch.Generator().manual_seed(14))
    noise = torch.randn(2, 6, ACT, generator=torch.Generator().manual_seed(15)) if objective == "flow" else None
    base = policy.predict(obs, noise=noise)
    for n, h in enumerate(policy.horizons):
        def shift(module, inputs, out, n=n):
            out = out.clone()
            out[:, n] += 1.0
            return out

        handle = policy.action_out.register_forward_hook(shift)
        try:
            moved = policy.predict(obs, noise=noise)
        finally:
            handle.remove()
        change = (moved.fused - base.fused).abs().amax(dim=(0, 2))  # (H,)
        assert (change[:h] > 1e-3).all(), f"copy h={h} is ignored at some of its steps"
        if objective == "regression":
            torch.testing.assert_close(moved.fused - base.fused, base.alpha[:, n, :, None].expand(-1, -1, ACT),
                                       rtol=1e-4, atol=1e-5)


# -- what mutation testing found the suite let through (benchmarks/mutate.py, docs/mutation.md) --


def loop_block(block, x):
    """A pre-LN transformer block, token by token and head by head: x (T, W) -> (T, W)."""
    T, W = x.shape
    heads, d = block.heads, W // block.heads
    out = []
    h = block.ln1(x)
    qkv = [block.qkv(h[t]) for t in range(T)]
    for t in range(T):
        y = []
        for head in range(heads):
            q = qkv[t][head * d:(head + 1) * d]
            keys = [qkv[j][W + head * d:W + (head + 1) * d] for j in range(T)]
            values = [qkv[j][2 * W + head * d:2 * W + (head + 1) * d] for j in range(T)]
            scores = torch.stack([q @ k / math.sqrt(d) for k in keys])
            w = torch.exp(scores - scores.max()) / torch.exp(scores - scores.max()).sum()
            y.append(sum(w[j] * values[j] for j in range(T)))
        r = x[t] + block.proj(torch.cat(y))  # the attention's residual
        out.append(r + block.mlp(block.ln2(r)))  # the MLP's residual
    return torch.stack(out)


def test_a_block_equals_the_token_by_token_pre_ln_reference():
    from policy import Block

    torch.manual_seed(0)
    block = Block(8, 2).double()
    c = torch.randn(1, 3, 8, dtype=torch.float64)
    torch.testing.assert_close(block.context(c)[0][0], loop_block(block, c[0]))


def test_known_answer_flow_tokens_are_the_time_mlp_of_action_and_time_plus_a_position():
    torch.manual_seed(0)
    policy = MoHPolicy(PolicyConfig(obs_dim=3, act_dim=2, horizons=(2, 4), width=8, depth=1, heads=2))
    with torch.no_grad():
        policy.pos.copy_(torch.arange(32.0).view(4, 8))
    x, tau = torch.randn(1, 4, 2), torch.tensor([0.3])
    t = time_embedding(tau, 8)[:, None].expand(-1, 4, -1)
    expected = policy.time_mlp(torch.cat([policy.action_in(x), t], dim=-1)) + torch.arange(32.0).view(4, 8)
    torch.testing.assert_close(policy.flow_tokens(x, tau), expected)


def test_the_learned_position_and_query_tokens_start_at_the_authors_scale_0_02():
    torch.manual_seed(0)
    cfg = dict(obs_dim=3, act_dim=2, horizons=(10, 20, 30), width=64, depth=1, heads=2)
    flow, reg = MoHPolicy(PolicyConfig(**cfg)), MoHPolicy(PolicyConfig(**cfg, objective="regression"))
    assert flow.pos.std().item() == pytest.approx(0.02, rel=0.1)  # 1,920 draws
    reg_query = torch.stack([MoHPolicy(PolicyConfig(**cfg, objective="regression")).query for _ in range(30)])
    assert reg_query.std().item() == pytest.approx(0.02, rel=0.1) and reg.query.shape == (64,)


def test_known_answer_regression_queries_are_the_learned_query_plus_the_position():
    policy = make_policy((2, 4), "regression")
    with torch.no_grad():
        policy.pos.copy_(torch.arange(64.0).view(4, 16))
        policy.query.fill_(0.5)
    torch.testing.assert_close(policy.query_tokens(2), (torch.arange(64.0).view(4, 16) + 0.5).expand(2, -1, -1))


def test_the_padded_path_agrees_with_the_pad_free_one_whatever_the_batch_heads_and_context_sizes():
    # batch, heads and context tokens all different (3, 4, 5), so that none stands in for another
    torch.manual_seed(0)
    policy = MoHPolicy(PolicyConfig(obs_dim=OBS, act_dim=ACT, horizons=(2, 3, 5), width=16, depth=2, heads=4,
                                    context_tokens=5)).eval()
    gen = torch.Generator().manual_seed(1)
    obs, tokens = torch.randn(3, OBS, generator=gen), None
    tokens = tokens_for(policy, 3, gen)
    with torch.no_grad():
        kvs = policy.encode(obs)
        torch.testing.assert_close(policy.mix(kvs, tokens, "padded")[0], policy.mix(kvs, tokens, "packed")[0],
                                   atol=1e-5, rtol=1e-5)


def test_auto_execution_runs_padded_below_eight_samples_and_pad_free_from_eight():
    from policy import PACKED_MIN_BATCH

    policy = make_policy((2, 4))
    assert PACKED_MIN_BATCH == 8
    assert [policy.execution_for(b) for b in (1, 7, 8, 64)] == ["padded", "padded", "packed", "packed"]
