"""The paper's analyses rerun on the toy: `python train_toy.py --study NAME [NAME ...]` or `--study all`.

Reading order: after `training.py` and `rollout.py`; `train_toy.py` calls `run`. Each study takes
trained policies (the default run's checkpoints wherever configs coincide, the variants of
`registry.STUDY_POLICIES` otherwise) and returns a JSON record, which `evidence/study_tables.py`
turns into a markdown table with its paired comparisons; some draw a figure with the functions
`train_toy.py` hands in (so this module imports nothing of `evidence/`). Missing policies are
trained first, `--jobs` at a time, and the fixed-execution rollouts the studies share are
evaluated in the same workers as each policy is trained (`run`).

- `dynamic` (section "Effect of Dynamic Inference", Fig. dynamic): success against throughput for
  Algorithm 1 at several r, beside fixed prefixes of 5, 10 and 15 actions;
- `l1-error` (appendix "Per-Step Action Error Analysis", Table l1_error): mean l1 error of the
  first 5 predicted actions of the single horizons 10, 20, 30, on training and held-out demos;
- `thresholds` (appendix "Threshold Design in Dynamic Inference", "Example of Dynamic Inference"):
  the threshold and K_exec at every replanning step of one rollout of the longest task;
- `ate` (section "Comparison with Temporal Ensemble Strategy", Table temporal_ensemble): the
  single horizon H = 30 and MoH {3, ..., 30}, each with fixed 5-step execution and with CogACT's
  adaptive temporal ensemble (alpha = 0.1, the last K = 2 chunks, one action per policy call);
- `regression` (the pi_reg rows of Table 1): the single horizons 10 and 30 against MoH
  {3, ..., 30}, all trained as one-step L1 regression policies (the other settings unchanged);
- `ablations` (Table ablation_fusion): H = 30; ten identical horizons; the single horizon with
  MoH's implicit step weights (`moh.implicit_step_weights`); average fusion; no L_bal; full MoH;
- `density` (Table ablation_horizon_gap): H_max = 30 with strides 10, 5, 3, 2, 1;
- `max-horizon` (Table effect_max_horizon): ten horizon groups up to H_max = 10, 30, 50, beside H_max;
- `gate-weights` (Table weight_stats and the L_bal figure of the appendix): the mean gate weight
  per horizon over the first 3 steps of the executed chunks, per task, with and without L_bal;
- `scale` (ours, beyond the paper): the single horizons 10, 20, 30 and MoH {10, 20, 30} at widths
  16, 32, 64, 128, at a third of the recipe's steps, and at W = 128 with twice the steps (the
  first three seeds); average fusion beside the gate at W = 64 and 128 (`registry.SCALE_POINTS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import dataclasses
import time

import numpy as np
import torch

import experts
import toy_env
from experiment import training
from experiment.registry import (ABLATIONS, ATE_POLICIES, DENSE, DENSITY, MAX_HORIZON, NO_BAL, REGRESSION_POLICIES,
                                 SCALE_MOH, SINGLES, STUDY_NAMES, at_point, ate_label, dynamic_label, fixed_label,
                                 needs, regression_label, scale_policies, scale_points, seeds_of)
from experiment.data import NormalizedPolicy
from experiment.rollout import GATE_STEPS, evaluate, evaluate_tasks, run_record


@dataclass
class StudyContext:
    """What every study needs from `train_toy.py`."""

    cfg: object  # experiment.config.Config
    tasks: list[str]
    eval_seeds: list[int]
    policy: Callable[..., NormalizedPolicy]  # (policy name, seed[, objective]) -> trained policy
    train_demos: Callable[[int], dict]  # training seed -> {task: its training demonstrations}
    path: Callable[[str], object]  # a file name of the run's results -> where to write it (output_files.ResultSet)
    figures: object  # the figure functions (evidence/figures.py), handed in by train_toy.py
    _fixed: dict = dataclasses.field(default_factory=dict)

    def fixed(self, name: str, seed: int) -> dict:
        """task -> Rollouts of policy `name` (seed) with fixed execution of cfg.n_exec actions,
        evaluated once and shared by the studies (the result is deterministic)."""
        if (name, seed) not in self._fixed:
            policy = self.policy(name, seed)
            self._fixed[name, seed] = evaluate_tasks(policy, self.tasks, self.eval_seeds, n_exec=self.cfg.n_exec,
                                                     noise_seed=seed)
        return self._fixed[name, seed]

    def success_runs(self, rows: list[tuple[str, str]]) -> list[dict]:
        """run records of (label, policy name) rows with fixed execution, every seed."""
        runs = []
        for label, name in rows:
            for seed in self.cfg.seeds:
                hs = list(self.policy(name, seed).horizons)
                runs.append(run_record(label, self.cfg.objective, hs, "fixed", self.cfg.n_exec, None, seed,
                                       self.fixed(name, seed)))
        return runs


def study_dynamic(ctx: StudyContext) -> dict:
    cfg, runs = ctx.cfg, []
    for seed in cfg.seeds:
        policy = ctx.policy(DENSE, seed)
        hs = list(policy.horizons)
        for n_exec in (5, 10, 15):
            res = ctx.fixed(DENSE, seed) if n_exec == cfg.n_exec else evaluate_tasks(
                policy, ctx.tasks, ctx.eval_seeds, n_exec=n_exec, noise_seed=seed)
            runs.append(run_record(fixed_label(DENSE, n_exec), cfg.objective, hs, "fixed", n_exec, None, seed, res))
        for r in cfg.dynamic_r:
            dyn = {"r": r, "n": cfg.dynamic_n, "m": cfg.dynamic_m}
            res = evaluate_tasks(policy, ctx.tasks, ctx.eval_seeds, dynamic=dyn, noise_seed=seed)
            runs.append(run_record(dynamic_label(DENSE, r), cfg.objective, hs, "dynamic", cfg.dynamic_n, r,
                                   seed, res))
    ctx.figures.dynamic_figure(runs, ctx.path("fig_study_dynamic.png"))
    return {"runs": runs}


def _first_actions_l1(policy: NormalizedPolicy, demos, k: int = 5, seed: int = 0) -> float:
    """Mean l1 error (cm, summed over x and y) of the first k predicted actions of every chunk."""
    gen = torch.Generator().manual_seed(seed)
    errors = []
    for ep in demos:
        T = len(ep.actions)
        H = policy.horizons[-1]
        noise = torch.randn(T, H, toy_env.ACT_DIM, generator=gen)
        pred = policy(ep.observations, noise).fused[:, :k].numpy()
        idx = np.minimum(np.arange(T)[:, None] + np.arange(k)[None, :], T - 1)
        errors.append(np.abs(pred - ep.actions[idx]).sum(-1).mean() * toy_env.SIZE / 2)
    return float(np.mean(errors))


def study_l1_error(ctx: StudyContext) -> dict:
    cfg = ctx.cfg
    n = min(50, cfg.demos_per_task)
    held_out = {t: experts.collect_demos(t, n, seed=200_000) for t in ctx.tasks}
    rows = []
    for name in SINGLES:
        for split in ("train", "held-out"):
            demos = {s: {t: ctx.train_demos(s)[t][:n] for t in ctx.tasks} if split == "train" else held_out
                     for s in cfg.seeds}
            per_seed = [{t: _first_actions_l1(ctx.policy(name, s), demos[s][t], seed=s) for t in ctx.tasks}
                        for s in cfg.seeds]
            rows.append({"name": name, "split": split, "l1_cm": {t: [p[t] for p in per_seed] for t in ctx.tasks}})
    return {"rows": rows, "demos_per_task": n}


def study_thresholds(ctx: StudyContext) -> dict:
    cfg = ctx.cfg
    task, r = ctx.tasks[-1], 1.1
    policy = ctx.policy(DENSE, cfg.seeds[0])
    res = evaluate(policy, task, ctx.eval_seeds[:1], dynamic={"r": r, "n": cfg.dynamic_n, "m": cfg.dynamic_m},
                   noise_seed=cfg.seeds[0])
    steps, t = [], 0
    for i, entry in enumerate(res.trace):
        d = np.array(entry["disagreement"])
        steps.append({"replan": i, "env_step": t, "k_exec": entry["k_exec"],
                      "threshold": float(r * d[:cfg.dynamic_n].mean()), "d_max": float(d.max())})
        t += entry["k_exec"]
    ctx.figures.executed_chunks_figure(res.trace, task, ctx.path("fig_study_thresholds.png"))
    return {"task": task, "r": r, "success": bool(res.success[0]), "steps": steps, "episode": ctx.eval_seeds[0]}


def study_ate(ctx: StudyContext, alpha: float = 0.1, k: int = 2) -> dict:
    cfg, runs = ctx.cfg, []
    for seed in cfg.seeds:
        for name, label in ATE_POLICIES:
            policy = ctx.policy(name, seed)
            hs = list(policy.horizons)
            runs.append(run_record(label, cfg.objective, hs, "fixed", cfg.n_exec, None, seed, ctx.fixed(name, seed)))
            res = evaluate_tasks(policy, ctx.tasks, ctx.eval_seeds, noise_seed=seed, ate={"alpha": alpha, "k": k})
            runs.append(run_record(ate_label(label), cfg.objective, hs, "ate", 1, None, seed, res))
    order = [x for _, label in ATE_POLICIES for x in (label, ate_label(label))]
    runs.sort(key=lambda r: (order.index(r["name"]), r["seed"]))
    return {"runs": runs, "alpha": alpha, "k": k}


def study_regression(ctx: StudyContext) -> dict:
    cfg, runs = ctx.cfg, []
    for seed in cfg.seeds:
        for name in REGRESSION_POLICIES:
            policy = ctx.policy(name, seed, "regression")
            res = evaluate_tasks(policy, ctx.tasks, ctx.eval_seeds, n_exec=cfg.n_exec, noise_seed=seed)
            runs.append(run_record(regression_label(name), "regression", list(policy.horizons), "fixed", cfg.n_exec,
                                   None, seed, res))
    return {"runs": runs}


def study_ablations(ctx: StudyContext) -> dict:
    return {"runs": ctx.success_runs(ABLATIONS)}


def study_density(ctx: StudyContext) -> dict:
    return {"runs": ctx.success_runs(DENSITY)}


def study_max_horizon(ctx: StudyContext) -> dict:
    return {"runs": ctx.success_runs(MAX_HORIZON)}


def study_gate_weights(ctx: StudyContext, steps: int = GATE_STEPS) -> dict:
    """Mean gate weight (%) per horizon over the first `steps` chunk steps of every prediction
    made in the fixed-execution rollouts (the executed ones), per task, with and without L_bal."""
    rows = []
    for label, name in (("with L_bal", DENSE), ("without L_bal", NO_BAL)):
        for task in ctx.tasks:
            per_seed = [100 * ctx.fixed(name, s)[task].alpha_mean[:, :steps].mean(axis=1) for s in ctx.cfg.seeds]
            rows.append({"variant": label, "task": task, "weights_pct": np.mean(per_seed, axis=0).tolist(),
                         "std_pct": np.std(per_seed, axis=0).tolist()})
    hs = list(ctx.policy(DENSE, ctx.cfg.seeds[0]).horizons)
    task = ctx.tasks[-1]
    ctx.figures.gate_figure({f"{task}, {label}": ctx.fixed(name, ctx.cfg.seeds[0])[task].alpha_mean
                             for label, name in (("with L_bal", DENSE), ("without L_bal", NO_BAL))},
                            hs, ctx.path("fig_study_gate_weights.png"),
                            f"{DENSE}, training seed {ctx.cfg.seeds[0]}, {len(ctx.eval_seeds)} episodes")
    return {"rows": rows, "horizons": hs, "steps": steps}


def study_scale(ctx: StudyContext) -> dict:
    """Single horizons 10, 20, 30 and MoH {10, 20, 30} at each scale point (Fig. 1 of the paper,
    once per width and training length), average fusion beside the gate at W = 64 and 128, and
    each seed's mean gate weight per horizon (first GATE_STEPS steps of the executed chunks, all
    tasks) at every point; `evidence/study_tables.py` adds their mean and interval."""
    cfg, runs, gate = ctx.cfg, [], []
    for point, overrides in scale_points(cfg.scale_points):
        names = scale_policies(point, overrides)
        seeds = seeds_of(names[SCALE_MOH], cfg.seeds)
        for base, name in names.items():
            for seed in seeds:
                hs = list(ctx.policy(name, seed).horizons)
                runs.append({**run_record(at_point(base, point), cfg.objective, hs, "fixed", cfg.n_exec, None, seed,
                                          ctx.fixed(name, seed)), "point": point})
        per_seed = [(100 * np.mean([ctx.fixed(names[SCALE_MOH], s)[t].alpha_mean[:, :GATE_STEPS].mean(axis=1)
                                    for t in ctx.tasks], axis=0)).tolist() for s in seeds]
        gate.append({"point": point, "seeds": sorted(seeds), "per_seed_pct": [per_seed[seeds.index(s)]
                                                                               for s in sorted(seeds)]})
    ctx.figures.scale_figure(runs, ctx.tasks, ctx.path("fig_study_scale.png"))
    return {"runs": runs, "gate": gate, "points": [p for p, _ in scale_points(cfg.scale_points)]}


STUDIES = {"dynamic": study_dynamic, "l1-error": study_l1_error, "thresholds": study_thresholds,
           "ate": study_ate, "regression": study_regression, "ablations": study_ablations,
           "density": study_density, "max-horizon": study_max_horizon, "gate-weights": study_gate_weights,
           "scale": study_scale}
assert tuple(STUDIES) == STUDY_NAMES, "the registry's study names are the studies run here"

SHARE_FIXED = ("dynamic", "ate", "ablations", "density", "max-horizon", "gate-weights", "scale")  # use ctx.fixed


def _fixed_rollouts(trainer: training.Trainer, name: str, seed: int, tasks: tuple, eval_seeds: tuple) -> dict:
    """What StudyContext.fixed evaluates, in a worker: a trained policy on every task, fixed execution."""
    policy = trainer.normalized(name, seed)
    return evaluate_tasks(policy, list(tasks), list(eval_seeds), n_exec=trainer.cfg.n_exec, noise_seed=seed)


def run(cfg, tasks: list[str], eval_seeds: list[int], trainer: training.Trainer, path: Callable[[str], object],
        figures: object) -> dict[str, dict]:
    """`--study`: each study of cfg.study on the policies `trainer` loads or trains, drawing its
    figures with `figures` to `path(name)`; returns study name -> record. Every needed policy that
    has no checkpoint yet is trained first, `--jobs` at a time (`training.Trainer.pipeline`)."""
    cache: dict = {}
    jobs = list(dict.fromkeys((name, seed, objective) for study in cfg.study
                              for name, objective in needs(study, cfg.scale_points)
                              for seed in seeds_of(name, cfg.seeds)))
    # the fixed-execution rollouts the studies share, evaluated in the workers as soon as each policy is trained
    after = {(name, seed): [(_fixed_rollouts, (name, seed, tuple(tasks), tuple(eval_seeds)))]
             for name, seed, objective in jobs if objective is None and any(
                 name in dict(needs(s, cfg.scale_points)) for s in cfg.study if s in SHARE_FIXED)}
    _, done, _ = trainer.pipeline(jobs, after)
    fixed = {(name, seed): rollouts for (name, seed, _, _), rollouts in done.items()}

    def policy(name: str, seed: int, objective: str | None = None) -> NormalizedPolicy:
        if (name, seed, objective) not in cache:
            cache[name, seed, objective] = trainer.normalized(name, seed, objective)
        return cache[name, seed, objective]

    ctx = StudyContext(cfg, tasks, eval_seeds, policy, lambda seed: trainer.data(seed).demos, path, figures, fixed)
    records = {}
    for name in cfg.study:
        t0 = time.perf_counter()
        records[name] = STUDIES[name](ctx)
        trainer.log("study", name=name, study_s=time.perf_counter() - t0)
    return records
