"""Train single-horizon baselines and MoH on the toy tasks, evaluate them, print the paper's tables.

Reading order: the script that puts everything together, read after the method files,
`toy_env.py` and `experts.py`. It reproduces, on a problem two CPU cores solve in minutes, the paper's Table 1
shape (arXiv 2511.19433, section "Comparisons with Related Work"), its single-horizon trade-off
(Fig. 1, Table horizon_study) and its dynamic-inference figure (section "Effect of Dynamic
Inference"):

    config -> demonstrations -> dataset of chunks -> training -> evaluation -> report

    python train_toy.py            # the demo (flow matching): its wall_s in docs/performance.md
    python train_toy.py --quick    # a smoke run through every code path, seconds
    python train_toy.py --preset 24000-steps --evaluate-only --ckpt-dir results/checkpoints/24000-steps-seed0 \
        --eval-seed 500000         # the shipped well-trained policies, evaluated without training
    torchrun --standalone --nproc_per_node=2 train_toy.py   # data parallel (experiment/distributed.py)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time

import torch

import experts
from evidence import claims, figures, regime, study_tables, tables
from experiment import distributed, output_files, provenance, studies
from experiment.checkpoints import CheckpointError, check_manifest
from experiment.config import Config
from experiment.config import parse_config as _parse_config
from experiment.registry import DENSE, MATCHED_EXEC, POLICIES, SINGLES, SPECS, dynamic_label, fixed_label
from experiment.rollout import evaluate, record_episode, run_record
from experiment.training import Log, Trainer, checkpoint_path


def parse_config(argv: list[str] | None = None) -> Config:
    """config.parse_config with this script's description for --help."""
    return _parse_config(argv, __doc__.split("\n")[0])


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
    locks, created = [], []
    try:
        cfg = parse_config(argv)
        if cfg.study and not suite.supports_studies:
            raise ValueError(f"study: the studies run on the toy's tasks only, not on {suite.name}")
        world = distributed.init_from_env()  # this process's place under torchrun (a world of one otherwise)
        world.shard(cfg.batch_size)  # the global batch must split evenly over the ranks
        if world.main:  # the run owns its folders while it runs; then the temporaries a killed write left go
            folders = [cfg.out] if cfg.evaluate_only else [cfg.out, cfg.ckpt_dir]  # a run that trains nothing
            output_files.prepare_output(*folders, locks=locks, created=created)  # only reads --ckpt-dir
    except ValueError as e:
        for lock in locks:
            lock.release()
        output_files.discard_unused(created)
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    # what determines the numbers, read now, while the code that runs is the code on disk
    identity = provenance.record(suite, world.size)
    try:
        return _run(cfg, world, suite, identity)
    except BaseException:  # a run stopped before it wrote anything leaves no folder it made
        output_files.discard_unused(created)
        raise
    finally:
        for lock in locks:
            lock.release()


