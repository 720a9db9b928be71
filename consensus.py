"""Dynamic inference via horizon consensus (Algorithm 1) and, for comparison, CogACT's ATE.

Reading order: third, after `moh.py` and `flow.py`. Implements the paper's section "Dynamic
Inference via Horizon Consensus" (arXiv 2511.19433, Algorithm 1) and the adaptive temporal
ensemble the paper compares against (section "Comparison with Temporal Ensemble Strategy").

Shapes: B batch, N horizons, H maximum horizon, D action dim. Steps are 0-based indices in
code; the paper's step k is index k - 1, so "the first n steps" are indices 0 .. n - 1.
"""

from __future__ import annotations

from collections import deque

import torch
from torch import Tensor
from torch.nn import functional as F

from moh import active_counts, check_horizons, check_tensor


def disagreement(per_horizon: Tensor, fused: Tensor, alpha: Tensor) -> Tensor:
    """Gate-weighted l1 disagreement (B, H): d_k = sum_h alpha[k, h] * |a_k - a_k^(h)|_1.

    Alg. 1, line 5. per_horizon (B, N, H, D), fused (B, H, D), alpha (B, N, H). Padded slots
    carry alpha = 0 and are zeroed first, so whatever they hold never leaks in.
    """
    check_tensor("per_horizon", per_horizon, 4, finite=False)
    check_tensor("fused", fused, 3)
    check_tensor("alpha", alpha, 3)
    B, N, H, D = per_horizon.shape
    if fused.shape != (B, H, D) or alpha.shape != (B, N, H):
        raise ValueError(f"fused, alpha: expected shapes {(B, H, D)} and {(B, N, H)}, "
                         f"got {tuple(fused.shape)} and {tuple(alpha.shape)}")
    dist = (fused.unsqueeze(1) - per_horizon).abs().sum(-1)  # (B, N, H)
    dist = torch.where(alpha > 0, dist, torch.zeros_like(dist))
    return (alpha * dist).sum(dim=1)  # Alg. 1, line 5


def consensus_length(disagreement: Tensor, horizons, n: int = 5, m: int = 5,
                     r: float = 1.1) -> Tensor:
    """K_exec (B,), the number of leading actions to execute, by Algorithm 1 exactly.

    threshold = r * mean(d_1 .. d_n); K = n; for k = n+1 .. H: stop when |H_k| < m or
    d_k > threshold, else K = k. Each row of `disagreement` (B, H) is decided on its own.
    """
    hs = check_horizons(horizons)
    H = hs[-1]
    check_tensor("disagreement", disagreement, 2)
    if disagreement.shape[1] != H:
        raise ValueError(f"disagreement: expected last dim H={H}, got {tuple(disagreement.shape)}")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= H:
        raise ValueError(f"n: expected an int in [1, {H}], got {n!r}")
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"m: expected an int >= 1, got {m!r}")
    if not (isinstance(r, (int, float)) and r > 0):
        raise ValueError(f"r: expected a number > 0, got {r!r}")
    threshold = disagreement[:, :n].mean(dim=1, keepdim=True) * r  # Alg. 1, line 7
    enough = (active_counts(hs) >= m).to(disagreement.device)  # Alg. 1, line 10: |H_k| >= m
    ok = enough[None, n:] & (disagreement[:, n:] <= threshold)  # Alg. 1, line 10
    # K = n plus the length of the leading run of steps that pass (Alg. 1, lines 8-13).
    return n + ok.long().cumprod(dim=1).sum(dim=1)


class AdaptiveTemporalEnsemble:
    """CogACT's adaptive temporal ensemble (ATE), for the paper's comparison.

    The policy is queried at every control step. Each call receives the newest chunk (B, H, D)
    and returns the action (B, D) to execute now: the predictions for "now" of the last `k`
    chunks, weighted by softmax(alpha * cos_sim(prediction, newest prediction)).
    """

    def __init__(self, alpha: float = 0.1, k: int = 2):
        if not (isinstance(alpha, (int, float)) and alpha >= 0):
            raise ValueError(f"alpha: expected a number >= 0, got {alpha!r}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"k: expected an int >= 1, got {k!r}")
        self.alpha, self.k = float(alpha), k
        self.chunks: deque[Tensor] = deque(maxlen=k)

    def reset(self) -> None:
        self.chunks.clear()

    def __call__(self, chunk: Tensor) -> Tensor:
        check_tensor("chunk", chunk, 3)
        self.chunks.appendleft(chunk)  # index 0 is the newest chunk, i steps old at index i
        H = chunk.shape[1]
        preds = torch.stack([c[:, i] for i, c in enumerate(self.chunks) if i < H], dim=1)
        sim = F.cosine_similarity(preds, preds[:, :1], dim=-1)  # (B, K)
        w = (self.alpha * sim).softmax(dim=1)
        return (w.unsqueeze(-1) * preds).sum(dim=1)
