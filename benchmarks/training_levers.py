"""Where a training step's time goes, and the levers that might shorten the 24,000-step recipe.

Not part of the reading order: a plain script for issue #26's levers, on the default model
(width 32, depth 2) and the toy's data shapes, one torch thread as the run uses. Every comparison
is interleaved (`bench_moh.interleaved_ms`) and reported as the median per-round ratio with its
interquartile range:

- the phases of one step of `training.train_policy` (the minibatch draw, the loss, backward,
  the gradient clip and AdamW) for H = 30, MoH {10, 20, 30} and MoH {3, ..., 30};
- a compiled step: `torch.compile` of the policy's loss (forward and backward graphs), against eager,
  each policy in a process of its own (the compiler has crashed here: that is reported as a row);
- batch size against steps: the time of a step at batch 128 and 256 against 64.

    python benchmarks/training_levers.py           # about five minutes; compiling takes most of it
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# a fresh compile cache, so that a compile here is never a stale cache's (before torch is imported)
_CACHE = tempfile.TemporaryDirectory(prefix="inductor-")
os.environ["TORCHINDUCTOR_CACHE_DIR"] = _CACHE.name

import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import toy_env  # noqa: E402
from bench_moh import MOH3, MOH10, SINGLE, interleaved_ms, make_policy, median_iqr  # noqa: E402
from flow import sample_tau  # noqa: E402

POLICIES = {"H=30": SINGLE, "MoH{10,20,30}": MOH3, "MoH{3..30}": MOH10}
M = 27_172  # training samples of the default run (200 demonstrations per task)


def step_parts(horizons, batch: int = 64, compiled: bool = False):
    """Functions that run the phases of one training step as train_policy does, for timing:
    'draw' (indices, noise, tau), 'step' (all of it) and the pieces of 'step'."""
    policy = make_policy(horizons).train()
    loss_fn = torch.compile(policy.loss) if compiled else policy.loss
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3, betas=(0.9, 0.95), weight_decay=1e-4)
    gen = torch.Generator().manual_seed(0)
    obs, chunks = torch.randn(M, toy_env.OBS_DIM), torch.randn(M, 30, toy_env.ACT_DIM)
    H = horizons[-1]

    def draw():
        idx = torch.randint(M, (batch,), generator=gen)
        noise = torch.randn((batch, H, toy_env.ACT_DIM), generator=gen)
        return obs[idx], chunks[idx, :H], noise, sample_tau(batch, gen)

    def forward():
        o, a, noise, tau = draw()
        return loss_fn(o, a, noise=noise, tau=tau)[0]

    def backward():
        opt.zero_grad(set_to_none=True)
        forward().backward()

    def step():
        backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()

    return {"draw": draw, "draw+forward": forward, "draw+forward+backward": backward, "step": step}


def compiled_row(name: str, rounds: int, inner: int) -> str:
    """One row: a compiled step against an eager one of the same policy, interleaved."""
    hs = POLICIES[name]
    eager, compiled = step_parts(hs)["step"], step_parts(hs, compiled=True)["step"]
    t0 = time.perf_counter()
    compiled()
    compile_s = time.perf_counter() - t0
    times = interleaved_ms({"eager": eager, "compiled": compiled}, rounds, inner)
    med, iqr = median_iqr([c / e for c, e in zip(times["compiled"], times["eager"])])
    return f"| {name} | {med:.2f} [{iqr:.2f}] | {compile_s:.0f} |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--inner", type=int, default=10, help="steps per timed call")
    parser.add_argument("--compiled-only", default="", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.compiled_only:
        print(compiled_row(args.compiled_only, args.rounds, args.inner))
        return
    print(f"torch {torch.__version__}, 1 thread; medians of {args.rounds} interleaved rounds of {args.inner} steps")

    print("\n| policy | draw | forward | backward | clip + AdamW | step (ms) |\n| --- | --- | --- | --- | --- | --- |")
    for name, hs in POLICIES.items():
        parts = step_parts(hs)
        ms = {k: median_iqr(v)[0] for k, v in interleaved_ms(parts, args.rounds, args.inner).items()}
        cells = [ms["draw"], ms["draw+forward"] - ms["draw"], ms["draw+forward+backward"] - ms["draw+forward"],
                 ms["step"] - ms["draw+forward+backward"], ms["step"]]
        print(f"| {name} | " + " | ".join(f"{c:.2f}" for c in cells) + " |", flush=True)

    print("\n| policy | compiled / eager step (median [IQR]) | compile time (s) |\n| --- | --- | --- |")
    for name in POLICIES:  # each in a process of its own: a crash in the compiler is a result, not the end
        proc = subprocess.run([sys.executable, __file__, "--compiled-only", name, "--rounds", str(args.rounds),
                               "--inner", str(args.inner)], capture_output=True, text=True)
        row = proc.stdout.strip().splitlines()[-1:] if proc.returncode == 0 else []
        print(row[0] if row else f"| {name} | the compiled step crashed (exit {proc.returncode}) | — |", flush=True)

    print("\n| policy | batch 128 / 64 | batch 256 / 64 |\n| --- | --- | --- |")
    for name, hs in POLICIES.items():
        steps = {b: step_parts(hs, batch=b)["step"] for b in (64, 128, 256)}
        times = interleaved_ms(steps, args.rounds, max(1, args.inner // 2))
        cells = [median_iqr([x / y for x, y in zip(times[b], times[64])]) for b in (128, 256)]
        print(f"| {name} | " + " | ".join(f"{m:.2f} [{q:.2f}]" for m, q in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
