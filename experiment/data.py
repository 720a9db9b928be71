"""The training data of `train_toy.py`: chunks of length H cut from the demonstrations.

Reading order: with `train_toy.py`. Each sample is (observation, the next H actions); the actions
are target positions, so a chunk that runs past its episode's end is filled with the episode's
last action ("stay where the task ended"). Two action representations (`REPRESENTATIONS`):

- "positions": every step's PD target relative to the agent's position at the chunk's start;
- "increments": step 1 relative to the agent, each later step relative to the step before it
  (per-step deltas, as LIBERO's delta-mode controller takes them); decoded by a cumulative sum.

`NormalizedPolicy` (below) undoes both. The z-score statistics are pooled over the chunk's steps
(one mean and std per action dimension, pi0's normalization) or, with `per_index`, one per step.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

import toy_env
from policy import MoHPolicy, Prediction


REPRESENTATIONS = ("positions", "increments")


def build_dataset(demos: list[toy_env.Episode], H: int, representation: str = "positions",
                  origin: slice | None = toy_env.AGENT_XY) -> tuple[torch.Tensor, torch.Tensor]:
    """Every (observation, next H actions) pair of every episode: obs (M, obs_dim), chunks (M, H, D).

    A chunk that runs past its episode's end is filled with the episode's last action: the
    actions are target positions, so repeating the last one means "stay where the task ended".
    `origin` is where the agent's position sits in the observation; None keeps the actions as
    they are (forces, as in benchmarks/pointmaze.py, are not relative to anything).
    """
    if representation not in REPRESENTATIONS:
        raise ValueError(f"representation: expected one of {REPRESENTATIONS}, got {representation!r}")
    obs, chunks = [], []
    for ep in demos:
        T = len(ep.actions)
        idx = np.minimum(np.arange(T)[:, None] + np.arange(H)[None, :], T - 1)  # Eq. (1): a_t .. a_{t+H-1}
        targets = ep.actions[idx]
        if origin is not None:
            targets = targets - ep.observations[:, None, origin]  # relative to the chunk's start
        if representation == "increments":
            targets = np.diff(targets, axis=1, prepend=np.zeros_like(targets[:, :1]))
        obs.append(ep.observations)
        chunks.append(targets)
    return torch.from_numpy(np.concatenate(obs)), torch.from_numpy(np.concatenate(chunks))


def decode(chunks: torch.Tensor, representation: str) -> torch.Tensor:
    """Chunks (..., H, D) in `representation` -> targets relative to the chunk's start."""
    return chunks.cumsum(dim=-2) if representation == "increments" else chunks


def data_stats(obs: torch.Tensor, chunks: torch.Tensor, per_index: bool = False) -> dict[str, torch.Tensor]:
    """z-score statistics (pi0's normalization), saved with every checkpoint: act_mean/act_std of
    shape (D,) pooled over the chunk's steps, or (H, D) with `per_index`."""
    flat = chunks if per_index else chunks.reshape(-1, chunks.shape[-1])
    return {"obs_mean": obs.mean(0), "obs_std": obs.std(0).clamp_min(1e-2),
            "act_mean": flat.mean(0), "act_std": flat.std(0).clamp_min(1e-2)}


def normalized_dataset(demos: list[toy_env.Episode], H: int, H_stats: int, representation: str = "positions",
                       per_index: bool = False, origin: slice | None = toy_env.AGENT_XY
                       ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """The chunks of `demos` (length H) z-scored: obs (M, obs_dim), chunks (M, H, D) and the
    statistics, pooled over the first H_stats steps (so that policies of every length share them)
    or, with per_index, one per step over all H. `origin` as in `build_dataset`."""
    obs, chunks = build_dataset(demos, H, representation, origin)
    stats = data_stats(obs, chunks if per_index else chunks[:, :H_stats], per_index)
    return (obs - stats["obs_mean"]) / stats["obs_std"], (chunks - stats["act_mean"]) / stats["act_std"], stats


DEMO_SEED_STRIDE = 1_000_000
"""Training seed s learns from the successful expert episodes of episode seeds s * 10^6, s * 10^6 + 1,
... (seed 0: 0, 1, ...), so the seeds' data differ and their spread includes the data's; the
evaluation episode ranges (50,000+ validation, 100,000+ and 300,000+ evaluation) lie between."""


def demo_seed(seed: int) -> int:
    """The first episode seed of training seed `seed`'s demonstrations."""
    return seed * DEMO_SEED_STRIDE


class NormalizedPolicy:
    """A trained policy plus the data statistics it was trained with (saved beside it).

    Takes raw observations (B, obs_dim) and returns chunks in the environment's action units.
    The policy predicts chunks relative to the agent's position at the chunk's start (delta
    actions): near a target the numbers to get right are small, which
    a small network learns far more precisely than absolute positions on the whole table.
    Disagreement is left in normalized action units (Algorithm 1 only uses its ratios).
    """

    def __init__(self, policy: MoHPolicy, stats: dict[str, Tensor], representation: str = "positions",
                 origin: slice | None = toy_env.AGENT_XY):
        self.policy, self.stats, self.representation, self.origin = policy.eval(), stats, representation, origin
        self.horizons = policy.horizons

    def __call__(self, obs: np.ndarray, noise: Tensor | None = None) -> Prediction:
        s, H = self.stats, self.horizons[-1]
        x = (torch.as_tensor(obs, dtype=torch.float32) - s["obs_mean"]) / s["obs_std"]
        pred = self.policy.predict(x, noise=noise if self.policy.config.objective == "flow" else None)
        mean, std = (s[k] if s[k].dim() == 1 else s[k][:H] for k in ("act_mean", "act_std"))  # pooled or per step
        fused = decode(pred.fused * std + mean, self.representation)
        per_h = decode(pred.per_horizon * std + mean, self.representation)
        if self.origin is not None:  # relative to the agent's position (None: forces, as they are)
            origin = torch.as_tensor(obs[:, self.origin], dtype=torch.float32)  # (B, D)
            fused, per_h = fused + origin[:, None], per_h + origin[:, None, None]
        return pred._replace(fused=fused, per_horizon=per_h)