def _run(cfg: Config, world: distributed.World, suite, identity: dict) -> dict:
    torch.set_num_threads(cfg.threads)
    t_start, log, phases = time.perf_counter(), Log(world.main), Phases()
    if world.main:
        print(regime.describe(cfg.train_steps, cfg.quick), flush=True)  # first and last: what this run can show
        print("config " + json.dumps(dataclasses.asdict(cfg)), flush=True)
    log("dist", world_size=world.size, rank=world.rank, balance_stats=cfg.balance_stats,
        threads_per_process=torch.get_num_threads(), jobs=cfg.jobs)
    tasks = list(suite.tasks)

    # -- demonstrations and the dataset: each training seed its own (training.demo_seed) --
    # Chunks as long as the longest policy needs (a policy trains on their first H steps); the
    # statistics come from the default run's 30-step chunks, whatever policies are trained.
    H_data = max(SPECS[n]["horizons"][-1] for n in [*cfg.policy_names(), *SINGLES])
    trainer = Trainer(cfg, SPECS, world, log, suite, chunk_len=H_data, stats_len=max(hs[-1] for _, hs in POLICIES),
                      fingerprint=identity["provenance"]["fingerprint"])
    with phases("demonstrations"):
        first = trainer.data(cfg.seeds[0])  # the other seeds' are built where they are trained
    log("data", seed=cfg.seeds[0], samples=len(first.obs), chunk=H_data, fill="last-action",
        data_s=phases.seconds["demonstrations"])
    if cfg.study:
        return _run_studies(cfg, tasks, trainer, t_start, identity)
    if cfg.evaluate_only:  # every checkpoint loaded (manifest, key, tensors, statistics) before any other work
        check_manifest(cfg.ckpt_dir)
        for seed in cfg.seeds:
            for name in cfg.policies:
                trainer.get(name, seed)
    with phases("expert"):
        outcomes = {t: suite.expert_outcomes(t, cfg.episodes_per_task, cfg.eval_seed) for t in tasks}
    expert, expert_out = {t: o[0] for t, o in outcomes.items()}, {t: o[1] for t, o in outcomes.items()}
    log("expert", **{f"success/{t}": v for t, v in expert.items()}, **{f"out_of_steps/{t}": v for t, v in expert_out.items()})

    # -- training, and each policy's evaluation (every task, fixed execution, and Algorithm 1 for
    # the dense MoH) as soon as it is trained: `--jobs` workers, or every rank under torchrun --
    names = [(name, seed) for seed in cfg.seeds for name in cfg.policies]
    n_cached = sum(checkpoint_path(name, cfg, seed).exists() for name, seed in names)
    log("checkpoints", reused=f"{n_cached}/{len(names)}", folder=cfg.ckpt_dir)  # an interrupted run goes on from here
    # fixed execution of --n-exec first, then (for the dense MoH) dynamic inference at each r and
    # fixed execution of about dynamic inference's throughput (C4b)
    order = [(name, seed, None, cfg.n_exec) for name, seed in names]
    order += [(DENSE, seed, r, cfg.dynamic_n) for seed in cfg.seeds for r in cfg.dynamic_r
              if DENSE in cfg.policies]
    order += [(DENSE, seed, None, MATCHED_EXEC) for seed in cfg.seeds
              if DENSE in cfg.policies and MATCHED_EXEC != cfg.n_exec]
    after = {key: [] for key in names}
    for name, seed, r, n_exec in order if world.main else []:
        after[name, seed] += [(evaluate_task, (name, seed, r, n_exec, t)) for t in tasks]
    got, records = {}, {}

    def evaluated(args, value):  # each (policy, seed, execution)'s line as soon as its last task is in
        got[args] = value  # (Rollouts, seconds)
        key = args[:4]
        if all(key + (t,) in got for t in tasks):
            name, seed, r, n_exec = key
            label = name if (r, n_exec) == (None, cfg.n_exec) else fixed_label(name, n_exec) if r is None \
                else dynamic_label(name, r)
            records[key] = run_record(label, cfg.objective, SPECS[name]["horizons"], "fixed" if r is None else "dynamic",
                                      n_exec, r, seed, {t: got[key + (t,)][0] for t in tasks})
            log("eval", run=label, seed=seed, avg_success=records[key]["avg_success"],
                throughput=records[key]["throughput"], eval_s=sum(got[key + (t,)][1] for t in tasks))

    t0 = time.perf_counter()
    trained, done, t_trained = trainer.pipeline([(name, seed, None) for name, seed in names], after, evaluated)
    # "training": until the last policy was trained; "evaluation": what evaluation took beyond it.
    phases.seconds.update(training=t_trained, evaluation=time.perf_counter() - t0 - t_trained)
    phases.seconds.update({f"train {name} seed {seed}": el for (name, seed), el in trained.items()})
    if not world.main:
        distributed.close(world)
        return {}
    runs, alphas = [records[key] for key in order], {}  # in the order of `order`, whichever finished first
    for (name, seed, r, n_exec), record in zip(order, runs):
        phases.seconds[f"evaluate {record['name']} seed {seed}"] = sum(done[name, seed, r, n_exec, t][1] for t in tasks)
        if record["name"] == name and len(SPECS[name]["horizons"]) > 1 and seed == cfg.seeds[0]:
            alphas[name] = {t: done[name, seed, r, n_exec, t][0].alpha_mean.round(5).tolist() for t in tasks}

    film_of = next(n for n in [DENSE, *cfg.policies] if n in cfg.policies)  # the rollout GIF's policy
    with phases("film"):
        film_policy = trainer.normalized(film_of, cfg.seeds[0])
        films = {t: record_episode(film_policy, t, cfg.eval_seed, cfg.n_exec, cfg.seeds[0], cfg.film_every, suite.make)
                 for t in tasks}

    # -- report: one set of files, replaced together --
    actions = cfg.representation if suite.origin is not None else "the env's actions as they are"
    result = {"config": dataclasses.asdict(cfg), **identity, "actions": actions,
              "tasks": tasks, "expert_success": expert, "expert_out_of_steps": expert_out, "runs": runs,
              "comparisons": claims.default_comparisons(runs, tasks, cfg.n_exec), "gate_weights": alphas,
              "checkpoints_reused": n_cached, "policies_trained": len(names) - n_cached}
    with output_files.ResultSet(cfg.out) as files:
        with phases("film"):
            figures.rollout_gif(films, f"{film_of}, seed {cfg.seeds[0]}, episode {cfg.eval_seed}",
                               files.path("rollouts.gif"))
        md = write_default_run(result, files, phases, t_start, suite)
    print("\n" + md, flush=True)
    log("done", out=cfg.out, wall_s=time.perf_counter() - t_start)
    print(regime.describe(cfg.train_steps, cfg.quick), flush=True)
    distributed.close(world)
    return result


