"""Closed-loop evaluation: all episodes of a task stepped in lockstep, one policy call per replan.

Reading order: after `policy.py`, `toy_env.py` and `experts.py`; `train_toy.py` calls it. Implements the
paper's evaluation protocol (arXiv 2511.19433, section "Experimental Setup": execute the first
5 actions of each chunk) and its dynamic inference (Algorithm 1, section "Dynamic Inference via
Horizon Consensus"), where each episode executes its own consensus prefix K_exec.

Shapes: B episodes, N horizons, H chunk length, D action dim.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

import toy_env
from consensus import AdaptiveTemporalEnsemble, consensus_length
from experiment.data import NormalizedPolicy


GATE_STEPS = 3
"""The gate's weights are read over a chunk's first 3 steps, where every horizon (3 and up) is valid."""


@dataclass
class Rollouts:
    """The outcome of one policy on one task."""

    success: np.ndarray  # (B,) bool, one per episode seed
    out_of_steps: np.ndarray | None = None  # (B,) bool: ended at the step limit without success
    executed: list[int] = field(default_factory=list)  # K_exec of every predicted chunk
    alpha_mean: np.ndarray | None = None  # (N, H) mean gate weights over all predictions (read over GATE_STEPS)
    trace: list[dict] = field(default_factory=list)  # episode 0: one entry per replanning step

    @property
    def throughput(self) -> float:
        """Mean number of actions executed per predicted chunk (the paper's throughput)."""
        return float(np.mean(self.executed)) if self.executed else 0.0


def evaluate(policy: NormalizedPolicy, task: str, seeds: list[int], n_exec: int = 5,
             dynamic: dict | None = None, noise_seed: int = 0, ate: dict | None = None,
             make_env=toy_env.make) -> Rollouts:
    """Roll out `policy` on the episode `seeds` of `task` in lockstep.

    Fixed execution runs the first `n_exec` actions of each chunk; `dynamic={"r": .., "n": ..,
    "m": ..}` runs Algorithm 1's prefix instead; `ate={"alpha": .., "k": ..}` queries the policy
    at every step and executes CogACT's adaptive temporal ensemble of the last k chunks. Each
    call draws noise for every episode, so an episode's noise does not depend on which other
    episodes are still running. `make_env(task)` builds one environment (toy_env's by default).
    """
    hs = policy.horizons
    H, D = hs[-1], policy.policy.config.act_dim
    envs = [make_env(task) for _ in seeds]
    obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(envs, seeds)])
    active = np.ones(len(seeds), bool)
    out = Rollouts(success=np.zeros(len(seeds), bool), out_of_steps=np.zeros(len(seeds), bool))
    alpha_sum, calls = torch.zeros(len(hs), H), 0
    gen = torch.Generator().manual_seed(noise_seed)
    ensemble = AdaptiveTemporalEnsemble(**ate) if ate is not None else None
    while active.any():
        idx = np.flatnonzero(active)
        noise = torch.randn(len(seeds), H, D, generator=gen)[idx]
        pred = policy(obs[idx], noise)
        if ensemble is not None:  # one ensembled action per call; finished rows are kept at 0
            full = torch.zeros(len(seeds), H, D)
            full[idx] = pred.fused
            pred = pred._replace(fused=ensemble(full)[idx][:, None])
            k_exec = torch.ones(len(idx), dtype=torch.long)
        elif dynamic is None:
            k_exec = torch.full((len(idx),), min(n_exec, H), dtype=torch.long)
        else:
            k_exec = consensus_length(pred.disagreement, hs, **dynamic)  # Alg. 1
        alpha_sum += pred.alpha.sum(0)
        calls += len(idx)
        out.executed.extend(k_exec.tolist())
        if active[0]:
            out.trace.append({"agent": obs[0, :2].tolist(), "k_exec": int(k_exec[0]),
                              "disagreement": pred.disagreement[0].tolist(),
                              "chunk": pred.fused[0].tolist()})
        chunks = pred.fused.numpy()
        for j, i in enumerate(idx):
            for k in range(int(k_exec[j])):
                obs[i], _, terminated, truncated, info = envs[i].step(chunks[j, k])
                if terminated or truncated:
                    active[i], out.success[i] = False, info["is_success"]
                    out.out_of_steps[i] = truncated and not info["is_success"]
                    break
    out.alpha_mean = (alpha_sum / max(calls, 1)).numpy()
    return out


def evaluate_tasks(policy: NormalizedPolicy, tasks: list[str], seeds: list[int], **kwargs) -> dict[str, "Rollouts"]:
    """`evaluate` on every task of `tasks`, the same episode seeds and settings: task -> Rollouts."""
    return {t: evaluate(policy, t, seeds, **kwargs) for t in tasks}


def record_episode(policy: NormalizedPolicy, task: str, seed: int, n_exec: int = 5, noise_seed: int = 0,
                   every: int = 3, make_env=toy_env.make) -> tuple[list[np.ndarray], bool]:
    """Rendered frames (H, W, 3) of one episode with fixed execution of n_exec actions, one every
    `every` control steps and the last, and its success."""
    env = make_env(task, render_mode="rgb_array")
    obs, _ = env.reset(seed=int(seed))
    gen = torch.Generator().manual_seed(noise_seed)
    frames, done, info, steps = [env.render()], False, {"is_success": False}, 0
    while not done:
        noise = torch.randn(1, policy.horizons[-1], policy.policy.config.act_dim, generator=gen)
        chunk = policy(obs[None], noise).fused[0].numpy()
        for action in chunk[:n_exec]:
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            steps += 1
            if done or steps % every == 0:
                frames.append(env.render())
            if done:
                break
    return frames, bool(info["is_success"])


def run_record(name: str, objective: str, horizons, execution: str, n_exec: int, r: float | None,
               seed: int, results: dict[str, Rollouts]) -> dict:
    """One entry of results.json's "runs": the outcome of one policy on every task."""
    success = {t: float(res.success.mean()) for t, res in results.items()}
    return {"name": name, "objective": objective, "horizons": list(horizons), "execution": execution,
            "n_exec": n_exec, "r": r, "seed": seed,
            "episodes_per_task": len(next(iter(results.values())).success), "success": success,
            "outcomes": {t: res.success.astype(int).tolist() for t, res in results.items()},
            "out_of_steps": {t: int(res.out_of_steps.sum()) for t, res in results.items()},
            "avg_success": float(np.mean(list(success.values()))),
            "throughput": float(np.mean([res.throughput for res in results.values()]))}
