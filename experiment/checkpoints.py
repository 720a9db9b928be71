"""Checkpoints for `train_toy.py`: written atomically, loaded with weights_only=True, and refused
with a clear message when they are unreadable or were trained with another config; a policy's
training state part-way (`Partial`), so that a killed run goes on from where it was; and the
manifest of a folder of checkpoints shipped in the repository (`write_manifest`, `check_manifest`):
the commit and code fingerprint that trained them and each file's sha256.

Reading order: plumbing; nothing here is the method.
"""

from __future__ import annotations

import hashlib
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
        """The saved state (step, model, optimizer, generator, rng, elapsed_s, and ema under --ema), None
        if there is none."""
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

    def save(self, step: int, model, opt, gen: torch.Generator, elapsed_s: float, ema: dict | None = None) -> None:
        state = {"key": json.dumps(self.key, sort_keys=True), "step": step, "model": model.state_dict(),
                 "optimizer": opt.state_dict(), "generator": gen.get_state(), "rng": torch.get_rng_state(),
                 "elapsed_s": elapsed_s}
        if ema is not None:  # the weights' moving average (--ema), which the run goes on averaging
            state["ema"] = ema
        atomic_write(self.path, lambda tmp: torch.save(state, tmp))
        self._last = time.perf_counter()

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)


MANIFEST = "manifest.json"  # beside shipped checkpoints: where they came from, and each file's sha256


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_manifest(folder: Path, trained_by: Path, about: str) -> dict:
    """Write `folder`/manifest.json for the checkpoints (*.pt) in `folder`: the commit and code
    fingerprint of the run that trained them (`trained_by`, its results.json, committed beside them),
    its preset and seeds, and each file's size and sha256."""
    folder, trained_by = Path(folder), Path(trained_by)
    run = json.loads(trained_by.read_text())
    files = sorted(folder.glob("*.pt"))
    if not files:
        raise ValueError(f"folder: expected checkpoints (*.pt) in {str(folder)!r}, found none")
    manifest = {"about": about, "trained_by": trained_by.name, "commit": run["provenance"]["commit"],
                "fingerprint": run["provenance"]["fingerprint"], "preset": run["config"]["preset"],
                "seeds": run["config"]["seeds"], "policies": run["config"]["policies"],
                "files": {p.name: {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in files}}
    atomic_write(folder / MANIFEST, lambda tmp: Path(tmp).write_text(json.dumps(manifest, indent=1) + "\n"))
    return manifest


def check_manifest(folder: Path) -> dict | None:
    """The manifest of `folder` once every checkpoint in it is the file it lists (same sha256, none
    missing, none unlisted); None if the folder has no manifest. A file changed since it was
    shipped is refused here, before its key is read."""
    path = Path(folder) / MANIFEST
    if not path.exists():
        return None
    try:
        listed = json.loads(path.read_text())["files"]
    except Exception as e:
        raise CheckpointError(f"cannot read {path} ({type(e).__name__})") from None
    present = {p.name for p in Path(folder).glob("*.pt")}
    if present != set(listed):
        raise CheckpointError(f"{path} lists {sorted(listed)} but the folder holds {sorted(present)}")
    for name, entry in sorted(listed.items()):
        if _sha256(Path(folder) / name) != entry["sha256"]:
            raise CheckpointError(f"checkpoint {Path(folder) / name} is not the file {path} lists (its sha256 "
                                  "differs): it changed since it was shipped")
    return json.loads(path.read_text())


def main(argv: list[str] | None = None) -> None:
    import argparse
    parser = argparse.ArgumentParser(prog="python -m experiment.checkpoints",
                                     description="write the manifest of a folder of shipped checkpoints")
    parser.add_argument("folder")
    parser.add_argument("--trained-by", required=True, help="the results.json of the run that trained them")
    parser.add_argument("--about", required=True, help="one sentence: what these checkpoints are")
    args = parser.parse_args(argv)
    manifest = write_manifest(Path(args.folder), Path(args.trained_by), args.about)
    print(f"{Path(args.folder) / MANIFEST}: {len(manifest['files'])} checkpoints from {manifest['commit']} "
          f"(fingerprint {manifest['fingerprint']})")


if __name__ == "__main__":
    main()
