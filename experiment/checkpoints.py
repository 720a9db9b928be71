"""Checkpoints for `train_toy.py`: written atomically, loaded with weights_only=True, and refused
with a clear message when they are unreadable or were trained with another config; and a policy's
training state part-way (`Partial`), so that a killed run goes on from where it was.

Reading order: plumbing; nothing here is the method.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from experiment.output_files import atomic_write
from policy import MoHPolicy, PolicyConfig


STATS = ("obs_mean", "obs_std", "act_mean", "act_std")  # the normalization saved beside the weights
# Run settings added to the key after checkpoints were written, at the value those were trained with
# (before per-seed demonstrations every seed learnt from episode seeds 0, 1, ...).
RUN_FIELDS_ADDED = {"representation": "positions", "per_index_norm": False, "demo_seed": 0, "world_size": 1,
                    "balance_stats": "global", "threads": 1}


class CheckpointError(RuntimeError):
    pass


def load_checkpoint(path: Path, key: dict) -> tuple[MoHPolicy, dict] | None:
    """The policy stored at `path` if it was trained with `key`; None if there is no file."""
    if not path.exists():
        return None
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        stored = {**RUN_FIELDS_ADDED, **json.loads(ckpt["key"])}
        stored["policy"] = _with_new_fields(stored["policy"])
    except Exception as e:  # a truncated or foreign file
        raise CheckpointError(f"cannot read checkpoint {path} ({type(e).__name__}); delete it to retrain") from None
    if stored != key:
        raise CheckpointError(f"checkpoint {path} was trained with another config (differs in: "
                              f"{_differing(stored, key)}); use another --out/--ckpt-dir or delete it")
    policy = MoHPolicy(PolicyConfig(**{**key["policy"], "horizons": tuple(key["policy"]["horizons"])}))
    try:  # the key matches, but the tensors may not (an older format, extra or missing entries)
        policy.load_state_dict(ckpt["state_dict"])
        stats = {name: ckpt["stats"][name] for name in STATS}
        if not all(isinstance(t, torch.Tensor) and torch.isfinite(t).all() for t in stats.values()):
            raise ValueError("non-finite or missing statistics")
    except Exception as e:
        raise CheckpointError(f"cannot read checkpoint {path} ({type(e).__name__}: its tensors do not fit the "
                              f"policy); delete it to retrain") from None
    return policy.eval(), stats


def _differing(stored: dict, key: dict) -> str:
    """The fields of a stored key that differ from the wanted one, sorted and comma-separated."""
    return ", ".join(sorted(k for k in set(stored) | set(key) if stored.get(k) != key.get(k)))


def _with_new_fields(policy: dict) -> dict:
    """A stored policy config plus the PolicyConfig fields added after it was written, at their
    defaults: a checkpoint written before a field existed was trained as that default."""
    fresh = PolicyConfig(obs_dim=policy["obs_dim"], act_dim=policy["act_dim"]).to_dict()
    return {**fresh, **policy}


def save_checkpoint(path: Path, key: dict, policy: MoHPolicy, stats: dict) -> None:
    ckpt = {"key": json.dumps(key, sort_keys=True), "state_dict": policy.state_dict(), "stats": stats}
    atomic_write(path, lambda tmp: torch.save(ckpt, tmp))


@dataclass
class Partial:
    """A policy's training state part-way, at `path` beside its checkpoint: the step reached, the
    weights, the optimizer's moments, the batch generator's and torch's global random state (the
    gate noise). `training.train_policy` saves it every `every_s` seconds (at a step boundary) and
    goes on from it when it matches `key`, so that a run killed mid-training continues and ends with
    the weights an uninterrupted run has, bit for bit; the file goes once the checkpoint is written."""

    path: Path
    key: dict  # the checkpoint's key (training.train_key): a state of another config is refused
    every_s: float = 600.0
    _last: float = field(default_factory=time.perf_counter, repr=False)

    def load(self) -> dict | None:
        """The saved state (step, model, optimizer, generator, rng, elapsed_s), None if there is none."""
        if not self.path.exists():
            return None
        try:
            state = torch.load(self.path, map_location="cpu", weights_only=True)
            stored = json.loads(state["key"])
        except Exception as e:
            raise CheckpointError(f"cannot read partial training state {self.path} ({type(e).__name__}); "
                                  f"delete it to train from the start") from None
        key = json.loads(json.dumps(self.key, sort_keys=True))  # as stored: tuples read back as lists
        if stored != key:
            raise CheckpointError(f"partial training state {self.path} is of another config (differs in: "
                                  f"{_differing(stored, key)}); delete it to train from the start")
        return state

    def due(self) -> bool:
        return time.perf_counter() - self._last >= self.every_s

    def save(self, step: int, model, opt, gen: torch.Generator, elapsed_s: float) -> None:
        state = {"key": json.dumps(self.key, sort_keys=True), "step": step, "model": model.state_dict(),
                 "optimizer": opt.state_dict(), "generator": gen.get_state(), "rng": torch.get_rng_state(),
                 "elapsed_s": elapsed_s}
        atomic_write(self.path, lambda tmp: torch.save(state, tmp))
        self._last = time.perf_counter()

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
