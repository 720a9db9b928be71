"""Train single-horizon baselines and MoH on the toy tasks, evaluate them, print the paper's tables.

Reading order: the script that puts everything together, read after the method files,
`toy_env.py` and `experts.py`. It reproduces, on a problem two CPU cores solve in minutes, the paper's Table 1
shape (arXiv 2511.19433, section "Comparisons with Related Work"), its single-horizon trade-off
(Fig. 1, Table horizon_study) and its dynamic-inference figure (section "Effect of Dynamic
Inference"):

    config -> demonstrations -> dataset of chunks -> training -> evaluation -> report

    python train_toy.py            # the default run (flow matching), about 5 minutes
    python train_toy.py --quick    # a smoke run through every code path, seconds
    torchrun --standalone --nproc_per_node=2 train_toy.py   # data parallel (see distributed.py)
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

import claims
import distributed
import report
import experts
import provenance
import studies
from checkpoints import CheckpointError
from cli import check_at_least, flag, parser_for
from data import REPRESENTATIONS
from moh import horizons_from_stride
from rollout import evaluate, record_episode, run_record
import training
from training import Log, Trainer, checkpoint_path

# ---------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------


# The policies of the default run: (name, horizons), the paper's Fig. 1 and Table 1 settings.
POLICIES = [("H=10", (10,)), ("H=20", (20,)), ("H=30", (30,)),
            ("MoH{10,20,30}", (10, 20, 30)), (studies.DENSE, horizons_from_stride(30, 3))]
SINGLES = [n for n, hs in POLICIES if len(hs) == 1]
MATCHED_EXEC = 10  # MoH{3..30} is also run with fixed execution of 10, about what Algorithm 1 executes at its largest r

# Every policy a run can train by name: the default run's and the studies' variants.
SPECS = {**{n: {"horizons": hs} for n, hs in POLICIES}, "H=5": {"horizons": (5,)}, "H=40": {"horizons": (40,)},
         **studies.STUDY_POLICIES}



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
    demos_per_task: int = 200
    """Successful expert demonstrations per task (episode seeds 0, 1, ...)."""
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
    """Processes that train, then evaluate, policies at a time (spawned workers)."""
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
    """Run these analyses of the paper instead of the default tables ("all" for every one; see studies.py)."""

    def __post_init__(self):
        check_at_least(self, {"episodes_per_task": 2})  # a paired difference needs two episodes
        check_at_least(self, {name: 1 for name in ("demos_per_task", "width", "depth", "heads",
                                                    "context_tokens", "train_steps", "batch_size", "n_exec",
                                                    "dynamic_n", "dynamic_m", "threads", "jobs", "film_every")})
        check_at_least(self, {"eval_seed": 0, "warmup_steps": 0, "weight_decay": 0})
        check_at_least(self, {"lr": 0, "min_lr": 0, "grad_clip": 0}, strictly=True)
        if self.min_lr > self.lr:
            raise ValueError(f"--min-lr: expected at most --lr={self.lr}, got {self.min_lr}")
        if self.balance_stats not in ("global", "local"):
            raise ValueError(f"--balance-stats: expected 'global' or 'local', got {self.balance_stats!r}")
        if self.objective not in ("flow", "regression"):
            raise ValueError(f"--objective: expected 'flow' or 'regression', got {self.objective!r}")
        if not self.seeds or any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"--seeds: expected distinct integers >= 0, got {self.seeds}")
        lo, hi = self.eval_seed, self.eval_seed + self.episodes_per_task
        for seed in self.seeds:  # evaluating on a policy's own demonstrations would measure memory, not skill
            d_lo = training.demo_seed(seed)
            d_hi = d_lo + experts.attempts_for(self.demos_per_task)
            if lo < d_hi and d_lo < hi:
                raise ValueError(f"--eval-seed: episodes {lo}..{hi - 1} overlap the demonstrations of training seed "
                                 f"{seed} (episode seeds {d_lo}..{d_hi - 1}); expected a range outside them")
        if not self.dynamic_r or any(not (r > 0 and math.isfinite(r)) for r in self.dynamic_r):
            raise ValueError(f"--dynamic-r: expected finite numbers > 0, got {self.dynamic_r}")
        if "all" in self.study:
            self.study = list(studies.STUDIES)
        unknown = [s for s in self.study if s not in studies.STUDIES]
        if unknown:
            raise ValueError(f"--study: expected names from {list(studies.STUDIES)} or 'all', got {unknown}")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"--representation: expected one of {REPRESENTATIONS}, got {self.representation!r}")
        unknown = [n for n in self.policies if n not in SPECS]
        if unknown or not self.policies or len(set(self.policies)) != len(self.policies):
            raise ValueError(f"--policies: expected distinct names from {list(SPECS)}, got {self.policies}")
        if self.width % self.heads or self.width % 2:
            raise ValueError(f"--width: expected an even multiple of --heads={self.heads}, got {self.width}")
        shortest = min(SPECS[n]["horizons"][-1] for n in self.policy_names())
        if self.n_exec > shortest:
            raise ValueError(f"--n-exec: expected at most {shortest}, the shortest chunk of this run's policies, "
                             f"got {self.n_exec}")
        dense = SPECS[studies.DENSE]["horizons"]  # the policy that runs dynamic inference
        if self.dynamic_n > dense[-1]:
            raise ValueError(f"--dynamic-n: expected at most {dense[-1]}, the chunk of {studies.DENSE}, got {self.dynamic_n}")
        if self.dynamic_m > len(dense):
            raise ValueError(f"--dynamic-m: expected at most {len(dense)}, the horizons of {studies.DENSE}, "
                             f"got {self.dynamic_m}")

    def policy_names(self) -> list[str]:
        """The policies this run trains and evaluates."""
        if not self.study:
            return list(self.policies)
        return list(dict.fromkeys(n for s in self.study for n, _ in studies.NEEDS[s]))


QUICK = dict(demos_per_task=3, episodes_per_task=3, width=16, depth=1, heads=2, train_steps=12,
             batch_size=16, warmup_steps=2, dynamic_r=[1.0, 1.4], film_every=12)


def parse_config(argv: list[str] | None = None) -> Config:
    """The CLI built from Config; unknown flags are errors; --quick sets QUICK unless overridden."""
    given = vars(parser_for(Config, __doc__.split("\n")[0]).parse_args(argv))
    values = {**(QUICK if given.get("quick") else {}), **given}
    ignored = [flag(name) for name in ("policies", "film_every") if name in given]
    if values.get("study") and ignored:
        raise ValueError(f"--study: trains the policies each study needs and films nothing; "
                         f"{', '.join(ignored)} would be ignored")
    if values.get("study") and "seeds" not in given and not values.get("quick"):
        values["seeds"] = [0, 1, 2]  # studies report mean +- std over 3 seeds by default
    cfg = Config(**values)
    if not cfg.out:
        cfg.out = time.strftime("runs/%Y%m%d-%H%M%S") + ("-quick" if cfg.quick else "")
    if not cfg.ckpt_dir:
        cfg.ckpt_dir = str(Path(cfg.out) / "checkpoints")
    return cfg


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------


def evaluate_task(trainer: Trainer, name: str, seed: int, r: float | None, n_exec: int, task: str) -> tuple:
    """One (trained) policy on one task, fixed execution of n_exec actions (r None) or Algorithm 1
    with ratio r: (Rollouts, seconds). Tasks are independent (each draws its own noise from
    `seed`), so a setting's tasks can run in different workers."""
    t0, cfg = time.perf_counter(), trainer.cfg
    policy = trainer.normalized(name, seed)
    dyn = None if r is None else {"r": r, "n": cfg.dynamic_n, "m": cfg.dynamic_m}
    eval_seeds = list(range(cfg.eval_seed, cfg.eval_seed + cfg.episodes_per_task))
    rollouts = evaluate(policy, task, eval_seeds, n_exec=n_exec, dynamic=dyn, noise_seed=seed,
                        make_env=trainer.suite.make)
    return rollouts, time.perf_counter() - t0


