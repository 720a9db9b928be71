"""Benchmark: what MoH costs next to a single horizon, on the default toy model.

Not part of the reading order: a plain script that measures, in one run and on one machine,
the optimizer-step time of the single horizon H = 30 against MoH {10, 20, 30} and {3, ..., 30}
(padded as in the paper, and pad-free), the latency of one whole chunk prediction, and the toy
environment's speed. The variants compared are interleaved (A, B, A, B, ...) after a warm-up, so
that a shared machine's slow moments fall on all of them alike; every ratio is computed within
each round and reported as the median over rounds with its interquartile range.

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

import experts  # noqa: E402
import toy_env  # noqa: E402
from moh import horizons_from_stride  # noqa: E402
from policy import MoHPolicy, PolicyConfig  # noqa: E402
from train_toy import Config  # noqa: E402

SINGLE, MOH3, MOH10 = (30,), (10, 20, 30), horizons_from_stride(30, 3)


def interleaved_ms(fns: dict, rounds: int, inner: int = 1) -> dict[str, list[float]]:
    """Milliseconds per call of every fn, for each round: after one warm-up call each, every round
    times `inner` calls of each fn in turn (A, B, C, A, B, C, ...)."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t = time.perf_counter()
            for _ in range(inner):
                fn()
            times[name].append(1000 * (time.perf_counter() - t) / inner)
    return times


def median_iqr(xs: list[float]) -> tuple[float, float]:
    q1, q2, q3 = statistics.quantiles(xs, n=4, method="inclusive") if len(xs) > 1 else (xs[0],) * 3
    return q2, q3 - q1


def make_policy(horizons, objective="flow", execution="auto") -> MoHPolicy:
    cfg = Config()
    torch.manual_seed(0)
    return MoHPolicy(PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=toy_env.ACT_DIM, horizons=horizons,
                                  objective=objective, width=cfg.width, depth=cfg.depth, heads=cfg.heads,
                                  context_tokens=cfg.context_tokens, execution=execution))


def train_step(horizons, execution: str, batch: int):
    """One optimizer step of a fresh policy, as a function to time."""
    return train_step_of(make_policy(horizons, execution=execution), batch)


