"""The experiment's configuration: the policies a run can train, and every setting as one dataclass.

Reading order: with `train_toy.py`, whose command line is built from `Config` (one flag per field,
its docstring the help; cleanrl's pattern). `QUICK` and `PRESETS` are named sets of settings that
a flag given explicitly still overrides.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import experts
from experiment.cli import check_at_least, flag, parser_for
from experiment.data import REPRESENTATIONS, demo_seed
from flow import TAU_DISTS
from experiment.registry import DENSE, PAPER_STUDIES, POLICIES, SCALE_POINTS, SPECS, STUDY_NAMES, needs
from policy import PolicyConfig


@dataclass
class Config:
    out: str = ""
    """Output folder (default: runs/<timestamp>)."""
    ckpt_dir: str = ""
    """Checkpoint folder (default: <out>/checkpoints); a rerun reuses checkpoints whose config matches."""
    objective: str = "flow"
    """"flow" (flow matching) or "regression" (pi_reg, one-step L1)."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Training seeds; several give mean +- std over seeds."""
    quick: bool = False
    """Smoke run: tiny model, few steps and episodes, every code path of the default run."""
    evaluate_only: bool = False
    """Train nothing: every policy loads from a checkpoint of this config in --ckpt-dir, or the run
    stops at once with one line naming what is missing or stale."""
    demos_per_task: int = 200
    """Successful expert demonstrations per task (training seed s: episode seeds s * 10^6 on)."""
    episodes_per_task: int = 100
    """Evaluation episodes per task, the same seeds for every policy."""
    eval_seed: int = 100_000
    """First evaluation episode seed (far from the demonstration seeds)."""
    width: int = 32
    """Transformer width W."""
    depth: int = 2
    """Transformer blocks."""
    heads: int = 4
    """Attention heads."""
    context_tokens: int = 2
    """Tokens the observation is encoded into."""
    flow_steps: int = 10
    """S, the Euler steps of a flow policy's prediction (the paper's 10)."""
    train_steps: int = 2000
    """Optimizer steps per policy."""
    batch_size: int = 64
    """Chunks per optimizer step."""
    lr: float = 3e-3
    """Peak learning rate (AdamW, betas 0.9/0.95, as the authors)."""
    min_lr: float = 1e-5
    """Final learning rate of the cosine schedule."""
    warmup_steps: int = 100
    """Linear warm-up steps."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    ema: float = 0.0
    """Decay of an exponential moving average of the weights, which is then evaluated and saved in
    place of the last weights (0: none, the recipe's; a lever of docs/benchmark.md, decision 5)."""
    tau_dist: str = "beta"
    """The flow's training times: "beta" (openpi's Beta(1.5, 1), the recipe's) or "uniform"."""
    grad_clip: float = 1.0
    """Gradient-norm clip, as the authors."""
    balance_stats: str = "global"
    """Under torchrun: L_bal on usage averaged over all ranks ("global") or per rank ("local")."""
    n_exec: int = 5
    """Actions executed per chunk with fixed execution (the paper's 5); more than the shortest
    policy's chunk (H = 10) is an error, not capped."""
    dynamic_r: list[float] = field(default_factory=lambda: [1.0, 1.1, 1.2, 1.4])
    """Scaling ratios r of dynamic inference (Algorithm 1)."""
    dynamic_n: int = 5
    """Algorithm 1's minimum executed steps n (at most the chunk length 30 of MoH{3..30})."""
    dynamic_m: int = 5
    """Algorithm 1's minimum active horizons m (at most the 10 horizons of MoH{3..30})."""
    threads: int = 1
    """torch threads of each process that trains or evaluates. The numbers depend on it (float
    sums split differently), not on --jobs; 1 keeps a busy core from stalling the run."""
    jobs: int = 2
    """Processes that train, then evaluate, policies at a time (spawned workers); not under
    torchrun, where the ranks share the work."""
    film_every: int = 3
    """The rollout GIF keeps one frame every this many control steps (and the last)."""
    representation: str = "positions"
    """Chunk targets: "positions" (relative to the chunk's start) or "increments" (per step; data.py)."""
    per_index_norm: bool = False
    """z-score each chunk step with its own statistics instead of pooling over the steps."""
    policies: list[str] = field(default_factory=lambda: [name for name, _ in POLICIES])
    """The default run's policies, by name (also H=5, H=40 and the studies' variants); dynamic
    inference, gate weights and the MoH comparisons run for the MoH sets among them."""
    study: list[str] = field(default_factory=list)
    """Run these analyses instead of the default tables ("all": the paper's nine, not scale)."""
    scale_points: list[str] = field(default_factory=list)
    """The scale study's points to run, by label (default: all); a batch that fits a sitting, merged
    with the other batches' points and seeds by `python -m evidence.merge seeds`."""
    preset: str = ""
    """A named training regime whose settings apply unless a flag overrides them: "24000-steps", the
    recipe of docs/benchmark.md, decision 4 (the Claims table's regime; "" keeps the fast default)."""

    def __post_init__(self):
        check_at_least(self, {"episodes_per_task": 2})  # a paired difference needs two episodes
        check_at_least(self, {name: 1 for name in ("demos_per_task", "width", "depth", "heads",
                                                    "context_tokens", "flow_steps", "train_steps", "batch_size", "n_exec",
                                                    "dynamic_n", "dynamic_m", "threads", "jobs", "film_every")})
        check_at_least(self, {"eval_seed": 0, "warmup_steps": 0, "weight_decay": 0})
        check_at_least(self, {"lr": 0, "min_lr": 0, "grad_clip": 0}, strictly=True)
        if self.min_lr > self.lr:
            raise ValueError(f"--min-lr: expected at most --lr={self.lr}, got {self.min_lr}")
        if not 0 <= self.ema < 1:
            raise ValueError(f"--ema: expected a decay in [0, 1) (0: no average), got {self.ema}")
        if self.tau_dist not in TAU_DISTS:
            raise ValueError(f"--tau-dist: expected one of {TAU_DISTS}, got {self.tau_dist!r}")
        if self.balance_stats not in ("global", "local"):
            raise ValueError(f"--balance-stats: expected 'global' or 'local', got {self.balance_stats!r}")
        if not self.seeds or any(not 0 <= s < 2**31 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            # torch seeds a generator from a signed 64-bit integer, which a worker only meets mid-run
            raise ValueError(f"--seeds: expected distinct integers from 0 to 2**31 - 1, got {self.seeds}")
        lo, hi = self.eval_seed, self.eval_seed + self.episodes_per_task
        for seed in self.seeds:  # evaluating on a policy's own demonstrations would measure memory, not skill
            d_lo = demo_seed(seed)
            d_hi = d_lo + experts.attempts_for(self.demos_per_task)
            if lo < d_hi and d_lo < hi:
                raise ValueError(f"--eval-seed: episodes {lo}..{hi - 1} overlap the demonstrations of training seed "
                                 f"{seed} (episode seeds {d_lo}..{d_hi - 1}); expected a range outside them")
        if not self.dynamic_r or any(not (r > 0 and math.isfinite(r)) for r in self.dynamic_r):
            raise ValueError(f"--dynamic-r: expected finite numbers > 0, got {self.dynamic_r}")
        if "all" in self.study:  # the paper's nine; scale (ours, and the costliest) only when named
            named = [s for s in self.study if s != "all"]
            self.study = list(dict.fromkeys([*PAPER_STUDIES, *named]))
        unknown = [s for s in self.study if s not in STUDY_NAMES]
        if unknown:
            raise ValueError(f"--study: expected names from {list(STUDY_NAMES)} or 'all', got {unknown}")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"--representation: expected one of {REPRESENTATIONS}, got {self.representation!r}")
        unknown = [n for n in self.policies if n not in SPECS]
        if unknown or not self.policies or len(set(self.policies)) != len(self.policies):
            raise ValueError(f"--policies: expected distinct names from {list(SPECS)}, got {self.policies}")
        try:  # the model's own checks (policy.PolicyConfig), named by the flags that set them
            PolicyConfig(obs_dim=1, act_dim=1, objective=self.objective, width=self.width, heads=self.heads)
        except ValueError as e:
            name, message = str(e).split(": ", 1)
            raise ValueError(f"{flag(name)}: {message.replace('heads=', '--heads=')}") from None
        if "scale" in self.study and self.width != Config.width and not self.quick:
            raise ValueError(f"--width: the scale study sets the width of each of its points; run it at the default "
                             f"{Config.width}, got {self.width}")
        labels = [p for p, _ in SCALE_POINTS]
        if self.scale_points and ("scale" not in self.study or len(set(self.scale_points)) != len(self.scale_points)
                                  or not set(self.scale_points) <= set(labels)):
            raise ValueError(f"--scale-points: expected distinct labels from {labels} with --study scale, "
                             f"got {self.scale_points}")
        if self.preset in RENAMED:
            raise ValueError(f"--preset: {self.preset!r} is now {RENAMED[self.preset]!r} (named for its steps: "
                             "docs/benchmark.md, decision 4, showed no plateau)")
        if self.preset not in ("", *PRESETS):
            raise ValueError(f"--preset: expected one of {list(PRESETS)}, got {self.preset!r}")
        shortest = min(SPECS[n]["horizons"][-1] for n in self.policy_names())
        if self.n_exec > shortest:
            raise ValueError(f"--n-exec: expected at most {shortest}, the shortest chunk of this run's policies, "
                             f"got {self.n_exec}")
        dense = SPECS[DENSE]["horizons"]  # the policy that runs dynamic inference
        if self.dynamic_n > dense[-1]:
            raise ValueError(f"--dynamic-n: expected at most {dense[-1]}, the chunk of {DENSE}, got {self.dynamic_n}")
        if self.dynamic_m > len(dense):
            raise ValueError(f"--dynamic-m: expected at most {len(dense)}, the horizons of {DENSE}, "
                             f"got {self.dynamic_m}")

    def policy_names(self) -> list[str]:
        """The policies this run trains and evaluates."""
        if not self.study:
            return list(self.policies)
        return list(dict.fromkeys(n for s in self.study for n, _ in needs(s, self.scale_points)))


QUICK = dict(demos_per_task=3, episodes_per_task=3, width=16, depth=1, heads=2, flow_steps=2, train_steps=12,
             batch_size=16, warmup_steps=2, dynamic_r=[1.0, 1.4], film_every=12)
PRESETS = {"24000-steps": dict(train_steps=24_000)}  # docs/benchmark.md, decision 4 (no plateau: 48,000 still gains)
RENAMED = {"plateau": "24000-steps"}  # until 2026-12-22; 24,000 steps is no plateau the learning curve showed


def parse_config(argv: list[str] | None = None, description: str = "") -> Config:
    """The CLI built from Config; unknown flags are errors; --quick sets QUICK or --preset its
    settings (not both), unless a flag overrides them."""
    parser = parser_for(Config, description, more={
        "study": f"one or more of: {', '.join(STUDY_NAMES)}, or all",
        "policies": "quote each name, e.g. --policies 'H=10' 'MoH{3..30}' (bash expands braces)",
        "preset": f"one of: {', '.join(PRESETS)}",
        "scale_points": "quoted labels, from: " + ", ".join(repr(p) for p, _ in SCALE_POINTS)})
    given = vars(parser.parse_args(argv))
    if given.get("quick") and given.get("preset") in PRESETS:  # its full-size settings would undo the smoke run's
        raise ValueError(f"--preset: {given['preset']!r} sets full-size settings ({PRESETS[given['preset']]}) that "
                         "would override --quick's; use one of --quick and --preset")
    values = {**(QUICK if given.get("quick") else {}), **PRESETS.get(given.get("preset", ""), {}), **given}
    ignored = [flag(name) for name in ("policies", "film_every") if name in given]
    if values.get("study") and ignored:
        raise ValueError(f"--study: trains the policies each study needs and films nothing; "
                         f"{', '.join(ignored)} would be ignored")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:  # under torchrun the ranks are the workers
        if values.get("study"):
            raise ValueError("--study: a study runs in one process, not under torchrun")
        if "jobs" in given:
            raise ValueError("--jobs: under torchrun every rank trains and evaluates its share, so --jobs would be "
                             "ignored; set the workers with torchrun's --nproc_per_node")
    if values.get("study") and "seeds" not in given and not values.get("quick"):
        values["seeds"] = [0, 1, 2]  # studies report mean +- std over 3 seeds by default
    cfg = Config(**values)
    if not cfg.out:
        cfg.out = time.strftime("runs/%Y%m%d-%H%M%S") + ("-quick" if cfg.quick else "")
    if not cfg.ckpt_dir:
        cfg.ckpt_dir = str(Path(cfg.out) / "checkpoints")
    return cfg
