"""Spec of `policy.py`: the shared action transformer of section "Mixture of Horizons"
(action chunk rearrangement, horizon-specific attention masks, gated mixture, Eq. 9-17)
and the flow and one-step (pi_reg, appendix "Design of pi_reg") policies built on it."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.nn import functional as F

from flow import interpolate, target_velocity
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


def joint_reference(policy, obs, tokens):
    """One horizon the obvious way: [context | actions] in one sequence, context rows blind to
    actions, full attention otherwise; returns the action outputs (B, h, D)."""
    B, h, W = tokens.shape
    C = policy.config.context_tokens
    x = torch.cat([policy.obs_encoder(obs).view(B, C, W), tokens], dim=1)
    allowed = torch.ones(C + h, C + h, dtype=torch.bool)
    allowed[:C, C:] = False
    for block in policy.blocks:
        q, k, v = block._qkv(x)
        x = block._finish(x, F.scaled_dot_product_attention(q, k, v, attn_mask=allowed))
    return policy.action_out(policy.ln_f(x[:, C:]))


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
