"""The paper's analyses rerun on the toy: `python train_toy.py --study NAME [NAME ...]` or `--study all`.

Reading order: after `train_toy.py`, which builds the models these studies reuse, and before
`scale.py` (our own study). Each study takes trained policies (the default run's checkpoints
wherever configs coincide, the variants of STUDY_POLICIES otherwise) and returns a JSON record,
which a render function turns into a markdown table; some draw a figure. Missing policies are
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
  per horizon over the first 3 steps of the executed chunks, per task, with and without L_bal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import dataclasses
import time

import numpy as np
import torch

from evidence import claims
import experts
from evidence import figures
from evidence import paired
from evidence import tables
from experiment import scale
import toy_env
from experiment import training
from moh import horizons_from_stride
from experiment.rollout import GATE_STEPS, NormalizedPolicy, evaluate, run_record

DENSE = "MoH{3..30}"
SINGLES = ("H=10", "H=20", "H=30")
NO_BAL = "MoH{3..30} without L_bal"

# The policies that only the studies train, as PolicyConfig settings (the default run's
# policies are train_toy.POLICIES). Every other setting is the default run's.
STUDY_POLICIES: dict[str, dict] = {
    "MoH 10x{30}": {"horizons": (30,) * 10},  # ablations: ten identical horizons
    "H=30 reweighted": {"horizons": (30,), "reweight_as": horizons_from_stride(30, 3)},  # ablations
    "MoH{3..30} mean fusion": {"horizons": horizons_from_stride(30, 3), "fusion": "mean"},  # ablations
    NO_BAL: {"horizons": horizons_from_stride(30, 3), "lambda_bal": 0.0},  # ablations, gate-weights
    "MoH{5..30}": {"horizons": horizons_from_stride(30, 5)},  # density
    "MoH{2..30}": {"horizons": horizons_from_stride(30, 2)},  # density
    "MoH{1..30}": {"horizons": horizons_from_stride(30, 1)},  # density
    "MoH{1..10}": {"horizons": horizons_from_stride(10, 1)},  # max-horizon
    "H=50": {"horizons": (50,)},  # max-horizon
    "MoH{5..50}": {"horizons": horizons_from_stride(50, 5)},  # max-horizon
    **scale.SCALE_POLICIES,  # the scale study (scale.py)
}


@dataclass
class StudyContext:
    """What every study needs from `train_toy.py`."""

    cfg: object  # train_toy.Config
    tasks: list[str]
    eval_seeds: list[int]
    policy: Callable[..., NormalizedPolicy]  # (policy name, seed[, objective]) -> trained policy
    train_demos: Callable[[int], dict]  # training seed -> {task: its training demonstrations}
    path: Callable[[str], object]  # a file name of the run's results -> where to write it (tables.ResultSet)
    _fixed: dict = dataclasses.field(default_factory=dict)

    def fixed(self, name: str, seed: int) -> dict:
        """task -> Rollouts of policy `name` (seed) with fixed execution of cfg.n_exec actions,
        evaluated once and shared by the studies (the result is deterministic)."""
        if (name, seed) not in self._fixed:
            policy = self.policy(name, seed)
            self._fixed[name, seed] = {t: evaluate(policy, t, self.eval_seeds, n_exec=self.cfg.n_exec,
                                                   noise_seed=seed) for t in self.tasks}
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
            res = ctx.fixed(DENSE, seed) if n_exec == cfg.n_exec else {
                t: evaluate(policy, t, ctx.eval_seeds, n_exec=n_exec, noise_seed=seed) for t in ctx.tasks}
            runs.append(run_record(f"{DENSE} fixed {n_exec}", cfg.objective, hs, "fixed", n_exec, None, seed, res))
        for r in cfg.dynamic_r:
            dyn = {"r": r, "n": cfg.dynamic_n, "m": cfg.dynamic_m}
            res = {t: evaluate(policy, t, ctx.eval_seeds, dynamic=dyn, noise_seed=seed) for t in ctx.tasks}
            runs.append(run_record(f"{DENSE} dynamic r={r}", cfg.objective, hs, "dynamic", cfg.dynamic_n, r,
                                   seed, res))
    figures.dynamic_figure(runs, ctx.path("fig_study_dynamic.png"))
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


def render_l1_error(rec: dict, cfg: dict, tasks: list[str]) -> str:
    head = "| policy | demos | " + " | ".join(tasks) + " | average |\n" + "| --- " * (len(tasks) + 3) + "|\n"
    lines = []
    for row in rec["rows"]:
        vals = [row["l1_cm"][t] for t in tasks]
        avg = np.mean(vals, axis=0)
        cells = [f"{np.mean(v):.2f} ± {np.std(v):.2f}" for v in vals] + [f"{np.mean(avg):.2f} ± {np.std(avg):.2f}"]
        lines.append(f"| {row['name']} | {row['split']} | " + " | ".join(cells) + " |")
    return (f"### Study `l1-error`: mean l1 error (cm) of the first 5 predicted actions, {rec['demos_per_task']} demos "
            f"per task, mean ± std over seeds {cfg['seeds']}\n\n{head}" + "\n".join(lines) + "\n")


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
    figures.executed_chunks_figure(res.trace, task, ctx.path("fig_study_thresholds.png"))
    return {"task": task, "r": r, "success": bool(res.success[0]), "steps": steps, "episode": ctx.eval_seeds[0]}


def render_thresholds(rec: dict, cfg: dict, tasks: list[str]) -> str:
    lines = [f"| {s['replan']} | {s['env_step']} | {s['k_exec']} | {s['threshold']:.4f} |" for s in rec["steps"]]
    return (f"### Study `thresholds`: one `{rec['task']}` rollout (episode seed {rec['episode']}) of {DENSE}, "
            f"dynamic inference r={rec['r']}, n={cfg['dynamic_n']}, m={cfg['dynamic_m']}; success: {rec['success']}\n\n"
            "| replanning step | env step | executed actions | threshold |\n| --- | --- | --- | --- |\n"
            + "\n".join(lines) + "\n")


def study_ate(ctx: StudyContext, alpha: float = 0.1, k: int = 2) -> dict:
    cfg, runs = ctx.cfg, []
    for seed in cfg.seeds:
        for name, label in (("H=30", "baseline H=30"), (DENSE, DENSE)):
            policy = ctx.policy(name, seed)
            hs = list(policy.horizons)
            runs.append(run_record(label, cfg.objective, hs, "fixed", cfg.n_exec, None, seed, ctx.fixed(name, seed)))
            res = {t: evaluate(policy, t, ctx.eval_seeds, noise_seed=seed, ate={"alpha": alpha, "k": k})
                   for t in ctx.tasks}
            runs.append(run_record(f"{label} + ATE", cfg.objective, hs, "ate", 1, None, seed, res))
    order = ["baseline H=30", "baseline H=30 + ATE", DENSE, f"{DENSE} + ATE"]
    runs.sort(key=lambda r: (order.index(r["name"]), r["seed"]))
    return {"runs": runs, "alpha": alpha, "k": k}


def study_regression(ctx: StudyContext) -> dict:
    cfg, runs = ctx.cfg, []
    for seed in cfg.seeds:
        for name in ("H=10", "H=30", DENSE):
            policy = ctx.policy(name, seed, "regression")
            res = {t: evaluate(policy, t, ctx.eval_seeds, n_exec=cfg.n_exec, noise_seed=seed) for t in ctx.tasks}
            runs.append(run_record(f"pi_reg {name}", "regression", list(policy.horizons), "fixed", cfg.n_exec,
                                   None, seed, res))
    return {"runs": runs}


ABLATIONS = [("baseline H=30", "H=30"), ("+MoH, 10 identical horizons (all 30)", "MoH 10x{30}"),
             ("+loss reweighting, no MoH", "H=30 reweighted"), ("+MoH, average fusion", "MoH{3..30} mean fusion"),
             ("+MoH without L_bal", NO_BAL), ("+MoH (full)", DENSE)]


def study_ablations(ctx: StudyContext) -> dict:
    return {"runs": ctx.success_runs(ABLATIONS)}


DENSITY = [("H=30 (single)", "H=30"), ("d=10 {10,20,30}", "MoH{10,20,30}"), ("d=5 {5,...,30}", "MoH{5..30}"),
           ("d=3 {3,...,30}", DENSE), ("d=2 {2,...,30}", "MoH{2..30}"), ("d=1 {1,...,30}", "MoH{1..30}")]


def study_density(ctx: StudyContext) -> dict:
    return {"runs": ctx.success_runs(DENSITY)}


MAX_HORIZON = [("H=10", "H=10"), ("MoH{1,...,10}", "MoH{1..10}"), ("H=30", "H=30"), ("MoH{3,...,30}", DENSE),
               ("H=50", "H=50"), ("MoH{5,...,50}", "MoH{5..50}")]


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
    figures.gate_figure({f"{task}, {label}": ctx.fixed(name, ctx.cfg.seeds[0])[task].alpha_mean
                         for label, name in (("with L_bal", DENSE), ("without L_bal", NO_BAL))},
                        hs, ctx.path("fig_study_gate_weights.png"),
                        f"{DENSE}, training seed {ctx.cfg.seeds[0]}, {len(ctx.eval_seeds)} episodes")
    return {"rows": rows, "horizons": hs, "steps": steps}


def render_gate_weights(rec: dict, cfg: dict, tasks: list[str]) -> str:
    hs = rec["horizons"]
    head = ("| variant | task | " + " | ".join(f"h={h}" for h in hs) + " | max std |\n"
            + "| --- " * (len(hs) + 3) + "|\n")
    lines = [f"| {r['variant']} | {r['task']} | " + " | ".join(f"{w:.2f}" for w in r["weights_pct"])
             + f" | {max(r['std_pct']):.2f} |" for r in rec["rows"]]
    return (f"### Study `gate-weights`: mean gate weight (%) per horizon over the first {rec['steps']} steps of each "
            f"chunk, fixed execution of {cfg['n_exec']}, mean over seeds {cfg['seeds']} (max std: the "
            f"largest std over seeds in the row)\n\n{head}" + "\n".join(lines) + "\n")


def pairs(study: str, runs: list[dict]) -> list[tuple[str, str]]:
    """The (a, b) policies whose paired difference a - b a study reports (paired.py)."""
    names = list(dict.fromkeys(r["name"] for r in runs))
    if study == "dynamic":
        return [(n, f"{DENSE} fixed 5") for n in names if n != f"{DENSE} fixed 5"]
    if study == "ate":
        return [("baseline H=30 + ATE", "baseline H=30"), (f"{DENSE} + ATE", DENSE), (DENSE, "baseline H=30")]
    if study == "regression":
        return [(f"pi_reg {DENSE}", "pi_reg H=10"), (f"pi_reg {DENSE}", "pi_reg H=30")]
    if study == "ablations":
        return [(n, ABLATIONS[-1][0]) for n, _ in ABLATIONS[:-1]]
    if study == "density":
        return [(n, DENSITY[0][0]) for n, _ in DENSITY[1:]] + [(n, DENSITY[3][0]) for n, _ in DENSITY[1:] if n != DENSITY[3][0]]
    if study == "scale":
        return scale.scale_pairs(runs)
    if study == "max-horizon":
        return [(MAX_HORIZON[i + 1][0], MAX_HORIZON[i][0]) for i in range(0, len(MAX_HORIZON), 2)]
    return []


def comparisons(study: str, runs: list[dict], tasks: list[str]) -> list[dict]:
    """The paired differences a study reports on its runs: `pairs`, on every task and the average,
    each on the training seeds both policies hold (the scale study's twice-the-steps point trains
    only the first three)."""
    def both(a, b):
        common = {r["seed"] for r in runs if r["name"] == a} & {r["seed"] for r in runs if r["name"] == b}
        return [r for r in runs if r["name"] in (a, b) and r["seed"] in common]
    return [c for a, b in pairs(study, runs) for c in paired.compare(both(a, b), a, b, tasks)]


STUDIES = {"dynamic": study_dynamic, "l1-error": study_l1_error, "thresholds": study_thresholds,
           "ate": study_ate, "regression": study_regression, "ablations": study_ablations,
           "density": study_density, "max-horizon": study_max_horizon, "gate-weights": study_gate_weights,
           "scale": scale.study_scale}


def runs_table(name: str, title: str):
    """The render function of a study whose record is its runs: a heading, then the success table.
    `title` is formatted with the run's config and the record (e.g. "{n_exec}")."""
    def render(rec: dict, cfg: dict, tasks: list[str]) -> str:
        return (f"### Study `{name}`: {title.format(**cfg, **rec)}, seeds {cfg['seeds']}\n\n"
                f"{tables.success_table(rec['runs'], tasks)}\n")
    return render


