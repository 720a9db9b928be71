"""Training the toy's policies: the optimizer loop, its schedule, checkpoint-or-train, a worker pool.

Reading order: with `train_toy.py`, after `data.py`; `studies.py` uses it too. Implements the
objective of arXiv 2511.19433 (Eq. 17, L = L_mix + lambda_ind L_ind + lambda_bal L_bal) trained
as the authors do: AdamW (betas 0.9/0.95), linear warm-up then cosine decay, gradient clipping.

Everything a run's training needs is held by one `Trainer`: the run's config, its normalized
data and statistics, the policies it may train by name (`specs`), the process's place under
torchrun (`world`) and the logger. Nothing is read from module globals, so the trainer can be
handed to `studies.run` or rebuilt in a worker process.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor

import experts
from experiment import distributed, provenance
from experiment.checkpoints import CheckpointError, Partial, load_checkpoint, save_checkpoint
from experiment.data import NormalizedPolicy, demo_seed, normalized_dataset
from flow import sample_tau
from moh import NonFiniteError
from policy import MoHPolicy, PolicyConfig


@dataclass
class Log:
    """Greppable progress lines of key=value pairs, printed by the main process only."""

    main: bool = True

    def __call__(self, phase: str, **kv) -> None:
        if not self.main:
            return
        parts = [f"phase={phase}"] + [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in kv.items()]
        print(" ".join(parts), flush=True)


# ---------------------------------------------------------------------------------------
# The optimizer loop
# ---------------------------------------------------------------------------------------


def lr_at(step: int, cfg) -> float:
    """Linear warm-up, then cosine decay to min_lr (the authors' schedule)."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = (step - cfg.warmup_steps) / max(1, cfg.train_steps - cfg.warmup_steps)
    return cfg.min_lr + 0.5 * (cfg.lr - cfg.min_lr) * (1 + math.cos(math.pi * frac))


def train_policy(pcfg: PolicyConfig, obs: Tensor, chunks: Tensor, cfg, seed: int, name: str,
                 world: distributed.World | None = None, log: Log | None = None,
                 partial: Partial | None = None) -> MoHPolicy:
    """AdamW on L = L_mix + L_ind + 1e-3 L_bal (Eq. 17) over random minibatches of normalized chunks.

    obs (M, obs_dim), chunks (M, >= H, D); `cfg` is an `experiment.config.Config`. Every rank draws the
    same global batch (indices, flow noise and tau) from the seeded generator and trains on its
    own rows of it, so R ranks take exactly the steps one process takes on the whole batch (gate
    noise aside: it is drawn per rank). With `partial` (one process only), the state part-way is
    saved now and then and a saved one is continued from: the same weights as one uninterrupted run.
    """
    world, log = world or distributed.World(), log or Log()
    if partial is not None and world.size > 1:
        raise ValueError("partial: a training state part-way is saved by one process only, not under torchrun")
    torch.manual_seed(seed)
    policy = MoHPolicy(pcfg)
    model = policy
    if world.size > 1:
        if cfg.balance_stats == "global":
            policy.reduce_usage = distributed.mean_over_ranks
        model = torch.nn.parallel.DistributedDataParallel(policy, find_unused_parameters=pcfg.fusion == "mean")
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, betas=(0.9, 0.95), weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)
    H, rows = pcfg.horizons[-1], world.shard(cfg.batch_size)
    t0, every, start, spent = time.perf_counter(), max(1, cfg.train_steps // 5), 0, 0.0
    state = partial.load() if partial is not None else None
    ema = {k: v.detach().clone() for k, v in policy.state_dict().items()} if cfg.ema else None
    if state is not None:  # go on where a killed run was: weights, moments and both random streams
        policy.load_state_dict(state["model"])
        if ema is not None:
            ema = state["ema"]
        opt.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
        torch.set_rng_state(state["rng"])
        start, spent = state["step"], state["elapsed_s"]
        log("resume", run=name, seed=seed, step=f"{start}/{cfg.train_steps}", train_s=spent)
    policy.train()
    for step in range(start, cfg.train_steps):
        for group in opt.param_groups:
            group["lr"] = lr_at(step, cfg)
        idx = torch.randint(len(obs), (cfg.batch_size,), generator=gen)
        flow = {}
        if pcfg.objective == "flow":  # drawn here, in the order policy.loss would draw them
            flow["noise"] = torch.randn((cfg.batch_size, H, pcfg.act_dim), generator=gen)[rows]
            flow["tau"] = sample_tau(cfg.batch_size, gen, cfg.tau_dist)[rows]
        try:
            loss, terms = model(obs[idx[rows]], chunks[idx[rows], :H], **flow)
        except NonFiniteError:  # the inputs are finite, normalized data: a non-finite inside is divergence
            loss = torch.tensor(float("nan"))
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{name}: loss became non-finite at step {step} (the weights diverged); "
                                     f"try a lower --lr than {cfg.lr}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        opt.step()
        if ema is not None:  # ema <- d * ema + (1 - d) * weights, after every step
            with torch.no_grad():
                for k, v in policy.state_dict().items():
                    if v.is_floating_point():
                        ema[k].lerp_(v, 1 - cfg.ema)
                    else:
                        ema[k].copy_(v)
        if (step + 1) % every == 0 or step + 1 == cfg.train_steps:
            el = time.perf_counter() - t0
            log("train", run=name, seed=seed, step=f"{step + 1}/{cfg.train_steps}",
                **{k: v.item() for k, v in terms.items()}, train_s=spent + el,
                eta_s=el / (step + 1 - start) * (cfg.train_steps - step - 1))
        if partial is not None and step + 1 < cfg.train_steps and partial.due():
            partial.save(step + 1, policy, opt, gen, spent + time.perf_counter() - t0, ema)
    if ema is not None:
        policy.load_state_dict(ema)
    return policy.eval()


# ---------------------------------------------------------------------------------------
# Checkpoints (see checkpoints.py): keyed by everything that determines the weights
# ---------------------------------------------------------------------------------------


def train_key(pcfg: PolicyConfig, cfg, seed: int, world_size: int = 1) -> dict:
    """Everything that determines a checkpoint's weights: the policy, the seed and the
    demonstrations it draws, the optimizer's settings, the torch threads (float sums split by
    thread count), and under torchrun the world size and the balance statistics mode."""
    fields = ["demos_per_task", "train_steps", "batch_size", "lr", "min_lr", "warmup_steps",
              "weight_decay", "grad_clip", "representation", "per_index_norm", "threads"]
    key = {"policy": pcfg.to_dict(), "seed": seed, "demo_seed": demo_seed(seed), "world_size": world_size,
           **{f: getattr(cfg, f) for f in fields}}
    key["balance_stats"] = cfg.balance_stats if world_size > 1 else "global"  # one process: the same either way
    for f, recipe in (("ema", 0.0), ("tau_dist", "beta")):  # named only when set, so older keys stay valid
        if getattr(cfg, f) != recipe:
            key[f] = getattr(cfg, f)
    return key


# ---------------------------------------------------------------------------------------
# Each training seed's data (data.py builds it)
# ---------------------------------------------------------------------------------------


@dataclass
class Dataset:
    """One training seed's data: its demonstrations, their normalized chunks and the statistics."""

    demos: dict[str, list]  # task -> the successful expert episodes
    obs: Tensor  # (M, obs_dim), normalized
    chunks: Tensor  # (M, H_data, D), normalized
    stats: dict[str, Tensor]  # the normalization, saved in every checkpoint


_DATASETS: dict[tuple, Dataset] = {}  # built once per process and setting (workers keep theirs across jobs)


def for_objective(cfg, objective: str | None, spec: dict | None = None):
    """cfg with another objective (None keeps --objective), e.g. for the regression study, and with
    a policy spec's run-level overrides: "width" (W) and "steps_factor" (train_steps times it, for
    the scale study's under-trained and twice-trained points). It is one policy's training config,
    so the run's studies are not in it (nor their guards: the scale study's run keeps width 32)."""
    spec = spec or {}
    steps = max(1, round(cfg.train_steps * spec["steps_factor"])) if "steps_factor" in spec else cfg.train_steps
    return dataclasses.replace(cfg, objective=objective or cfg.objective, width=spec.get("width", cfg.width),
                               train_steps=steps, study=[], scale_points=[])


RUN_OVERRIDES = ("width", "steps_factor")  # keys of a policy spec that change the run's settings, not PolicyConfig's


def checkpoint_path(name: str, cfg, seed: int) -> Path:
    slug = name.replace("{", "-").replace("}", "").replace(",", "-").replace("..", "to").replace("=", "")
    return Path(cfg.ckpt_dir) / f"{cfg.objective}-{slug.replace(' ', '-')}-seed{seed}.pt"


@dataclass
class Trainer:
    """Trains or loads the policies of one run, by name (see `get`)."""

    cfg: object  # experiment.config.Config
    specs: dict[str, dict]  # policy name -> PolicyConfig settings (at least the horizons)
    world: distributed.World = field(default_factory=distributed.World)
    log: Log = field(default_factory=Log)
    suite: object = experts.TOY  # the benchmark: its tasks, observation and action sizes, its key
    chunk_len: int = 30  # H_data: the chunks' length, the longest horizon a run trains
    stats_len: int = 30  # the normalization pools the chunks' first stats_len steps (data.normalized_dataset)
    fingerprint: str = ""  # the run's code (provenance.record); a worker refuses jobs once the code on disk differs

    def data(self, seed: int) -> Dataset:
        """Training seed `seed`'s demonstrations (from episode seed `demo_seed(seed)` on) and chunks."""
        cfg = self.cfg
        key = (self.suite.name, json.dumps(self.suite.key(), sort_keys=True), cfg.demos_per_task,
               cfg.representation, cfg.per_index_norm, self.chunk_len, self.stats_len, seed)
        if key not in _DATASETS:
            demos = {t: self.suite.collect_demos(t, cfg.demos_per_task, seed=demo_seed(seed)) for t in self.suite.tasks}
            obs, chunks, stats = normalized_dataset([d for t in self.suite.tasks for d in demos[t]], self.chunk_len,
                                                    self.stats_len, cfg.representation, cfg.per_index_norm,
                                                    self.suite.origin)
            _DATASETS[key] = Dataset(demos, obs, chunks, stats)
        return _DATASETS[key]

    def spec(self, name: str) -> dict:
        if name not in self.specs:
            raise ValueError(f"policy: expected one of {list(self.specs)}, got {name!r}")
        return self.specs[name]

    def key(self, name: str, seed: int, objective: str | None = None) -> tuple[PolicyConfig, object, dict, Path]:
        """Policy `name`'s config, its training config (`for_objective`), the key its checkpoint must
        hold (`train_key` and the suite's) and the checkpoint's path: what `get` loads or trains."""
        spec = self.spec(name)
        cfg = for_objective(self.cfg, objective, spec)
        pcfg = PolicyConfig(obs_dim=self.suite.obs_dim, act_dim=self.suite.act_dim, objective=cfg.objective,
                            width=cfg.width, depth=cfg.depth, heads=cfg.heads, context_tokens=cfg.context_tokens,
                            flow_steps=cfg.flow_steps, **{k: v for k, v in spec.items() if k not in RUN_OVERRIDES})
        key = {**train_key(pcfg, cfg, seed, self.world.size), **self.suite.key()}
        return pcfg, cfg, key, checkpoint_path(name, cfg, seed)

    def get(self, name: str, seed: int, objective: str | None = None) -> tuple[MoHPolicy, bool]:
        """Policy `name` trained with `seed` (and `objective`, None for --objective): loaded from
        its checkpoint when one matches, else trained (going on from the partial state a killed run
        left, `checkpoints.Partial`) and saved. Returns (policy, was_cached)."""
        pcfg, cfg, key, path = self.key(name, seed, objective)
        data = self.data(seed)
        loaded = load_checkpoint(path, key)
        if loaded is not None:
            if any(not torch.equal(loaded[1][k], data.stats[k]) for k in data.stats):
                raise CheckpointError(f"checkpoint {path} was trained on other data statistics; delete it")
            return loaded[0], True
        if getattr(cfg, "evaluate_only", False):
            raise CheckpointError(f"--evaluate-only: no checkpoint {path} to load, and this run trains nothing; "
                                  "drop --evaluate-only to train it, or point --ckpt-dir at the checkpoints")
        partial = Partial(path.with_suffix(".partial"), key) if self.world.size == 1 else None
        policy = train_policy(pcfg, data.obs, data.chunks, cfg, seed, name, self.world, self.log, partial)
        if self.world.main:
            save_checkpoint(path, key, policy, data.stats)
            if partial is not None:
                partial.remove()
        self.world.barrier()
        return policy, False

    def normalized(self, name: str, seed: int, objective: str | None = None) -> NormalizedPolicy:
        """`get`'s policy with its seed's statistics, taking raw observations (data.NormalizedPolicy)."""
        return NormalizedPolicy(self.get(name, seed, objective)[0], self.data(seed).stats, self.cfg.representation,
                                self.suite.origin)

    def pipeline(self, jobs: list[tuple[str, int, str | None]], after: dict[tuple[str, int], list[tuple]],
                 on_result=None) -> tuple[dict[tuple[str, int], float], dict[tuple, object], float]:
        """Train the (name, seed, objective) policies that have no checkpoint yet, longest first,
        and run each follow-up (fn, args) of after[(name, seed)] as fn(trainer, *args) as soon as
        that policy is trained: `cfg.jobs` at a time in spawned worker processes of `cfg.threads`
        torch threads each, so the evaluations of the short policies overlap the training of the
        long ones; one after the other here with one job or under torchrun. `fn` must be a
        module-level function (it is pickled by name); a worker gets a copy of the trainer as a
        world of one. Returns the training seconds of each (name, seed), the follow-ups' results
        by their args (which must be distinct), and the seconds until the last policy was trained.
        `on_result(args, value)`, if given, is called here as each follow-up's result comes in."""
        t0, todo, seconds, results, t_trained = time.perf_counter(), self._untrained(jobs), {}, {}, 0.0

        def trained(name, seed, el):
            seconds[name, seed] = el
            self.log("pretrain", run=name, seed=seed, train_s=el, done=f"{len(seconds)}/{len(todo)}",
                     since_start_s=time.perf_counter() - t0)

        if self.cfg.jobs < 2 or self.world.size > 1:
            for job in todo:
                trained(*_train_one(self, *job))
            t_trained = time.perf_counter() - t0
            for fn, args in (job for follow in after.values() for job in follow):
                results[args] = fn(self, *args)
                if on_result is not None:
                    on_result(args, results[args])
            return seconds, results, t_trained
        worker = dataclasses.replace(self, world=distributed.World())
        untrained = {(name, seed) for name, seed, _ in todo}
        with ProcessPoolExecutor(self.cfg.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            pending = {pool.submit(_in_worker, (_train_one, worker, job)): None for job in todo}

            def release(key):
                for fn, args in after.get(key, []):
                    pending[pool.submit(_in_worker, (fn, worker, args))] = args

            for key in after:
                if key not in untrained:
                    release(key)
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    args = pending.pop(future)
                    if args is not None:
                        results[args] = future.result()
                        if on_result is not None:
                            on_result(args, results[args])
                        continue
                    name, seed, el = future.result()
                    trained(name, seed, el)
                    untrained.discard((name, seed))
                    if not untrained:
                        t_trained = time.perf_counter() - t0
                    release((name, seed))
        return seconds, results, t_trained

    def _untrained(self, jobs: list[tuple[str, int, str | None]]) -> list[tuple[str, int, str | None]]:
        """The jobs that have no checkpoint yet, longest first (token count ~ training cost)."""
        todo = [(name, seed, objective) for name, seed, objective in jobs
                if not checkpoint_path(name, for_objective(self.cfg, objective), seed).exists()]
        return sorted(todo, key=lambda j: -self.cost(j[0]))

    def cost(self, name: str) -> float:
        """About how long policy `name` trains, relative to others: its action tokens per sample
        (sum of its horizons), its steps, and its width (the step time grows about linearly with
        it at these sizes)."""
        spec = self.spec(name)
        cfg = for_objective(self.cfg, None, spec)
        return sum(spec["horizons"]) * cfg.train_steps * cfg.width


def _in_worker(job):
    fn, trainer, args = job
    if trainer.fingerprint:
        provenance.check_unchanged(trainer.fingerprint, getattr(trainer.suite, "code_files", ()))
    torch.set_num_threads(trainer.cfg.threads)
    return fn(trainer, *args)


def _train_one(trainer: Trainer, name: str, seed: int, objective: str | None) -> tuple[str, int, float]:
    t0 = time.perf_counter()
    trainer.get(name, seed, objective)
    return name, seed, time.perf_counter() - t0
