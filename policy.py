"""The shared action transformer and the two MoH policies built on it (flow and regression).

Reading order: fourth, after `moh.py`, `flow.py` and `consensus.py`, which it composes.
Implements the paper's architecture (arXiv 2511.19433, section "Mixture of Horizons", Fig. 3)
on a small pre-LN transformer: the observation is encoded once into C context tokens whose
keys and values are reused by every horizon copy, and each copy of the chunk runs full
(bidirectional) attention over [context tokens | its own valid action tokens].

Two interchangeable ways to run the N horizon copies:
- "padded", the paper's: every copy padded to H, B*N copies in one pass, keys k >= h masked;
- "packed", pad-free: copy n holds exactly h_n action tokens, the dense layers run on the
  sum of h tokens at once and attention runs per copy (sum(h) tokens instead of N*H).
Both give the same outputs on valid positions. A single-horizon policy is horizons (H,).

Shapes: B batch, N horizons, H maximum horizon, D action dim, C context tokens, W width.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from consensus import disagreement
from flow import euler_sample, interpolate, sample_tau, target_velocity, time_embedding
from moh import (GateHead, NonFiniteError, balance_loss, check_horizons, check_tensor, fuse, gate_softmax,
                 horizon_mask, implicit_step_weights, per_horizon_loss, uniform_alpha)

PACKED_MIN_BATCH = 8  # "auto" runs the padded path below this batch size (see README, Performance)


@dataclass
class PolicyConfig:
    """Everything that defines a policy; saved beside its weights."""

    obs_dim: int
    """Size of the (normalized) observation vector."""
    act_dim: int
    """D, the action dimension."""
    horizons: tuple[int, ...] = (30,)
    """The horizon set h_1 < ... < h_N; H = h_N is the chunk length. (H,) is a single horizon."""
    objective: str = "flow"
    """"flow" (flow matching, L2 on velocities) or "regression" (pi_reg, one-step L1)."""
    width: int = 64
    """W, the transformer width."""
    depth: int = 2
    """Number of transformer blocks."""
    heads: int = 4
    """Attention heads (W must be divisible by it)."""
    context_tokens: int = 2
    """C, the number of tokens the observation is encoded into."""
    fusion: str = "gate"
    """"gate" (Eq. 12, the paper) or "mean" (uniform weights over valid horizons, an ablation)."""
    gate_noise: bool = True
    """Learnable noise on gate logits during training, as the authors' code does."""
    lambda_ind: float = 1.0
    """lambda_ind of Eq. (17)."""
    lambda_bal: float = 1e-3
    """lambda_bal of Eq. (17)."""
    reweight_as: tuple[int, ...] = ()
    """A horizon set whose implicit per-step weights (`moh.implicit_step_weights`) weight this
    policy's per-step errors: the paper's loss-reweighting ablation. () for none."""
    flow_steps: int = 10
    """S, Euler steps at inference for flow policies."""
    execution: str = "auto"
    """"padded", "packed" or "auto" (padded below PACKED_MIN_BATCH samples, packed above)."""

    def __post_init__(self):
        self.horizons = check_horizons(self.horizons)
        if self.reweight_as:
            self.reweight_as = check_horizons(self.reweight_as)
            if self.reweight_as[-1] != self.horizons[-1]:
                raise ValueError(f"reweight_as: expected a horizon set ending at H={self.horizons[-1]}, "
                                 f"got {self.reweight_as}")
        else:
            self.reweight_as = ()
        for name in ("lambda_ind", "lambda_bal"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        for name in ("obs_dim", "act_dim", "width", "depth", "heads", "context_tokens", "flow_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {v!r}")
        if self.width % self.heads or self.width % 2:
            raise ValueError(f"width: expected an even multiple of heads={self.heads}, got {self.width}")
        choices = {"objective": ("flow", "regression"), "fusion": ("gate", "mean"),
                   "execution": ("padded", "packed", "auto")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: expected one of {allowed}, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["horizons"], d["reweight_as"] = list(self.horizons), list(self.reweight_as)
        return d


class Prediction(NamedTuple):
    """What `MoHPolicy.predict` returns for a batch."""

    fused: Tensor  # (B, H, D) the MoH chunk, Eq. (13)
    per_horizon: Tensor  # (B, N, H, D) each horizon's chunk, 0 where k >= h
    alpha: Tensor  # (B, N, H) gate weights, Eq. (12)
    disagreement: Tensor  # (B, H) d_k of Alg. 1, line 5


# ---------------------------------------------------------------------------------------
# The shared action transformer
# ---------------------------------------------------------------------------------------


def _runs(horizons: tuple[int, ...]) -> list[tuple[int, int]]:
    """(h, count) for each run of equal consecutive horizons: (10, 10, 20) -> [(10, 2), (20, 1)]."""
    return [(h, len(list(group))) for h, group in itertools.groupby(horizons)]


class Block(nn.Module):
    """Pre-LN transformer block; context and action tokens share its weights."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.ln1, self.ln2 = nn.LayerNorm(width), nn.LayerNorm(width)
        # No bias: a key bias cannot change attention (softmax ignores a shift shared by all keys),
        # so its gradient is only float noise, which Adam's first steps would amplify.
        self.qkv = nn.Linear(width, 3 * width, bias=False)
        self.proj = nn.Linear(width, width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width))

    def _qkv(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        B, T, W = x.shape
        q, k, v = self.qkv(self.ln1(x)).view(B, T, 3, self.heads, W // self.heads).permute(2, 0, 3, 1, 4)
        return q, k, v  # each (B, heads, T, W/heads)

    def _finish(self, x: Tensor, y: Tensor) -> Tensor:
        B, _, T, _ = y.shape
        x = x + self.proj(y.transpose(1, 2).reshape(B, T, -1))
        return x + self.mlp(self.ln2(x))

    def context(self, c: Tensor) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """Context tokens (B, C, W) attend only among themselves; also returns their keys/values."""
        q, k, v = self._qkv(c)
        return self._finish(c, F.scaled_dot_product_attention(q, k, v)), (k, v)

    def padded(self, a: Tensor, kv: tuple[Tensor, Tensor], key_mask: Tensor) -> Tensor:
        """a (B*N, H, W), sample-major copies; kv per copy; key_mask (B*N, 1, 1, C+H)."""
        q, k, v = self._qkv(a)
        k, v = torch.cat([kv[0], k], dim=2), torch.cat([kv[1], v], dim=2)
        return self._finish(a, F.scaled_dot_product_attention(q, k, v, attn_mask=key_mask))

    def packed(self, a: Tensor, kv: tuple[Tensor, Tensor], horizons: tuple[int, ...]) -> Tensor:
        """a (B, sum(h), W): copy n's h_n tokens follow copy n-1's; attention per copy, with the
        g copies of a repeated horizon (the identical-horizon ablation) in one call."""
        q, k, v = self._qkv(a)
        B, heads, _, d = q.shape
        ys, start = [], 0
        for h, g in _runs(horizons):
            s = slice(start, start + g * h)
            start += g * h
            if g == 1:
                ks, vs = torch.cat([kv[0], k[:, :, s]], dim=2), torch.cat([kv[1], v[:, :, s]], dim=2)
                ys.append(F.scaled_dot_product_attention(q[:, :, s], ks, vs))
                continue
            qs, ks, vs = (t[:, :, s].reshape(B, heads, g, h, d).transpose(1, 2).reshape(B * g, heads, h, d)
                          for t in (q, k, v))
            ctx = [c.repeat_interleave(g, dim=0) for c in kv]
            y = F.scaled_dot_product_attention(qs, torch.cat([ctx[0], ks], dim=2), torch.cat([ctx[1], vs], dim=2))
            ys.append(y.reshape(B, g, heads, h, d).transpose(1, 2).reshape(B, heads, g * h, d))
        return self._finish(a, torch.cat(ys, dim=2))


# ---------------------------------------------------------------------------------------
# The policy
# ---------------------------------------------------------------------------------------


class MoHPolicy(nn.Module):
    """A flow-matching or one-step regression policy with a mixture of horizons."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = cfg = config
        W, H, D = cfg.width, cfg.horizons[-1], cfg.act_dim
        self.horizons = cfg.horizons
        self.register_buffer("mask", horizon_mask(cfg.horizons), persistent=False)  # (N, H)
        # Per-step loss weights (H, 1): 1, or the loss-reweighting ablation's (mean 1).
        weights = implicit_step_weights(cfg.reweight_as, cfg.lambda_ind) if cfg.reweight_as else torch.ones(H)
        self.register_buffer("step_weights", weights[:, None], persistent=False)
        self.obs_encoder = nn.Sequential(nn.Linear(cfg.obs_dim, W), nn.GELU(),
                                         nn.Linear(W, cfg.context_tokens * W))
        self.pos = nn.Parameter(torch.randn(H, W) * 0.02)
        if cfg.objective == "flow":
            self.action_in = nn.Linear(D, W)
            self.time_mlp = nn.Sequential(nn.Linear(2 * W, W), nn.SiLU(), nn.Linear(W, W))
        else:
            self.query = nn.Parameter(torch.randn(W) * 0.02)  # pi_reg's learnable query token
        self.blocks = nn.ModuleList(Block(W, cfg.heads) for _ in range(cfg.depth))
        self.ln_f = nn.LayerNorm(W)
        self.action_out = nn.Linear(W, D)
        self.gate = GateHead(W, noise=cfg.gate_noise)
        # For "packed": where packed token p sits in the (N, H) grid.
        self.register_buffer("grid_index", self.mask.flatten().nonzero().squeeze(1), persistent=False)
        self.reduce_usage = None  # set by a data-parallel trainer for global balance statistics

    # -- tokens ------------------------------------------------------------------------

    def encode(self, obs: Tensor) -> list[tuple[Tensor, Tensor]]:
        """obs (B, obs_dim) -> per-block context keys/values, computed once per sample."""
        check_tensor("obs", obs, 2)
        if obs.shape[0] < 1 or obs.shape[1] != self.config.obs_dim:
            raise ValueError(f"obs: expected shape (B >= 1, {self.config.obs_dim}), got {tuple(obs.shape)}")
        if obs.dtype != self.pos.dtype:
            raise ValueError(f"obs: expected dtype {self.pos.dtype} (the policy's), got {obs.dtype}")
        c = self.obs_encoder(obs).view(obs.shape[0], self.config.context_tokens, -1)
        kvs = []
        for block in self.blocks:
            c, kv = block.context(c)
            kvs.append(kv)
        if not all(torch.isfinite(t).all() for kv in kvs for t in kv):
            raise NonFiniteError(f"obs: its encoding contains NaN or inf (max |obs| = {obs.abs().max().item():.3g}); "
                             "expected normalized observations")
        return kvs

    def flow_tokens(self, x: Tensor, tau: Tensor) -> Tensor:
        """Noisy chunk x (B, H, D) at time tau (B,) -> action tokens (B, H, W), openpi's pi0 style."""
        t = time_embedding(tau, self.config.width)[:, None].expand(-1, x.shape[1], -1)
        return self.time_mlp(torch.cat([self.action_in(x), t], dim=-1)) + self.pos

    def query_tokens(self, batch: int) -> Tensor:
        """pi_reg: the learnable query expanded to H positions, (B, H, W)."""
        return (self.query + self.pos).expand(batch, -1, -1)

    # -- the mixture of horizons -------------------------------------------------------

    def execution_for(self, batch: int) -> str:
        if self.config.execution != "auto":
            return self.config.execution
        return "padded" if batch < PACKED_MIN_BATCH else "packed"

    def padded_context(self, kvs: list[tuple[Tensor, Tensor]]) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
        """For the padded path: each block's context keys/values repeated for the N copies
        (B*N, heads, C, W/heads) and the key mask (B*N, 1, 1, C+H); they do not change across
        Euler steps, so `predict` builds them once."""
        B, N = kvs[0][0].shape[0], len(self.horizons)
        ctx_mask = torch.ones(N, kvs[0][0].shape[2], dtype=torch.bool, device=self.mask.device)
        key_mask = torch.cat([ctx_mask, self.mask], dim=1).repeat(B, 1)[:, None, None, :]
        return [(k.repeat_interleave(N, dim=0), v.repeat_interleave(N, dim=0)) for k, v in kvs], key_mask

    def hidden(self, kvs: list[tuple[Tensor, Tensor]], tokens: Tensor, execution: str,
               padded: tuple | None = None) -> Tensor:
        """Run all horizon copies of `tokens` (B, H, W) -> final hidden states (B, N, H, W),
        exactly 0 at invalid positions k >= h_n. `padded`: `padded_context(kvs)`, if built."""
        B, H, W = tokens.shape
        N = len(self.horizons)
        if execution == "padded":
            a = tokens.unsqueeze(1).expand(B, N, H, W).reshape(B * N, H, W)
            repeated, key_mask = padded or self.padded_context(kvs)
            for block, kv in zip(self.blocks, repeated):
                a = block.padded(a, kv, key_mask)
            z = self.ln_f(a).view(B, N, H, W)
            return torch.where(self.mask[None, :, :, None], z, torch.zeros_like(z))
        if execution == "packed":
            a = torch.cat([tokens[:, :h] for h in self.horizons], dim=1)  # (B, sum h, W)
            for block, kv in zip(self.blocks, kvs):
                a = block.packed(a, kv, self.horizons)
            z = tokens.new_zeros(B, N * H, W)
            z = z.index_copy(1, self.grid_index, self.ln_f(a))
            return z.view(B, N, H, W)
        raise ValueError(f"execution: expected 'padded' or 'packed', got {execution!r}")

    def mix(self, kvs, tokens: Tensor, execution: str | None = None, padded: tuple | None = None
            ) -> tuple[Tensor, Tensor]:
        """Per-horizon outputs (B, N, H, D), 0 where invalid, and gate weights alpha (B, N, H)."""
        execution = execution or self.execution_for(tokens.shape[0])
        z = self.hidden(kvs, tokens, execution, padded)
        out = torch.where(self.mask[None, :, :, None], self.action_out(z), torch.zeros(()))  # Eq. (11)
        if self.config.fusion == "mean":
            alpha = uniform_alpha(self.horizons, tokens.shape[0], z.dtype).to(z.device)
        else:
            alpha = gate_softmax(self.gate(z), self.horizons)  # Eq. (12)
        return out, alpha

    # -- training ----------------------------------------------------------------------

    def loss(self, obs: Tensor, actions: Tensor, generator: torch.Generator | None = None,
             execution: str | None = None, noise: Tensor | None = None,
             tau: Tensor | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """L = L_mix + lambda_ind * L_ind + lambda_bal * L_bal, Eq. (17), and each term by name.

        obs (B, obs_dim), actions (B, H, D). Flow: L2 on velocities, the fused *velocity* in
        L_mix; regression: L1 on actions. A single horizon gives L_ind = L_mix (both kept).
        Flow draws noise (B, H, D) and tau (B,) from `generator` unless they are given (a
        data-parallel trainer draws them for the global batch and passes each rank its rows).
        """
        cfg = self.config
        check_tensor("actions", actions, 3)
        B, H, D = actions.shape
        if (H, D) != (self.horizons[-1], cfg.act_dim) or actions.dtype != self.pos.dtype:
            raise ValueError(f"actions: expected shape (B, {self.horizons[-1]}, {cfg.act_dim}) and dtype "
                             f"{self.pos.dtype}, got {tuple(actions.shape)} {actions.dtype}")
        if isinstance(obs, Tensor) and obs.dim() == 2 and obs.shape[0] != B:
            raise ValueError(f"obs, actions: expected the same batch size, got {obs.shape[0]} and {B}")
        kvs = self.encode(obs)
        if cfg.objective == "flow":
            if noise is None:
                noise = torch.randn(actions.shape, generator=generator).to(actions)
            if tau is None:
                tau = sample_tau(B, generator).to(actions)
            tokens = self.flow_tokens(interpolate(noise, actions, tau), tau)  # Eq. (2)
            target, error = target_velocity(noise, actions), lambda e: e.square()  # Eq. (3-4)
        else:
            tokens = self.query_tokens(B)
            target, error = actions, lambda e: e.abs()  # Eq. (8)
        per_h, alpha = self.mix(kvs, tokens, execution)
        fused = fuse(per_h, alpha)  # Eq. (13)
        step_w = self.step_weights.to(actions)
        l_mix = (step_w * error(fused - target)).mean()
        l_h = per_horizon_loss(step_w * error(per_h - target[:, None]), self.horizons)
        l_ind = l_h.sum()
        l_bal = balance_loss(alpha, self.horizons, reduce_usage=self.reduce_usage)  # Eq. (14-16)
        total = l_mix + cfg.lambda_ind * l_ind + cfg.lambda_bal * l_bal  # Eq. (17)
        return total, {"loss": total, "loss/mix": l_mix, "loss/ind": l_ind, "loss/bal": l_bal}

    forward = loss  # so that DistributedDataParallel, which hooks forward(), wraps the loss

    # -- inference ---------------------------------------------------------------------

    @torch.no_grad()
    def predict(self, obs: Tensor, noise: Tensor | None = None,
                generator: torch.Generator | None = None, execution: str | None = None) -> Prediction:
        """Predict a chunk for each row of obs (B, obs_dim); rows never interact.

        Flow: S Euler steps on the fused velocity from `noise` (B, H, D) (drawn if None). The
        disagreement is accumulated over the Euler steps as the authors do: at each step
        |dt| * sum_h alpha * |v_h - v_fused|_1, i.e. how far the horizons' next iterates lie from
        the fused one. per_horizon and alpha are those of the last Euler step (x + dt * v_h).
        Regression: one pass; the disagreement is Alg. 1, line 5 on the predicted actions.
        Gate noise is off here whatever the module's mode.
        """
        was_training = self.training
        self.eval()
        try:
            kvs = self.encode(obs)
            B, H, D = obs.shape[0], self.horizons[-1], self.config.act_dim
            if self.config.objective == "regression":
                if noise is not None:
                    raise ValueError("noise: a regression policy predicts in one pass and takes no noise")
                per_h, alpha = self.mix(kvs, self.query_tokens(B), execution)  # Eq. (6): one pass
                fused = fuse(per_h, alpha)
                return Prediction(fused, per_h, alpha, disagreement(per_h, fused, alpha))
            if noise is None:
                noise = torch.randn((B, H, D), generator=generator).to(obs)
            check_tensor("noise", noise, 3)
            if noise.shape != (B, H, D):
                raise ValueError(f"noise: expected shape {(B, H, D)}, got {tuple(noise.shape)}")
            dt = 1.0 / self.config.flow_steps
            last: dict[str, Tensor] = {"d": obs.new_zeros(B, H)}
            execution = execution or self.execution_for(B)
            padded = self.padded_context(kvs) if execution == "padded" else None  # once, not per Euler step

            def velocity(x: Tensor, tau: Tensor) -> Tensor:
                per_v, alpha = self.mix(kvs, self.flow_tokens(x, tau), execution, padded)
                v = fuse(per_v, alpha)  # the fused velocity, Eq. (13)
                last["d"] = last["d"] + dt * disagreement(per_v, v, alpha)
                last.update(x=x, per_v=per_v, alpha=alpha)
                return v

            fused = euler_sample(velocity, noise, self.config.flow_steps)  # Eq. (5)
            per_h = last["x"][:, None] + dt * last["per_v"]
            per_h = torch.where(self.mask[None, :, :, None], per_h, torch.zeros(()))
            return Prediction(fused, per_h, last["alpha"], last["d"])
        finally:
            self.train(was_training)