RENDER = {"dynamic": runs_table("dynamic", "fixed prefixes against Algorithm 1 (n={dynamic_n}, m={dynamic_m})"),
          "l1-error": render_l1_error, "thresholds": render_thresholds,
          "ate": runs_table("ate", "adaptive temporal ensemble (alpha={alpha}, K={k}) against MoH"),
          "regression": runs_table("regression", "one-step L1 regression policies (pi_reg), fixed execution of {n_exec}"),
          "ablations": runs_table("ablations", "mixture and balance variants at H_max = 30, stride 3, fixed "
                                               "execution of {n_exec}"),
          "density": runs_table("density", "H_max = 30 with horizon stride d, fixed execution of {n_exec}"),
          "max-horizon": runs_table("max-horizon", "10 horizon groups with H_max = 10, 30, 50 against single "
                                                   "horizons, fixed execution of {n_exec}"),
          "gate-weights": render_gate_weights, "scale": scale.render_scale}


def markdown(result: dict) -> str:
    """results.md of a --study run, made from its results.json (so a committed result remakes its page)."""
    cfg, tasks, sections = result["config"], result["tasks"], []
    for name, rec in result["studies"].items():
        md = RENDER[name](rec, cfg, tasks)
        if "comparisons" in rec:  # merged scale batches may pair different seeds row by row
            n = sorted({c["seeds"] for c in rec["comparisons"]})
            over = f"the {n[0]} training seed(s)" if len(n) == 1 else "each row's training seeds (its last column)"
            md += (f"\nPaired differences of success (points, a − b, 95% interval over {over} and the episodes; "
                   f"see paired.py):\n\n{tables.comparison_table(rec['comparisons'], tasks, len(n) > 1)}\n")
        sections.append(md)
    return "\n".join(sections) + f"\nwall time: {result['wall_seconds']:.0f} s\n"