def main(argv: list[str] | None = None, suite=experts.TOY) -> dict:
    """The default run (or --study) on `suite`: the toy's tasks, or a maze of benchmarks/pointmaze.py."""
    locks = []
    try:
        cfg = parse_config(argv)
        if cfg.study and not suite.supports_studies:
            raise ValueError(f"study: the studies run on the toy's tasks only, not on {suite.name}")
        world = distributed.init_from_env()  # this process's place under torchrun (a world of one otherwise)
        world.shard(cfg.batch_size)  # the global batch must split evenly over the ranks
        if world.main:  # the run owns its folders while it runs; then the temporaries a killed write left go
            report.prepare_output(cfg.out, cfg.ckpt_dir, locks=locks)
    except ValueError as e:
        for lock in locks:
            lock.release()
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    # what determines the numbers, read now, while the code that runs is the code on disk
    record = provenance.record(suite, world.size)
    try:
        return _run(cfg, world, suite, record)
    finally:
        for lock in locks:
            lock.release()


def _run(cfg: Config, world: distributed.World, suite, record: dict) -> dict:
    torch.set_num_threads(cfg.threads)
    t_start, log, phases = time.perf_counter(), Log(world.main), report.Phases()
    if world.main:
        print("config " + json.dumps(dataclasses.asdict(cfg)), flush=True)
    log("dist", world_size=world.size, rank=world.rank, balance_stats=cfg.balance_stats,
        threads_per_process=torch.get_num_threads(), jobs=cfg.jobs)
    tasks = list(suite.tasks)

    # -- demonstrations and the dataset: each training seed its own (training.demo_seed) --
    # Chunks as long as the longest policy needs (a policy trains on their first H steps); the
    # statistics come from the default run's 30-step chunks, whatever policies are trained.
    H_data = max(SPECS[n]["horizons"][-1] for n in [*cfg.policy_names(), *SINGLES])
    trainer = Trainer(cfg, SPECS, world, log, suite, chunk_len=H_data, stats_len=max(hs[-1] for _, hs in POLICIES),
                      fingerprint=record["provenance"]["fingerprint"])
    with phases("demonstrations"):
        first = trainer.data(cfg.seeds[0])  # the other seeds' are built where they are trained
    log("data", seed=cfg.seeds[0], samples=len(first.obs), chunk=H_data, fill="last-action",
        elapsed_s=phases.seconds["demonstrations"])
    if cfg.study:
        if world.size > 1:
            raise SystemExit("error: --study runs in one process, not under torchrun")
        return studies.run(cfg, tasks, list(range(cfg.eval_seed, cfg.eval_seed + cfg.episodes_per_task)),
                           trainer, t_start, record)
    with phases("expert"):
        outcomes = {t: suite.expert_outcomes(t, cfg.episodes_per_task, cfg.eval_seed) for t in tasks}
    expert, expert_out = {t: o[0] for t, o in outcomes.items()}, {t: o[1] for t, o in outcomes.items()}
    log("expert", **{f"success/{t}": v for t, v in expert.items()}, **{f"out_of_steps/{t}": v for t, v in expert_out.items()})

    # -- training, and each policy's evaluation (every task, fixed execution, and Algorithm 1 for
    # the dense MoH) as soon as it is trained: `--jobs` workers, or every rank under torchrun --
    names = [(name, seed) for seed in cfg.seeds for name in cfg.policies]
    n_cached = sum(checkpoint_path(name, cfg, seed).exists() for name, seed in names)
    # fixed execution of --n-exec first, then (for the dense MoH) dynamic inference at each r and
    # fixed execution of about dynamic inference's throughput (C4b)
    order = [(name, seed, None, cfg.n_exec) for name, seed in names]
    order += [(studies.DENSE, seed, r, cfg.dynamic_n) for seed in cfg.seeds for r in cfg.dynamic_r
              if studies.DENSE in cfg.policies]
    order += [(studies.DENSE, seed, None, MATCHED_EXEC) for seed in cfg.seeds
              if studies.DENSE in cfg.policies and MATCHED_EXEC != cfg.n_exec]
    after = {key: [] for key in names}
    for name, seed, r, n_exec in order if world.main else []:
        after[name, seed] += [(evaluate_task, (name, seed, r, n_exec, t)) for t in tasks]
    t0 = time.perf_counter()
    trained, done, t_trained = trainer.pipeline([(name, seed, None) for name, seed in names], after)
    # "training": until the last policy was trained; "evaluation": what evaluation took beyond it.
    phases.seconds.update(training=t_trained, evaluation=time.perf_counter() - t0 - t_trained)
    phases.seconds.update({f"train {name} seed {seed}": el for (name, seed), el in trained.items()})
    if not world.main:
        distributed.close(world)
        return {}
    runs, alphas = [], {}
    for name, seed, r, n_exec in order:
        results = {t: done[name, seed, r, n_exec, t][0] for t in tasks}  # each follow-up gave (Rollouts, seconds)
        el = sum(done[name, seed, r, n_exec, t][1] for t in tasks)
        label = name if (r, n_exec) == (None, cfg.n_exec) else f"{name} fixed {n_exec}" if r is None \
            else f"{name} dynamic r={r}"
        record = run_record(label, cfg.objective, SPECS[name]["horizons"], "fixed" if r is None else "dynamic",
                            n_exec, r, seed, results)
        runs.append(record)
        phases.seconds[f"evaluate {record['name']} seed {seed}"] = el
        if label == name and len(SPECS[name]["horizons"]) > 1 and seed == cfg.seeds[0]:
            alphas[name] = {t: res.alpha_mean.round(5).tolist() for t, res in results.items()}
        log("eval", run=record["name"], seed=seed, avg_success=record["avg_success"],
            throughput=record["throughput"], eval_s=el)

    film_of = next(n for n in [studies.DENSE, *cfg.policies] if n in cfg.policies)  # the rollout GIF's policy
    with phases("film"):
        film_policy = trainer.normalized(film_of, cfg.seeds[0])
        films = {t: record_episode(film_policy, t, cfg.eval_seed, cfg.n_exec, cfg.seeds[0], cfg.film_every, suite.make)
                 for t in tasks}

    # -- report: one set of files, replaced together --
    actions = cfg.representation if suite.origin is not None else "the env's actions as they are"
    result = {"config": dataclasses.asdict(cfg), **record, "actions": actions,
              "tasks": tasks, "expert_success": expert, "expert_out_of_steps": expert_out, "runs": runs,
              "comparisons": claims.default_comparisons(runs, tasks, cfg.n_exec), "gate_weights": alphas,
              "checkpoints_reused": n_cached, "policies_trained": len(names) - n_cached}
    with report.ResultSet(cfg.out) as files:
        with phases("film"):
            report.rollout_gif(films, f"{film_of}, seed {cfg.seeds[0]}, episode {cfg.eval_seed}",
                               files.path("rollouts.gif"))
        md = report.write_default_run(result, files, phases, t_start, suite)
    print("\n" + md, flush=True)
    log("done", out=cfg.out, wall_s=time.perf_counter() - t_start)
    distributed.close(world)
    return result


if __name__ == "__main__":
    try:
        main()
    except (CheckpointError, FloatingPointError, experts.DemonstrationError, provenance.CodeChangedError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        print("interrupted: the output folder holds the previous complete set of results (or the new one); "
              "rerun with the same --out to reuse checkpoints", file=sys.stderr)
        raise SystemExit(130) from None