# ---------------------------------------------------------------------------------------
# The report: one set of files, replaced together
# ---------------------------------------------------------------------------------------


def _run_studies(cfg: Config, tasks: list[str], trainer: Trainer, t_start: float, identity: dict) -> dict:
    """`--study`: the studies' records (experiment/studies.py) with their comparisons
    (evidence/study_tables.py), written as results.md and results.json (under "studies")."""
    eval_seeds = list(range(cfg.eval_seed, cfg.eval_seed + cfg.episodes_per_task))
    with output_files.ResultSet(cfg.out) as files:  # every file of the set replaced together at the end
        records = studies.run(cfg, tasks, eval_seeds, trainer, files.path, figures)
        records = {name: study_tables.complete(name, rec, tasks) for name, rec in records.items()}
        result = {"config": dataclasses.asdict(cfg), **identity, "tasks": tasks,
                  "wall_seconds": time.perf_counter() - t_start, "studies": records}
        md = study_tables.markdown(result)
        print("\n" + md, flush=True)
        output_files.write_text(files.path("results.md"), md)
        output_files.write_json(files.path("results.json"), result)
    trainer.log("done", out=cfg.out, wall_s=result["wall_seconds"])
    print(regime.describe(cfg.train_steps, cfg.quick), flush=True)
    return result


def write_default_run(result: dict, files: output_files.ResultSet, phases: "Phases", t_start: float, suite=None) -> str:
    """The default run's figures, results.md and results.json into `files`; returns results.md.
    `suite` draws the tasks' figure (the toy's by default)."""
    runs, tasks, dense, cfg = result["runs"], result["tasks"], DENSE, result["config"]
    fixed, dense_runs = tables.main_and_dense(runs, cfg["n_exec"])
    with phases("figures"):
        figures.horizon_figure(fixed, tasks, files.path("fig_horizons.png"))
        if any(r["execution"] == "dynamic" for r in runs):
            figures.dynamic_figure(dense_runs, files.path("fig_dynamic.png"))
        if dense in result["gate_weights"]:
            horizons = next(r["horizons"] for r in runs if r["name"] == dense)
            figures.gate_figure(result["gate_weights"][dense], horizons, files.path("fig_gate_weights.png"),
                                f"{dense}, training seed {cfg['seeds'][0]}, {cfg['episodes_per_task']} episodes per task")
        figures.tasks_figure(files.path("fig_tasks.png"), suite)
    result.update(wall_seconds=time.perf_counter() - t_start, phase_seconds=phases.seconds)
    md = tables.default_run_markdown(result)
    output_files.write_text(files.path("results.md"), md)
    if claims.decidable(result):
        steps, quick = cfg["train_steps"], cfg["quick"]
        said = "" if steps >= regime.RECIPE_STEPS and not quick else (
            f"**Not the Claims table.** {regime.sentence(steps, quick)}.\n\n")
        output_files.write_text(files.path("claims.md"), said + claims.claims_markdown(result))
    output_files.write_json(files.path("results.json"), result)
    return md


class Phases:
    """Wall-clock seconds by phase of a run: `with phases("training"): ...`."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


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
