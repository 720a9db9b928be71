"""Train single-horizon baselines and MoH on the toy tasks, evaluate them, print the paper's tables.

Reading order: the script that puts everything together, read after the method files and
`toy_env.py`. It reproduces, on a problem two CPU cores solve in minutes, the paper's Table 1
shape (arXiv 2511.19433, section "Comparisons with Related Work"), its single-horizon trade-off
(Fig. 1, Table horizon_study) and its dynamic-inference figure (section "Effect of Dynamic
Inference"):

    config -> demonstrations -> dataset of chunks -> training -> evaluation -> report

    python train_toy.py            # the default run (flow matching), about 10 minutes
    python train_toy.py --quick    # a smoke run through every code path, seconds
    torchrun --standalone --nproc_per_node=2 train_toy.py   # data parallel (see distributed.py)
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

import distributed
import report
import studies
import toy_env
from checkpoints import CheckpointError
from data import build_dataset, data_stats
from moh import horizons_from_stride
from rollout import NormalizedPolicy, evaluate, run_record
from training import Log, Trainer

# ---------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------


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
    """Actions executed per chunk with fixed execution (the paper's 5)."""
    dynamic_r: list[float] = field(default_factory=lambda: [1.0, 1.1, 1.2, 1.4])
    """Scaling ratios r of dynamic inference (Algorithm 1)."""
    dynamic_n: int = 5
    """Algorithm 1's minimum executed steps n."""
    dynamic_m: int = 5
    """Algorithm 1's minimum active horizons m."""
    threads: int = 2
    """torch threads (the machine has 2 cores)."""
    jobs: int = 2
    """--study: policies without a checkpoint are trained this many at a time, in worker
    processes of threads // jobs torch threads each."""
    study: list[str] = field(default_factory=list)
    """Run these analyses of the paper instead of the default tables ("all" for every one; see studies.py)."""

    def __post_init__(self):
        positive = ["demos_per_task", "episodes_per_task", "width", "depth", "heads", "context_tokens",
                    "train_steps", "batch_size", "n_exec", "dynamic_n", "dynamic_m", "threads", "jobs"]
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(self, name)}")
        for name in ("lr", "min_lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--{name.replace('_', '-')}: expected a number > 0, got {getattr(self, name)}")
        if self.balance_stats not in ("global", "local"):
            raise ValueError(f"--balance-stats: expected 'global' or 'local', got {self.balance_stats!r}")
        if self.objective not in ("flow", "regression"):
            raise ValueError(f"--objective: expected 'flow' or 'regression', got {self.objective!r}")
        if not self.seeds or any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"--seeds: expected distinct integers >= 0, got {self.seeds}")
        if not self.dynamic_r or any(not r > 0 for r in self.dynamic_r):
            raise ValueError(f"--dynamic-r: expected numbers > 0, got {self.dynamic_r}")
        if "all" in self.study:
            self.study = list(studies.STUDIES)
        unknown = [s for s in self.study if s not in studies.STUDIES]
        if unknown:
            raise ValueError(f"--study: expected names from {list(studies.STUDIES)} or 'all', got {unknown}")
        if self.width % self.heads or self.width % 2:
            raise ValueError(f"--width: expected an even multiple of --heads={self.heads}, got {self.width}")


QUICK = dict(demos_per_task=3, episodes_per_task=3, width=16, depth=1, heads=2, train_steps=12,
             batch_size=16, warmup_steps=2, dynamic_r=[1.0, 1.4])

# The policies of the default run: (name, horizons), the paper's Fig. 1 and Table 1 settings.
POLICIES = [("H=10", (10,)), ("H=20", (20,)), ("H=30", (30,)),
            ("MoH{10,20,30}", (10, 20, 30)), ("MoH{3..30}", horizons_from_stride(30, 3))]


# Every policy a run can train by name: the default run's and the studies' variants.
SPECS = {**{n: {"horizons": hs} for n, hs in POLICIES}, **studies.STUDY_POLICIES}


