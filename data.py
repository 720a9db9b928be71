"""The training data of `train_toy.py`: chunks of length H cut from the demonstrations.

Reading order: with `train_toy.py`. Each sample is (observation, the next H actions); the actions
are target positions, so a chunk that runs past its episode's end is filled with the episode's
last action ("stay where the task ended"), and chunks are made relative to the agent's position
at the chunk's start (see `rollout.NormalizedPolicy`, which undoes it).
"""

from __future__ import annotations

import numpy as np
import torch

import toy_env


def build_dataset(demos: list[toy_env.Episode], H: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Every (observation, next H actions) pair of every episode: obs (M, obs_dim), chunks (M, H, D).

    A chunk that runs past its episode's end is filled with the episode's last action: the
    actions are target positions, so repeating the last one means "stay where the task ended".
    Chunks are relative to the agent's position when the chunk starts (see `rollout.py`).
    """
    obs, chunks = [], []
    for ep in demos:
        T = len(ep.actions)
        idx = np.minimum(np.arange(T)[:, None] + np.arange(H)[None, :], T - 1)  # Eq. (1): a_t .. a_{t+H-1}
        obs.append(ep.observations)
        chunks.append(ep.actions[idx] - ep.observations[:, None, toy_env.AGENT_XY])
    return torch.from_numpy(np.concatenate(obs)), torch.from_numpy(np.concatenate(chunks))


def data_stats(obs: torch.Tensor, chunks: torch.Tensor) -> dict[str, torch.Tensor]:
    """z-score statistics (pi0's normalization); saved with every checkpoint."""
    flat = chunks.reshape(-1, chunks.shape[-1])
    return {"obs_mean": obs.mean(0), "obs_std": obs.std(0).clamp_min(1e-2),
            "act_mean": flat.mean(0), "act_std": flat.std(0).clamp_min(1e-2)}
