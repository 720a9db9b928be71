"""Flow matching for action chunks: the straight path, its velocity and the Euler sampler.

Reading order: second, after `moh.py`. Implements the paper's "Flow-matching policies"
preliminaries (arXiv 2511.19433, Eq. 2-5) and the time embedding the velocity network uses.

Convention (the paper's, used everywhere in this project): tau = 0 is pure noise and tau = 1
is data, A^(tau) = (1 - tau) * eps + tau * A. openpi, the authors' code base, runs the reverse
(t = 1 is noise, x_t = t * eps + (1 - t) * a, target eps - a, dt = -1/S); tau = 1 - t converts.

Shapes: B batch, H chunk length, D action dim, S flow steps.
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor

from moh import check_tensor


def _check_pair(noise: Tensor, actions: Tensor) -> None:
    check_tensor("noise", noise, 3)
    check_tensor("actions", actions, 3)
    if noise.shape != actions.shape:
        raise ValueError(f"noise: expected the shape of actions {tuple(actions.shape)}, "
                         f"got {tuple(noise.shape)}")


def interpolate(noise: Tensor, actions: Tensor, tau: Tensor) -> Tensor:
    """A^(tau) = (1 - tau) * eps + tau * A, Eq. (2). noise, actions (B, H, D); tau (B,)."""
    _check_pair(noise, actions)
    check_tensor("tau", tau, 1)
    if tau.shape[0] != noise.shape[0]:
        raise ValueError(f"tau: expected shape ({noise.shape[0]},), got {tuple(tau.shape)}")
    t = tau[:, None, None]
    return (1 - t) * noise + t * actions  # Eq. (2)


def target_velocity(noise: Tensor, actions: Tensor) -> Tensor:
    """u(eps, A) = A - eps, Eq. (3): the velocity of the straight path, (B, H, D)."""
    _check_pair(noise, actions)
    return actions - noise  # Eq. (3)


TAU_DISTS = ("beta", "uniform")


def sample_tau(batch: int, generator: torch.Generator | None = None, dist: str = "beta") -> Tensor:
    """Training times tau (B,): openpi's t ~ Beta(1.5, 1) * 0.999 + 0.001, then tau = 1 - t.

    In the paper's convention this puts more mass near the noise end (tau near 0), where the
    velocity is hardest to predict, and never samples tau = 1 exactly. Inverse-CDF sampling
    (the CDF of Beta(1.5, 1) is t^1.5) keeps it on torch's generator, so seeds reproduce.
    `dist="uniform"` draws t ~ U(0, 1) instead (same range and draws; a lever of the training
    recipe, docs/benchmark.md, decision 5).
    """
    if dist not in TAU_DISTS:
        raise ValueError(f"dist: expected one of {TAU_DISTS}, got {dist!r}")
    u = torch.rand(batch, generator=generator)
    t = (u ** (1 / 1.5) if dist == "beta" else u) * 0.999 + 0.001
    return 1 - t


def euler_sample(velocity_fn: Callable[[Tensor, Tensor], Tensor], noise: Tensor,
                 steps: int = 10) -> Tensor:
    """Integrate dA/dtau = v from tau = 0 (noise) to tau = 1, Eq. (5): (B, H, D).

    `velocity_fn(x (B, H, D), tau (B,)) -> (B, H, D)` is called at tau = 0, 1/S, ..., (S-1)/S.
    """
    check_tensor("noise", noise, 3)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps: expected an int >= 1, got {steps!r}")
    dt = 1.0 / steps
    x = noise
    for i in range(steps):
        tau = torch.full((noise.shape[0],), i * dt, dtype=noise.dtype, device=noise.device)
        v = velocity_fn(x, tau)
        if not isinstance(v, Tensor) or v.shape != x.shape:
            raise ValueError(f"velocity_fn: expected a tensor of the noise's shape {tuple(x.shape)}, got "
                             f"{tuple(v.shape) if isinstance(v, Tensor) else type(v).__name__}")
        x = x + dt * v  # Eq. (5)
    return x


def time_embedding(tau: Tensor, dim: int, min_period: float = 4e-3,
                   max_period: float = 4.0) -> Tensor:
    """Sinusoidal embedding (B, dim) of tau (B,), periods from 4e-3 to 4.0 as in openpi."""
    if dim < 2 or dim % 2:
        raise ValueError(f"dim: expected an even int >= 2, got {dim!r}")
    frac = torch.linspace(0.0, 1.0, dim // 2, dtype=tau.dtype, device=tau.device)
    period = min_period * (max_period / min_period) ** frac
    angle = tau[:, None] * (2 * math.pi / period)[None, :]
    return torch.cat([angle.sin(), angle.cos()], dim=-1)