def _field_docs(cls) -> dict[str, str]:
    """The docstring under each dataclass field, for --help."""
    docs, body = {}, ast.parse(inspect.getsource(cls)).body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = nxt.value.value
    return docs


def parse_config(argv: list[str] | None = None) -> Config:
    """Build the CLI from Config; unknown flags are errors; --quick sets QUICK unless overridden."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0], argument_default=argparse.SUPPRESS,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    docs = _field_docs(Config)
    for f in dataclasses.fields(Config):
        flag, default = "--" + f.name.replace("_", "-"), Config.__dataclass_fields__[f.name]
        value = default.default_factory() if default.default_factory is not dataclasses.MISSING else default.default
        help_text = f"{docs.get(f.name, '')} (default: {value})"
        if f.type == "bool":
            parser.add_argument(flag, action="store_true", help=help_text)
        elif f.type.startswith("list"):
            item = {"list[int]": int, "list[float]": float, "list[str]": str}[f.type]
            parser.add_argument(flag, nargs="+", type=item, help=help_text)
        else:
            parser.add_argument(flag, type={"int": int, "float": float, "str": str}[f.type], help=help_text)
    given = vars(parser.parse_args(argv))
    values = {**(QUICK if given.get("quick") else {}), **given}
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


def main(argv: list[str] | None = None) -> dict:
    try:
        cfg = parse_config(argv)
        world = distributed.init_from_env()  # this process's place under torchrun (a world of one otherwise)
        world.shard(cfg.batch_size)  # the global batch must split evenly over the ranks
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    torch.set_num_threads(max(1, cfg.threads // world.size))  # the cores are shared by the ranks
    t_start, log = time.perf_counter(), Log(world.main)
    if world.main:
        print("config " + json.dumps(dataclasses.asdict(cfg)), flush=True)
    log("dist", world_size=world.size, rank=world.rank, balance_stats=cfg.balance_stats,
        threads_per_rank=torch.get_num_threads())
    tasks = list(toy_env.TASKS)
    eval_seeds = list(range(cfg.eval_seed, cfg.eval_seed + cfg.episodes_per_task))

    # -- demonstrations and the dataset --
    t0 = time.perf_counter()
    demos, by_task = [], {}
    for i, task in enumerate(tasks):
        by_task[task] = toy_env.collect_demos(task, cfg.demos_per_task, seed=0)
        demos += by_task[task]
        el = time.perf_counter() - t0
        log("demos", task=task, episodes=cfg.demos_per_task, elapsed_s=el, eta_s=el / (i + 1) * (len(tasks) - i - 1))
    # Chunks as long as the longest policy needs (a policy trains on their first H steps); the
    # statistics come from the default run's 30-step chunks, whatever policies are trained.
    H_default = max(h[-1] for _, h in POLICIES)
    H_data = max([H_default] + [SPECS[n]["horizons"][-1] for s in cfg.study for n, _ in studies.NEEDS[s]])
    obs, chunks = build_dataset(demos, H_data)
    stats = data_stats(obs, chunks[:, :H_default])
    obs_n = (obs - stats["obs_mean"]) / stats["obs_std"]
    chunks_n = (chunks - stats["act_mean"]) / stats["act_std"]
    log("data", samples=len(obs), chunk=H_data, fill="last-action")
    trainer = Trainer(cfg, obs_n, chunks_n, stats, SPECS, world, log)
    if cfg.study:
        if world.size > 1:
            raise SystemExit("error: --study runs in one process, not under torchrun")
        return studies.run(cfg, tasks, eval_seeds, by_task, trainer, t_start)
    if world.main:
        expert = {t: toy_env.expert_success_rate(t, cfg.episodes_per_task, cfg.eval_seed) for t in tasks}
        log("expert", **{f"success/{t}": v for t, v in expert.items()})

    # -- training and evaluation of every policy --
    runs, alphas, n_cached = [], {}, 0
    jobs = [(seed, name, hs) for seed in cfg.seeds for name, hs in POLICIES]
    t_jobs = time.perf_counter()
    for j, (seed, name, hs) in enumerate(jobs):
        policy, cached = trainer.get(name, seed)
        n_cached += cached
        if not world.main:  # rank 0 alone evaluates; the others wait for it, then train the next
            world.barrier()
            continue
        wrapped = NormalizedPolicy(policy, stats)
        settings = [("fixed", cfg.n_exec, None)]
        if name == "MoH{3..30}":
            settings += [("dynamic", cfg.dynamic_n, r) for r in cfg.dynamic_r]
        for execution, n_exec, r in settings:
            dyn = None if r is None else {"r": r, "n": cfg.dynamic_n, "m": cfg.dynamic_m}
            results = {t: evaluate(wrapped, t, eval_seeds, n_exec=n_exec, dynamic=dyn, noise_seed=seed)
                       for t in tasks}
            label = name if execution == "fixed" else f"{name} dynamic r={r}"
            runs.append(run_record(label, cfg.objective, hs, execution, n_exec, r, seed, results))
            if execution == "fixed" and len(hs) > 1 and seed == cfg.seeds[0]:
                alphas[name] = {t: res.alpha_mean.round(5).tolist() for t, res in results.items()}
            el = time.perf_counter() - t_jobs
            log("eval", run=label, seed=seed, cached=cached, avg_success=runs[-1]["avg_success"],
                throughput=runs[-1]["throughput"], elapsed_s=el, eta_s=el / (j + 1) * (len(jobs) - j - 1))
        world.barrier()
    if not world.main:
        distributed.close(world)
        return {}

    # -- report --
    out = Path(cfg.out)
    result = {"config": dataclasses.asdict(cfg), "tasks": tasks, "expert_success": expert,
              "wall_seconds": time.perf_counter() - t_start, "runs": runs,
              "gate_weights": alphas, "checkpoints_reused": n_cached}
    fixed = [r for r in runs if r["execution"] == "fixed"]
    dynamic = [r for r in runs if r["execution"] == "dynamic" or r["name"] == "MoH{3..30}"]
    md = (f"### Success rates ({cfg.objective}, fixed execution of {cfg.n_exec} actions, "
          f"{cfg.episodes_per_task} episodes per task, seeds {cfg.seeds})\n\n"
          f"{report.success_table(fixed, tasks)}\n\n"
          f"### Dynamic inference (MoH{{3..30}}, Algorithm 1 with n={cfg.dynamic_n}, m={cfg.dynamic_m})\n\n"
          f"{report.success_table(dynamic, tasks)}\n\n"
          f"### Scripted experts (the same episode seeds)\n\n{report.expert_table(expert, cfg.episodes_per_task)}\n\n"
          f"wall time: {result['wall_seconds']:.0f} s ({len(jobs) - n_cached} policies trained, "
          f"{n_cached} loaded from checkpoints)\n")
    print("\n" + md, flush=True)
    report.write_text(out / "results.md", md)
    report.horizon_figure(fixed, tasks, out / "fig_horizons.png")
    report.dynamic_figure(dynamic, out / "fig_dynamic.png")
    if "MoH{3..30}" in alphas:
        report.gate_figure(alphas["MoH{3..30}"], list(POLICIES[-1][1]), out / "fig_gate_weights.png")
    report.tasks_figure(out / "fig_tasks.png")
    result["wall_seconds"] = time.perf_counter() - t_start
    report.write_json(out / "results.json", result)
    log("done", out=str(out), wall_s=result["wall_seconds"])
    distributed.close(world)
    return result


if __name__ == "__main__":
    try:
        main()
    except (CheckpointError, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        print("interrupted: no file was left half-written; rerun with the same --out to reuse checkpoints",
              file=sys.stderr)
        raise SystemExit(130) from None
