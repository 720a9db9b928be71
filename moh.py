"""Mixture of Horizons: horizon sets, masks, the gate, fusion and the balance loss.

Reading order: this is the first file. It holds the method of the paper's section
"Mixture of Horizons" (arXiv 2511.19433, Eq. 9-17) as small functions on tensors, so that
it can be lifted into any full-attention action transformer. `flow.py` (the flow-matching
objective) and `consensus.py` (Algorithm 1) come next; `policy.py` composes all three into a
trainable policy.

Dimension legend, used in every file of this project:
    B batch, N number of horizons, H maximum horizon (chunk length, H = h_N),
    D action dim, C context tokens, W model width, S flow steps.

Steps are 0-based in code: step k of the paper (1-based) is index k - 1 here, so horizon h
is valid at indices 0 .. h - 1.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F

# ---------------------------------------------------------------------------------------
# Input checks shared by the modules of this project
# ---------------------------------------------------------------------------------------


class NonFiniteError(ValueError):
    """A tensor holds NaN or inf: bad input, or (inside a training step) diverged weights."""


def check_tensor(name: str, x, ndim: int, finite: bool = True) -> Tensor:
    """Raise ValueError unless `x` is a floating tensor of `ndim` dims (NonFiniteError unless finite)."""
    if not isinstance(x, Tensor) or not x.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point torch.Tensor, got {type(x).__name__}")
    if x.dim() != ndim:
        raise ValueError(f"{name}: expected {ndim} dims, got shape {tuple(x.shape)}")
    if finite and not torch.isfinite(x).all():
        raise NonFiniteError(f"{name}: contains NaN or inf")
    return x


# ---------------------------------------------------------------------------------------
# Horizon sets and the mask (Eq. 10, action chunk rearrangement)
# ---------------------------------------------------------------------------------------


def check_horizons(horizons) -> tuple[int, ...]:
    """Validate a horizon set h_1 <= ... <= h_N and return it as a tuple of ints.

    The maximum horizon H is always `horizons[-1]` (the paper's h_N = H). A horizon may repeat
    only for the paper's identical-horizon ablation (ten copies of H = 30): a shared transformer
    gives repeated copies the same input, so they predict the same chunk.
    """
    try:
        hs = tuple(horizons)
    except TypeError:
        raise ValueError(f"horizons: expected a sequence of ints, got {horizons!r}") from None
    if not hs:
        raise ValueError("horizons: expected a non-empty sequence")
    for h in hs:
        if isinstance(h, bool) or not isinstance(h, int) or h < 1:
            raise ValueError(f"horizons: expected Python ints >= 1, got {hs!r}")
    if any(a > b for a, b in zip(hs, hs[1:])):
        raise ValueError(f"horizons: expected non-decreasing values, got {hs!r}")
    return hs


def horizons_from_stride(h_max: int, stride: int) -> tuple[int, ...]:
    """(stride, 2*stride, ..., h_max), the paper's evenly spaced horizon sets."""
    for name, v in (("h_max", h_max), ("stride", stride)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: expected an int >= 1, got {v!r}")
    if h_max % stride:
        raise ValueError(f"stride: expected a divisor of h_max={h_max}, got {stride}")
    return tuple(range(stride, h_max + 1, stride))


def horizon_mask(horizons) -> Tensor:
    """Bool (N, H): True where step index k < h_n, i.e. horizon h_n predicts step k."""
    hs = check_horizons(horizons)
    steps = torch.arange(hs[-1])
    return steps[None, :] < torch.tensor(hs)[:, None]  # Eq. (10): A^(h) = (a_1, ..., a_h)


def active_counts(horizons) -> Tensor:
    """Long (H,): |H_k|, the number of horizons valid at each step index k."""
    return horizon_mask(horizons).sum(0)


# ---------------------------------------------------------------------------------------
# The gate and the fusion (Eq. 12-13)
# ---------------------------------------------------------------------------------------


def _check_alpha_like(name: str, x: Tensor, horizons: tuple[int, ...]) -> None:
    N, H = len(horizons), horizons[-1]
    if x.shape[1:] != (N, H):
        raise ValueError(f"{name}: expected shape (B, {N}, {H}) for horizons {horizons}, "
                         f"got {tuple(x.shape)}")


def gate_softmax(logits: Tensor, horizons) -> Tensor:
    """Gate weights alpha (B, N, H) from gate logits g (B, N, H), Eq. (12).

    At each step the softmax runs over the horizons valid there; invalid entries are exactly 0.
    Softmax subtracts the maximum, so any finite logits (even +-1e4) give finite weights.
    """
    hs = check_horizons(horizons)
    check_tensor("logits", logits, 3)
    _check_alpha_like("logits", logits, hs)
    mask = horizon_mask(hs).to(logits.device)
    return logits.masked_fill(~mask, float("-inf")).softmax(dim=1)  # Eq. (12)


def uniform_alpha(horizons, batch: int, dtype=torch.float32) -> Tensor:
    """Average fusion (the paper's no-gate ablation): alpha = 1/|H_k| on valid horizons."""
    mask = horizon_mask(horizons).to(dtype)
    return (mask / mask.sum(0, keepdim=True)).expand(batch, -1, -1)


def fuse(per_horizon: Tensor, alpha: Tensor) -> Tensor:
    """Fused chunk (B, H, D) = sum_h alpha[:, h, k] * per_horizon[:, h, k, :], Eq. (13).

    per_horizon (B, N, H, D) may hold anything at invalid (padded) slots: they carry alpha = 0
    and are zeroed before the sum, so even a NaN there cannot leak into the result.
    """
    check_tensor("per_horizon", per_horizon, 4, finite=False)
    check_tensor("alpha", alpha, 3)
    if per_horizon.shape[:3] != alpha.shape:
        raise ValueError(f"alpha: expected shape {tuple(per_horizon.shape[:3])} to match "
                         f"per_horizon, got {tuple(alpha.shape)}")
    valid = (alpha > 0).unsqueeze(-1)
    per_horizon = torch.where(valid, per_horizon, torch.zeros_like(per_horizon))
    return (alpha.unsqueeze(-1) * per_horizon).sum(dim=1)  # Eq. (13)


class GateHead(nn.Module):
    """The paper's linear gate: Linear(W -> 1) on each copy's hidden state at each step.

    In training, optional learnable noise is added to the logits as the authors do:
    std = softplus(Linear(W -> 1)(hidden)) + 0.01, times a standard normal draw.
    Together about 2 * W parameters (the paper's "~2k parameters" at W = 1024).
    """

    def __init__(self, width: int, noise: bool = True):
        super().__init__()
        # No bias: one bias shared by all horizons cancels in the softmax of Eq. (12).
        self.logit = nn.Linear(width, 1, bias=False)
        self.noise_std = nn.Linear(width, 1) if noise else None

    def forward(self, hidden: Tensor) -> Tensor:
        """hidden (..., W) -> gate logits g (...)."""
        g = self.logit(hidden).squeeze(-1)
        if self.training and self.noise_std is not None:
            std = F.softplus(self.noise_std(hidden).squeeze(-1)) + 0.01
            g = g + std * torch.randn_like(g)
        return g


# ---------------------------------------------------------------------------------------
# Losses (Eq. 14-17)
# ---------------------------------------------------------------------------------------


def interval_matrix(horizons) -> tuple[Tensor, Tensor]:
    """The partition of the steps by the boundaries {0, h_1, ..., h_N} (Eq. 14).

    Returns `steps` (N, H), row i the indicator of the steps of interval (h_{i-1}, h_i]
    divided by its size |S_i|, and `active` (N, N), row i True for the horizons h > h_{i-1}.
    A repeated horizon makes an empty interval: its row of `steps` is all 0.
    """
    hs = check_horizons(horizons)
    lower = torch.tensor((0,) + hs[:-1])  # h_{i-1}
    upper = torch.tensor(hs)  # h_i
    k = torch.arange(hs[-1])
    in_interval = (k[None, :] >= lower[:, None]) & (k[None, :] < upper[:, None])
    steps = in_interval.float() / (upper - lower).clamp_min(1)[:, None].float()
    active = upper[None, :] > lower[:, None]  # H_i = {h in H : h > h_{i-1}}
    return steps, active


def balance_loss(alpha: Tensor, horizons, eps: float = 1e-10, reduce_usage=None) -> Tensor:
    """Horizon-utilisation balance loss L_bal, Eq. (14-16): a scalar >= 0.

    alpha (B, N, H). For each interval (h_{i-1}, h_i], the usage of each active horizon is its
    weight averaged over the batch and the interval's steps; CV^2 = Var / (Mean^2 + eps) uses the
    unbiased (N_i - 1) variance, as the authors' code does. Intervals with one active horizon are
    skipped (so are the empty intervals of a repeated horizon) and the loss is the mean over the
    rest (0 for a single horizon).

    `reduce_usage`, if given, maps this batch's usage (N intervals, N horizons) to the usage to
    use instead: under data parallelism, the mean over all ranks (`experiment/distributed.py`), so
    that the "batch" of Eq. (14) is the global batch rather than one rank's shard.
    """
    hs = check_horizons(horizons)
    check_tensor("alpha", alpha, 3)
    _check_alpha_like("alpha", alpha, hs)
    if alpha.shape[0] == 0:
        raise ValueError("alpha: expected a batch of at least 1 row (the usage of Eq. 14 is a mean over it), got B = 0")
    steps, active = (t.to(alpha.device) for t in interval_matrix(hs))
    usage = steps.to(alpha.dtype) @ alpha.mean(dim=0).T  # Eq. (14): (interval i, horizon n)
    if reduce_usage is not None:
        usage = reduce_usage(usage)
    n_act = active.sum(dim=1)
    keep = (n_act > 1) & (steps.sum(dim=1) > 0)  # I: intervals with |H_i| > 1 (and a step)
    if not keep.any():
        return alpha.sum() * 0.0
    usage, active, n_act = usage[keep], active[keep], n_act[keep].to(alpha.dtype)
    usage = usage * active
    mean = usage.sum(dim=1) / n_act
    var = (((usage - mean[:, None]) ** 2) * active).sum(dim=1) / (n_act - 1)
    cv2 = var / (mean**2 + eps)  # Eq. (16)
    return cv2.mean()  # Eq. (15)


def per_horizon_loss(error: Tensor, horizons) -> Tensor:
    """L^(h) for each horizon, (N,): the mean of an elementwise error (B, N, H, D) over the
    batch, the first h_n steps and D. L_ind = per_horizon_loss(...).sum() (Eq. 17).

    Entries at padded steps k >= h_n are ignored, whatever they hold.
    """
    hs = check_horizons(horizons)
    check_tensor("error", error, 4, finite=False)
    B, N, H, D = error.shape
    if B == 0 or D == 0:
        raise ValueError(f"error: expected B >= 1 and D >= 1 (L^(h) is a mean over them), got shape {tuple(error.shape)}")
    _check_alpha_like("error", error[..., 0], hs)
    mask = horizon_mask(hs).to(error.device)[None, :, :, None]
    total = torch.where(mask, error, torch.zeros_like(error)).sum(dim=(0, 2, 3))
    return total / (B * D * torch.tensor(hs, dtype=error.dtype, device=error.device))


def implicit_step_weights(horizons, lambda_ind: float = 1.0) -> Tensor:
    """The per-step weights that MoH's objective implicitly puts on a chunk, (H,) with mean 1.

    For the paper's loss-reweighting ablation: a single-horizon policy trained with these weights
    on its per-step errors gets MoH's emphasis on early steps without MoH. Derivation: suppose
    every horizon makes the same error e_k at step k (k = 0 .. H-1), which is all a single
    horizon can do. L_mix averages the fused error over the H steps, and L^(h) averages it over
    the first h steps (Eq. 17, `per_horizon_loss`), so

        L_mix + lambda_ind * sum_n L^(h_n) = sum_k e_k * ( 1/H + lambda_ind * sum_{n : h_n > k} 1/h_n ).

    Step k's weight is 1/H plus 1/h_n for every horizon still active at k: early steps count in
    every horizon's average, late steps only in the long ones'. The weights sum to
    1 + lambda_ind * N; dividing by their mean (1 + lambda_ind * N) / H makes their mean 1, so
    the reweighted loss keeps the scale of the unweighted one. For {3, 6, ..., 30}: 2.75 on
    steps 1-3, falling to 0.18 on steps 28-30.
    """
    hs = check_horizons(horizons)
    if not lambda_ind >= 0:
        raise ValueError(f"lambda_ind: expected a number >= 0, got {lambda_ind!r}")
    H = hs[-1]
    inverse = horizon_mask(hs).double() / torch.tensor(hs, dtype=torch.float64)[:, None]  # 1/h_n where k < h_n
    weights = 1.0 / H + lambda_ind * inverse.sum(dim=0)
    return (weights / weights.mean()).float()