# The trained policies each study needs, as (policy name, objective or None for --objective),
# so that every missing one can be trained up front, `--jobs` at a time.
NEEDS = {"dynamic": [(DENSE, None)], "l1-error": [(n, None) for n in SINGLES], "thresholds": [(DENSE, None)],
         "ate": [("H=30", None), (DENSE, None)],
         "regression": [(n, "regression") for n in ("H=10", "H=30", DENSE)],
         "ablations": [(n, None) for _, n in ABLATIONS], "density": [(n, None) for _, n in DENSITY],
         "max-horizon": [(n, None) for _, n in MAX_HORIZON], "gate-weights": [(DENSE, None), (NO_BAL, None)]}


def needs(study: str, scale_points: list[str] = ()) -> list[tuple[str, str | None]]:
    """NEEDS[study]; the scale study's from its points as they are now (a test may shorten them)."""
    if study == "scale":
        return [(n, None) for p, o in scale.points(scale_points) for n in scale.scale_policies(p, o).values()]
    return NEEDS[study]


SHARE_FIXED = ("dynamic", "ate", "ablations", "density", "max-horizon", "gate-weights", "scale")  # use ctx.fixed


def _fixed_rollouts(trainer: training.Trainer, name: str, seed: int, tasks: tuple, eval_seeds: tuple) -> dict:
    """What StudyContext.fixed evaluates, in a worker: a trained policy on every task, fixed execution."""
    policy = trainer.normalized(name, seed)
    return {t: evaluate(policy, t, list(eval_seeds), n_exec=trainer.cfg.n_exec, noise_seed=seed) for t in tasks}