def train_step_of(policy: MoHPolicy, batch: int = 64):
    """One optimizer step of `policy` on a fixed random batch, as a function to time."""
    policy.train()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(batch, toy_env.OBS_DIM, generator=gen)
    actions = torch.randn(batch, policy.horizons[-1], toy_env.ACT_DIM, generator=gen)

    def step():
        loss, _ = policy.loss(obs, actions, generator=gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def prediction(horizons, objective: str, batch: int):
    """One whole chunk prediction (10 Euler steps for flow), as a function to time."""
    return prediction_of(make_policy(horizons, objective), batch)


def prediction_of(policy: MoHPolicy, batch: int = 1):
    """One whole chunk prediction of `policy` for a fixed random batch, as a function to time."""
    policy.eval()
    obs = torch.randn(batch, toy_env.OBS_DIM, generator=torch.Generator().manual_seed(2))
    return lambda: policy.predict(obs, generator=torch.Generator().manual_seed(0))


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
        experts.run_expert(toy_env.TASKS[demos % len(toy_env.TASKS)], demos)
        demos += 1
    return step_rate, demos / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="MoH cost against a single horizon")
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds per comparison")
    parser.add_argument("--env-seconds", type=float, default=1.5, help="seconds per environment rate")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (train_toy.py's default: 1)")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.env_seconds <= 0 or args.threads < 1:
        parser.error("--rounds and --threads must be >= 1 and --env-seconds > 0")
    torch.set_num_threads(args.threads)
    cfg = Config()
    B, R = cfg.batch_size, args.rounds
    res = {"threads": args.threads, "rounds": R, "batch_train": B, "batch_eval": cfg.episodes_per_task,
           "width": cfg.width, "depth": cfg.depth,
           "token_ratio_moh3": sum(MOH3) / 30, "token_ratio_moh10": sum(MOH10) / 30}

    def record(times: dict[str, list[float]], baseline: str) -> None:
        """Median ms of every variant, and its ratio to the baseline within each round."""
        for name, ms in times.items():
            res[name] = median_iqr(ms)[0]
            if name != baseline:
                res[f"ratio_{name}"], res[f"ratio_{name}_iqr"] = median_iqr(
                    [m / b for m, b in zip(ms, times[baseline])])

    record(interleaved_ms({"train_ms_single": train_step(SINGLE, "packed", B),
                           "train_ms_moh3_padded": train_step(MOH3, "padded", B),
                           "train_ms_moh3_packed": train_step(MOH3, "packed", B),
                           "train_ms_moh10_padded": train_step(MOH10, "padded", B),
                           "train_ms_moh10_packed": train_step(MOH10, "packed", B)}, R, inner=3), "train_ms_single")
    for objective in ("flow", "regression"):
        tag = "" if objective == "flow" else "_reg"
        for b, name in ((1, "b1"), (cfg.episodes_per_task, "beval")):
            inner = (20 if objective == "regression" else 5) if b == 1 else 1  # batch 1 is fast: several calls
            record(interleaved_ms({f"infer_ms_{name}_single{tag}": prediction(SINGLE, objective, b),
                                   f"infer_ms_{name}_moh10{tag}": prediction(MOH10, objective, b)}, R, inner),
                   f"infer_ms_{name}_single{tag}")
    res["env_steps_per_s"], res["demos_per_s"] = env_rates(args.env_seconds)
    res["max_abs_diff_padded_packed"] = padded_packed_max_diff()
    for tag, key in (("moh3", "train_ms_moh3_packed"), ("moh10", "train_ms_moh10_packed")):
        ratio, iqr = res[f"ratio_{key}"], res[f"ratio_{key}_iqr"]
        res[f"train_cost_over_token_ratio_{tag}"] = ratio / res[f"token_ratio_{tag}"]
        res[f"train_cost_over_token_ratio_{tag}_iqr"] = iqr / res[f"token_ratio_{tag}"]
    res["latency_ratio_b1_moh10"], res["latency_ratio_b1_moh10_iqr"] = (res["ratio_infer_ms_b1_moh10"],
                                                                        res["ratio_infer_ms_b1_moh10_iqr"])
    res["latency_ratio_b1_moh10_reg"], res["latency_ratio_b1_moh10_reg_iqr"] = (res["ratio_infer_ms_b1_moh10_reg"],
                                                                                res["ratio_infer_ms_b1_moh10_reg_iqr"])

    def ratio(key: str, note: str = "") -> str:
        return f"{res['ratio_' + key]:.2f}x ± {res['ratio_' + key + '_iqr'] / 2:.2f}{note}"

    rows = [("optimizer step, single H=30", "train_ms_single", "1.00x"),
            ("optimizer step, MoH{10,20,30} padded", "train_ms_moh3_padded", ratio("train_ms_moh3_padded")),
            ("optimizer step, MoH{10,20,30} pad-free", "train_ms_moh3_packed",
             ratio("train_ms_moh3_packed", " (tokens 2.0x)")),
            ("optimizer step, MoH{3..30} padded", "train_ms_moh10_padded", ratio("train_ms_moh10_padded")),
            ("optimizer step, MoH{3..30} pad-free", "train_ms_moh10_packed",
             ratio("train_ms_moh10_packed", " (tokens 5.5x)"))]
    for objective, tag in (("flow, 10 Euler steps", ""), ("regression", "_reg")):
        for name, b in (("b1", 1), ("beval", cfg.episodes_per_task)):
            rows.append((f"chunk latency B={b} {objective}, single", f"infer_ms_{name}_single{tag}", "1.00x"))
            rows.append((f"chunk latency B={b} {objective}, MoH{{3..30}}", f"infer_ms_{name}_moh10{tag}",
                         ratio(f"infer_ms_{name}_moh10{tag}")))
    print(f"| measurement (torch threads={args.threads}, train batch {B}, W={cfg.width}, depth {cfg.depth}; "
          f"median of {R} interleaved rounds) | ms | vs single (median ± half the IQR of the per-round ratios) |")
    print("| --- | --- | --- |")
    for name, key, shown in rows:
        print(f"| {name} | {res[key]:.2f} | {shown} |")
    print(f"| environment, control steps per second (no rendering) | {res['env_steps_per_s']:.0f} | |")
    print(f"| scripted expert demonstrations per second | {res['demos_per_s']:.1f} | |")
    print(f"\ntargets: pad-free step / (token ratio x single) = {res['train_cost_over_token_ratio_moh3']:.2f} "
          f"({{10,20,30}}), {res['train_cost_over_token_ratio_moh10']:.2f} ({{3..30}}) [<= 1.0]; "
          f"B=1 latency MoH{{3..30}} / single = {res['latency_ratio_b1_moh10']:.2f} (flow), "
          f"{res['latency_ratio_b1_moh10_reg']:.2f} (regression) [<= 1.2]; "
          f"env steps/s = {res['env_steps_per_s']:.0f} [>= 5000]; "
          f"padded vs pad-free max |diff| = {res['max_abs_diff_padded_packed']:.1e}")
    if args.json:
        print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
