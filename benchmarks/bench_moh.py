"""Benchmark: what MoH costs next to a single horizon, on the default toy model.

Not part of the reading order: a plain script that measures, in one run and on one machine,
the optimizer-step time of the single horizon H = 30 against MoH {10, 20, 30} and {3, ..., 30}
(padded as in the paper, and pad-free), the latency of one whole chunk prediction, and the toy
environment's speed. Timings: warm-up, then the median of repeats with time.perf_counter.

    python benchmarks/bench_moh.py            # the table
    python benchmarks/bench_moh.py --json     # ... and one JSON object as the last line
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import toy_env  # noqa: E402
from moh import horizons_from_stride  # noqa: E402
from policy import MoHPolicy, PolicyConfig  # noqa: E402
from train_toy import Config  # noqa: E402

SINGLE, MOH3, MOH10 = (30,), (10, 20, 30), horizons_from_stride(30, 3)


def median_ms(fn, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def make_policy(horizons, objective="flow", execution="auto") -> MoHPolicy:
    cfg = Config()
    torch.manual_seed(0)
    return MoHPolicy(PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=toy_env.ACT_DIM, horizons=horizons,
                                  objective=objective, width=cfg.width, depth=cfg.depth, heads=cfg.heads,
                                  context_tokens=cfg.context_tokens, execution=execution))


def train_step_ms(horizons, execution: str, batch: int, repeats: int) -> float:
    policy = make_policy(horizons, execution=execution).train()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(batch, toy_env.OBS_DIM, generator=gen)
    actions = torch.randn(batch, horizons[-1], toy_env.ACT_DIM, generator=gen)

    def step():
        loss, _ = policy.loss(obs, actions, generator=gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return median_ms(step, repeats)


def latency_ms(horizons, objective: str, batch: int, repeats: int) -> float:
    policy = make_policy(horizons, objective).eval()
    obs = torch.randn(batch, toy_env.OBS_DIM)
    return median_ms(lambda: policy.predict(obs, generator=torch.Generator().manual_seed(0)), repeats)


def padded_packed_max_diff() -> float:
    """Largest difference between the two execution paths on valid positions (should be ~1e-7)."""
    policy = make_policy(MOH10).eval()
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(16, toy_env.OBS_DIM, generator=gen)
    noise = torch.randn(16, 30, toy_env.ACT_DIM, generator=gen)
    a = policy.predict(obs, noise=noise, execution="padded")
    b = policy.predict(obs, noise=noise, execution="packed")
    return max((x - y).abs().max().item() for x, y in zip(a, b))


def env_rates(seconds: float) -> tuple[float, float]:
    """Control steps per second under random actions, and expert demonstrations per second."""
    env = toy_env.make("push-park")
    env.reset(seed=0)
    rng = torch.Generator().manual_seed(0)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = env.step(torch.rand(2, generator=rng).numpy() * 2 - 1)
        steps += 1
        if terminated or truncated:
            env.reset(seed=steps)
    step_rate = steps / (time.perf_counter() - t0)
    demos, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        toy_env.run_expert(toy_env.TASKS[demos % len(toy_env.TASKS)], demos)
        demos += 1
    return step_rate, demos / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="MoH cost against a single horizon")
    parser.add_argument("--repeats", type=int, default=15, help="timed repeats per measurement")
    parser.add_argument("--env-seconds", type=float, default=1.5, help="seconds per environment rate")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.env_seconds <= 0:
        parser.error("--repeats must be >= 1 and --env-seconds > 0")
    torch.set_num_threads(2)
    cfg = Config()
    B, R = cfg.batch_size, args.repeats
    res = {"threads": 2, "batch_train": B, "batch_eval": cfg.episodes_per_task, "width": cfg.width,
           "depth": cfg.depth,
           "token_ratio_moh3": sum(MOH3) / 30, "token_ratio_moh10": sum(MOH10) / 30,
           "train_ms_single": train_step_ms(SINGLE, "packed", B, R),
           "train_ms_moh3_padded": train_step_ms(MOH3, "padded", B, R),
           "train_ms_moh3_packed": train_step_ms(MOH3, "packed", B, R),
           "train_ms_moh10_padded": train_step_ms(MOH10, "padded", B, R),
           "train_ms_moh10_packed": train_step_ms(MOH10, "packed", B, R)}
    for objective in ("flow", "regression"):
        tag = "" if objective == "flow" else "_reg"
        for b, name in ((1, "b1"), (cfg.episodes_per_task, "beval")):
            reps = R if b == 1 else max(1, R // 3)  # batch 1 is fast and noisy: more repeats
            res[f"infer_ms_{name}_single{tag}"] = latency_ms(SINGLE, objective, b, reps)
            res[f"infer_ms_{name}_moh10{tag}"] = latency_ms(MOH10, objective, b, reps)
    res["env_steps_per_s"], res["demos_per_s"] = env_rates(args.env_seconds)
    res["max_abs_diff_padded_packed"] = padded_packed_max_diff()
    s = res["train_ms_single"]
    res["train_cost_over_token_ratio_moh3"] = res["train_ms_moh3_packed"] / s / res["token_ratio_moh3"]
    res["train_cost_over_token_ratio_moh10"] = res["train_ms_moh10_packed"] / s / res["token_ratio_moh10"]
    res["latency_ratio_b1_moh10"] = res["infer_ms_b1_moh10"] / res["infer_ms_b1_single"]

    rows = [("optimizer step, single H=30", res["train_ms_single"], "1.00x"),
            ("optimizer step, MoH{10,20,30} padded", res["train_ms_moh3_padded"], f"{res['train_ms_moh3_padded'] / s:.2f}x"),
            ("optimizer step, MoH{10,20,30} pad-free", res["train_ms_moh3_packed"], f"{res['train_ms_moh3_packed'] / s:.2f}x (tokens 2.0x)"),
            ("optimizer step, MoH{3..30} padded", res["train_ms_moh10_padded"], f"{res['train_ms_moh10_padded'] / s:.2f}x"),
            ("optimizer step, MoH{3..30} pad-free", res["train_ms_moh10_packed"], f"{res['train_ms_moh10_packed'] / s:.2f}x (tokens 5.5x)")]
    for objective, tag in (("flow, 10 Euler steps", ""), ("regression", "_reg")):
        for name, b in (("b1", 1), ("beval", cfg.episodes_per_task)):
            single, moh = res[f"infer_ms_{name}_single{tag}"], res[f"infer_ms_{name}_moh10{tag}"]
            rows.append((f"chunk latency B={b} {objective}, single", single, "1.00x"))
            rows.append((f"chunk latency B={b} {objective}, MoH{{3..30}}", moh, f"{moh / single:.2f}x"))
    print(f"| measurement (torch threads=2, train batch {B}, W={cfg.width}, depth {cfg.depth}) | ms | vs single |")
    print("| --- | --- | --- |")
    for name, ms, ratio in rows:
        print(f"| {name} | {ms:.2f} | {ratio} |")
    print(f"| environment, control steps per second (no rendering) | {res['env_steps_per_s']:.0f} | |")
    print(f"| scripted expert demonstrations per second | {res['demos_per_s']:.1f} | |")
    print(f"\ntargets: pad-free step / (token ratio x single) = {res['train_cost_over_token_ratio_moh3']:.2f} "
          f"({{10,20,30}}), {res['train_cost_over_token_ratio_moh10']:.2f} ({{3..30}}) [<= 1.1]; "
          f"B=1 latency MoH{{3..30}} / single = {res['latency_ratio_b1_moh10']:.2f} [<= 1.5]; "
          f"env steps/s = {res['env_steps_per_s']:.0f} [>= 5000]; "
          f"padded vs pad-free max |diff| = {res['max_abs_diff_padded_packed']:.1e}")
    if args.json:
        print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