def run(cfg, tasks: list[str], eval_seeds: list[int], trainer: training.Trainer, t_start: float,
        record: dict) -> dict:
    """`--study`: each study of cfg.study on the policies `trainer` loads or trains; writes
    results.md and results.json (under the key "studies") to cfg.out. Every needed policy that
    has no checkpoint yet is trained first, `--jobs` at a time (`training.Trainer.pipeline`)."""
    cache: dict = {}
    jobs = list(dict.fromkeys((name, seed, objective) for study in cfg.study
                              for name, objective in needs(study, cfg.scale_points)
                              for seed in scale.seeds_of(name, cfg.seeds)))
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

    with tables.ResultSet(cfg.out) as files:  # every file of the set replaced together at the end
        ctx = StudyContext(cfg, tasks, eval_seeds, policy, lambda seed: trainer.data(seed).demos, files.path,
                           fixed)
        records = {}
        for name in cfg.study:
            t0 = time.perf_counter()
            records[name] = STUDIES[name](ctx)
            if pairs(name, records[name].get("runs", [])):
                records[name]["comparisons"] = comparisons(name, records[name]["runs"], tasks)
            trainer.log("study", name=name, elapsed_s=time.perf_counter() - t0)
        result = {"config": dataclasses.asdict(cfg), **record, "tasks": tasks,
                  "wall_seconds": time.perf_counter() - t_start, "studies": records}
        md = markdown(result)
        print("\n" + md, flush=True)
        tables.write_text(files.path("results.md"), md)
        tables.write_json(files.path("results.json"), result)
    wall = result["wall_seconds"]
    trainer.log("done", out=cfg.out, wall_s=wall)
    return result
