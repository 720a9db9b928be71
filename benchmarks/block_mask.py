"""Benchmark: MoH's horizon copies in one attention call with a block mask, against one call per copy.

Not part of the reading order: a plain script for one lever of the training step's cost
(docs/performance.md, "Levers for the training recipe"). `policy.Block.packed` attends each
horizon copy to the context and to its own tokens, one `scaled_dot_product_attention` call per
copy. The alternative computes every copy at once: the queries of all sum(h) tokens against the
context and all sum(h) tokens, with a boolean mask that keeps each copy to itself. It is the same
function (checked here to float precision before timing) for more arithmetic (sum(h) * (C + sum(h))
scores instead of sum over h of h * (C + h)) in one call instead of N. Timed: a forward and
backward pass of one block on the default width, interleaved (A, B, A, B, ...) after a warm-up,
the ratio taken within each round; the token floor is a single horizon H = 30's pass.

    python benchmarks/block_mask.py
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from moh import horizons_from_stride  # noqa: E402
from policy import Block  # noqa: E402


def block_masked(block: Block, a: torch.Tensor, kv, horizons: tuple[int, ...]) -> torch.Tensor:
    """`Block.packed` in one attention call: a (B, sum(h), W) against the context and every token,
    each copy's queries masked to the context and their own copy."""
    q, k, v = block._qkv(a)
    C, T = kv[0].shape[2], q.shape[2]
    copy = torch.repeat_interleave(torch.arange(len(horizons)), torch.tensor(horizons))  # (T,) copy of each token
    mask = torch.cat([torch.ones(T, C, dtype=torch.bool), copy[:, None] == copy[None, :]], dim=1)  # (T, C + T)
    y = F.scaled_dot_product_attention(q, torch.cat([kv[0], k], dim=2), torch.cat([kv[1], v], dim=2), attn_mask=mask)
    return block._finish(a, y)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--inner", type=int, default=10)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--width", type=int, default=32)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    block, heads, C = Block(args.width, 4), 4, 2
    d = args.width // heads
    kv = tuple(torch.randn(args.batch, heads, C, d) for _ in range(2))
    sets = {"H=30": (30,), "MoH{10,20,30}": (10, 20, 30), "MoH{3..30}": horizons_from_stride(30, 3)}
    inputs = {name: torch.randn(args.batch, sum(hs), args.width, requires_grad=True) for name, hs in sets.items()}
    for name, hs in sets.items():  # the same function, before anything is timed
        a = inputs[name]
        err = (block.packed(a, kv, hs) - block_masked(block, a, kv, hs)).abs().max().item()
        if not err < 1e-5:
            raise SystemExit(f"error: {name}: the block-masked call differs from the per-copy calls by {err}")

    def step(fn, name):
        def run():
            block.zero_grad(set_to_none=True)
            fn(block, inputs[name], kv, sets[name]).square().mean().backward()
        return run

    fns = {"floor": step(Block.packed, "H=30")}
    for name in ("MoH{10,20,30}", "MoH{3..30}"):
        fns[f"{name} per copy"] = step(Block.packed, name)
        fns[f"{name} block mask"] = step(block_masked, name)
    for fn in fns.values():
        fn()
    ms = {k: [] for k in fns}
    for _ in range(args.rounds):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(args.inner):
                fn()
            ms[key].append(1e3 * (time.perf_counter() - t0) / args.inner)

    def ratio(a: str, b: str) -> str:
        r = sorted(x / y for x, y in zip(ms[a], ms[b]))
        q = statistics.quantiles(r, n=4)
        return f"{statistics.median(r):.2f} [{q[2] - q[0]:.2f}]"

    print(f"torch {torch.__version__}, 1 thread, batch {args.batch}, width {args.width}; one block's forward and "
          f"backward; medians of {args.rounds} interleaved rounds of {args.inner} (IQR in brackets)\n")
    print("| set | tokens | per copy (ms) | block mask (ms) | block mask / per copy | per copy / H=30 | block mask / H=30 |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in ("MoH{10,20,30}", "MoH{3..30}"):
        per, one = f"{name} per copy", f"{name} block mask"
        print(f"| {name} | {sum(sets[name])} | {statistics.median(ms[per]):.2f} | {statistics.median(ms[one]):.2f} | "
              f"{ratio(one, per)} | {ratio(per, 'floor')} | {ratio(one, 'floor')} |")
    print(f"\nH=30 alone: {statistics.median(ms['floor']):.2f} ms (30 tokens, the token floor's unit)")


if __name__ == "__main__":
    main()
