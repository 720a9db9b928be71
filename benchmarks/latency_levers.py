"""Benchmark: where MoH's batch-1 latency goes, and what the levers not taken would give.

Not part of the reading order: a companion of `bench_moh.py` for one question, whether the
batch-1 latency of MoH {3, ..., 30} can come within 1.2x of the single horizon H = 30 on a CPU.
Every variant is timed interleaved with its baseline, as in `bench_moh.py`, and each ratio is a
median over rounds. It measures, at batch 1 and (unless a row says two) one torch thread:

- whole predictions (flow: 10 Euler steps; regression: one pass), eager as `policy.py` runs them,
  and with `MoHPolicy.mix` compiled by `torch.compile` (its compile time is the first call's);
- the transformer alone (`MoHPolicy.hidden`, the padded path, one Euler step), eager and
  compiled whole (fullgraph): what the extra copies cost once per-operation overhead is fused away;
- one attention call over the ten copies (30 queries, 32 keys, a key mask) against one copy;
- "pad for attention": the pad-free path with its per-copy attention calls replaced by one
  padded call (scatter to the (N, H) grid, attend, gather back), for prediction and training;
- "shared first block": in the first block every copy holds the same tokens, so their layer
  norm, queries, keys, values and attention scores are computed once on H tokens, each copy
  only masking its own keys; the later dense layers run on the sum(h) pad-free tokens;
- the floor: the single horizon at batch 5 and 6 (150 and 180 action tokens per pass, against
  MoH's 165 pad-free), at one and two threads, each beside MoH at batch 1. Any implementation of
  MoH {3, ..., 30} runs the dense layers on at least 165 tokens with at least the single
  horizon's operations, so its batch-1 ratio cannot fall far below the single horizon's
  batch-5 ratio.

    python benchmarks/latency_levers.py           # about a minute on 2 cores
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# A fresh compile cache (removed at exit), so that the compile times printed are a first run's.
_CACHE = tempfile.TemporaryDirectory(prefix="latency_levers_")
os.environ["TORCHINDUCTOR_CACHE_DIR"] = _CACHE.name

import torch  # noqa: E402
from torch.nn import functional as F  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_moh as bm  # noqa: E402  (puts the repository root on sys.path)

import toy_env  # noqa: E402
from moh import gate_softmax  # noqa: E402


def ratio(times: dict[str, list[float]], a: str, b: str) -> float:
    return bm.median_iqr([x / y for x, y in zip(times[a], times[b])])[0]


def max_diff(xs, ys) -> float:
    return max((x - y).abs().max().item() for x, y in zip(xs, ys))


def key_mask_of(policy) -> torch.Tensor:
    """Bool (N, C+H): the keys each horizon copy attends to (its context, then its valid steps)."""
    ctx = torch.ones(len(policy.horizons), policy.config.context_tokens, dtype=torch.bool)
    return torch.cat([ctx, policy.mask], dim=1)


def padded_attention(block, a, kv, grid, key_mask):
    """`Block.packed` with one attention call: the packed tokens' q, k, v scattered to the
    (B*N, H) padded grid, attended under the key mask (N, C+H), gathered back."""
    q, k, v = block._qkv(a)
    B, heads, _, d = q.shape
    N, H = key_mask.shape[0], key_mask.shape[1] - kv[0].shape[2]

    def pad(t):
        z = t.new_zeros(B, heads, N * H, d).index_copy(2, grid, t)
        return z.view(B, heads, N, H, d).transpose(1, 2).reshape(B * N, heads, H, d)

    ck, cv = (c.repeat_interleave(N, dim=0) for c in kv)
    y = F.scaled_dot_product_attention(pad(q), torch.cat([ck, pad(k)], 2), torch.cat([cv, pad(v)], 2),
                                       attn_mask=key_mask.repeat(B, 1)[:, None, None, :])
    y = y.view(B, N, heads, H, d).transpose(1, 2).reshape(B, heads, N * H, d).index_select(2, grid)
    return block._finish(a, y)


def with_padded_attention(policy):
    """Patch `policy`'s blocks to run `padded_attention` on the pad-free path."""
    key_mask = key_mask_of(policy)
    for block in policy.blocks:
        block.packed = (lambda a, kv, horizons, block=block:
                        padded_attention(block, a, kv, policy.grid_index, key_mask))
    return policy


class SharedFirstBlock:
    """`MoHPolicy.mix` for the "shared first block" lever (eval only, gate fusion)."""

    def __init__(self, policy):
        self.p, (self.N, self.H) = policy, policy.mask.shape
        key = key_mask_of(policy)
        self.key_bias = torch.zeros(key.shape).masked_fill(~key, float("-inf"))  # (N, C+H)
        self.grid = policy.grid_index  # packed token -> slot of the (N, H) grid
        self.slot = torch.zeros(self.N * self.H, dtype=torch.long)  # grid slot -> packed token (pads: 0)
        self.slot[self.grid] = torch.arange(len(self.grid))

    def attend(self, q, k, v, ctx):
        """q, k, v (B, N or 1, heads, H, d); ctx the block's context (k, v) -> packed (B, sum h, W)."""
        B, heads, d = ctx[0].shape[0], q.shape[2], q.shape[-1]
        k = torch.cat([ctx[0][:, None].expand(-1, k.shape[1], -1, -1, -1), k], 3)
        v = torch.cat([ctx[1][:, None].expand(-1, v.shape[1], -1, -1, -1), v], 3)
        s = (q @ k.transpose(-1, -2)) * d ** -0.5 + self.key_bias[None, :, None, None, :]
        y = s.softmax(-1) @ v  # (B, N, heads, H, d)
        return y.transpose(2, 3).reshape(B, self.N * self.H, heads * d).index_select(1, self.grid)

    def mix(self, kvs, tokens, execution=None, padded=None):
        """As `MoHPolicy.mix` (whose arguments `predict` passes; execution and padded are unused)."""
        p, N, H = self.p, self.N, self.H
        B, W = tokens.shape[0], tokens.shape[2]
        x = tokens[:, self.grid % H]  # the pad-free copies (B, sum h, W)
        for i, (block, ctx) in enumerate(zip(p.blocks, kvs)):
            q, k, v = block._qkv(tokens if i == 0 else x)
            if i == 0:  # one copy's q, k, v serve all: (B, 1, heads, H, d)
                q, k, v = (t[:, None] for t in (q, k, v))
            else:  # pad-free -> the (N, H) grid
                q, k, v = (t.index_select(2, self.slot).view(B, -1, N, H, W // block.heads).transpose(1, 2)
                           for t in (q, k, v))
            x = x + block.proj(self.attend(q, k, v, ctx))
            x = x + block.mlp(block.ln2(x))
        z = p.ln_f(x)
        out = torch.cat([p.action_out(z), p.gate.logit(z)], -1)  # (B, sum h, D + 1)
        grid = out.new_zeros(B, N * H, out.shape[-1]).index_copy(1, self.grid, out).view(B, N, H, -1)
        return grid[..., :-1], gate_softmax(grid[..., -1], p.horizons)


def shared_first_block(policy):
    policy.mix = SharedFirstBlock(policy.eval()).mix
    return policy


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="MoH batch-1 latency: where it goes, levers not taken")
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds per comparison")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    torch.set_num_threads(1)
    R, res, rows = args.rounds, {}, []

    # 1. Whole predictions, eager and with mix() compiled.
    for objective, inner in (("flow", 5), ("regression", 20)):
        fns, compile_s, diffs = {}, {}, []
        for name, hs in (("single", bm.SINGLE), ("moh", bm.MOH10)):
            eager = bm.make_policy(hs, objective).eval()
            compiled = bm.make_policy(hs, objective).eval()
            compiled.mix = torch.compile(compiled.mix, dynamic=False)
            fns[f"{name} eager"], fns[f"{name} compiled"] = bm.prediction_of(eager), bm.prediction_of(compiled)
            t0 = time.perf_counter()
            out = fns[f"{name} compiled"]()
            compile_s[name] = time.perf_counter() - t0
            diffs.append(max_diff(fns[f"{name} eager"](), out))
        t = bm.interleaved_ms(fns, R, inner)
        for mode in ("eager", "compiled"):
            r = ratio(t, f"moh {mode}", f"single {mode}")
            res[f"{objective}_{mode}_ratio"] = r
            rows.append((f"B=1 {objective} prediction, {mode}" + (" (`mix` compiled)" if mode == "compiled" else ""),
                         f"{bm.median_iqr(t[f'single {mode}'])[0]:.2f} ms", f"{bm.median_iqr(t[f'moh {mode}'])[0]:.2f} ms",
                         f"{r:.2f}x"))
        res[f"{objective}_budget_ms"] = 0.2 * bm.median_iqr(t["single eager"])[0]
        print(f"{objective}: compile + first call {compile_s['single']:.1f} s (H=30), {compile_s['moh']:.1f} s "
              f"(MoH{{3..30}}); compiled vs eager max |diff| {max(diffs):.1e}", flush=True)

    # 2. The transformer alone, one Euler step, eager and compiled whole.
    fns = {}
    with torch.no_grad():
        for name, hs in (("single", bm.SINGLE), ("moh", bm.MOH10)):
            p = bm.make_policy(hs, "flow", execution="padded").eval()
            kvs = p.encode(torch.randn(1, toy_env.OBS_DIM))
            padded = p.padded_context(kvs)
            tokens = p.flow_tokens(torch.randn(1, 30, toy_env.ACT_DIM), torch.full((1,), 0.5))
            core = torch.compile(lambda kvs, tokens, padded, p=p: p.hidden(kvs, tokens, "padded", padded),
                                 fullgraph=True, dynamic=False)
            core(kvs, tokens, padded)
            fns[f"{name} eager"] = lambda p=p, kvs=kvs, tokens=tokens, padded=padded: p.hidden(kvs, tokens, "padded", padded)
            fns[f"{name} compiled"] = lambda core=core, kvs=kvs, tokens=tokens, padded=padded: core(kvs, tokens, padded)
        t = bm.interleaved_ms(fns, R, inner=50)
    for mode in ("eager", "compiled"):
        s, m = (1000 * bm.median_iqr(t[f"{n} {mode}"])[0] for n in ("single", "moh"))
        res[f"core_extra_us_{mode}"] = m - s
        rows.append((f"transformer, one Euler step, {mode}", f"{s:.0f} µs", f"{m:.0f} µs (+{m - s:.0f})",
                     f"{ratio(t, f'moh {mode}', f'single {mode}'):.2f}x"))

    # 3. One attention call: ten masked copies against one.
    N, H, C, heads, d = len(bm.MOH10), 30, 2, 4, 8
    g = torch.Generator().manual_seed(3)
    q, k, v = (torch.randn(N, heads, n, d, generator=g) for n in (H, C + H, C + H))
    mask = torch.cat([torch.ones(N, C, dtype=torch.bool),
                      torch.arange(H)[None] < torch.tensor(bm.MOH10)[:, None]], 1)[:, None, None, :]
    t = bm.interleaved_ms({"single": lambda: F.scaled_dot_product_attention(q[-1:], k[-1:], v[-1:]),
                           "moh": lambda: F.scaled_dot_product_attention(q, k, v, attn_mask=mask)}, R, inner=200)
    s, m = (1000 * bm.median_iqr(t[n])[0] for n in ("single", "moh"))
    res["attention_extra_us"] = m - s
    rows.append(("one attention call", f"{s:.0f} µs", f"{m:.0f} µs (+{m - s:.0f})", f"{ratio(t, 'moh', 'single'):.2f}x"))

    # 4. Pad for attention: prediction at batch 1 and training at batch 64.
    plain, patched = bm.make_policy(bm.MOH10, execution="packed"), with_padded_attention(
        bm.make_policy(bm.MOH10, execution="packed"))
    obs, noise = torch.randn(16, toy_env.OBS_DIM, generator=g), torch.randn(16, H, toy_env.ACT_DIM, generator=g)
    diff = max_diff(plain.predict(obs, noise=noise), patched.predict(obs, noise=noise))
    t = bm.interleaved_ms({"single": bm.prediction_of(bm.make_policy(bm.SINGLE)),
                           "padded": bm.prediction_of(bm.make_policy(bm.MOH10, execution="padded")),
                           "pad-free": bm.prediction_of(plain), "patched": bm.prediction_of(patched)}, R, inner=5)
    rows.append(("B=1 flow prediction: padded / pad-free / pad-free with one padded attention call",
                 f"{bm.median_iqr(t['single'])[0]:.2f} ms",
                 " / ".join(f"{bm.median_iqr(t[n])[0]:.2f}" for n in ("padded", "pad-free", "patched")) + " ms",
                 " / ".join(f"{ratio(t, n, 'single'):.2f}x" for n in ("padded", "pad-free", "patched"))))
    fns = {"single": bm.train_step_of(bm.make_policy(bm.SINGLE, execution="packed"))}
    for tag, hs in (("{10,20,30}", bm.MOH3), ("{3..30}", bm.MOH10)):
        fns[f"{tag} pad-free"] = bm.train_step_of(bm.make_policy(hs, execution="packed"))
        fns[f"{tag} patched"] = bm.train_step_of(with_padded_attention(bm.make_policy(hs, execution="packed")))
    t = bm.interleaved_ms(fns, max(3, R // 2), inner=3)
    for tag in ("{10,20,30}", "{3..30}"):
        rows.append((f"optimizer step (batch 64) MoH{tag}: pad-free / with one padded attention call",
                     f"{bm.median_iqr(t['single'])[0]:.1f} ms",
                     f"{bm.median_iqr(t[f'{tag} pad-free'])[0]:.1f} / {bm.median_iqr(t[f'{tag} patched'])[0]:.1f} ms",
                     f"{ratio(t, f'{tag} pad-free', 'single'):.2f}x / {ratio(t, f'{tag} patched', 'single'):.2f}x"))

    # 5. The shared first block, at batch 1.
    ref = bm.make_policy(bm.MOH10, execution="padded").eval()
    fast = shared_first_block(bm.make_policy(bm.MOH10, execution="padded"))
    shared_diff = max_diff(ref.predict(obs, noise=noise), fast.predict(obs, noise=noise))
    for objective, inner in (("flow", 5), ("regression", 20)):
        t = bm.interleaved_ms({n: bm.prediction_of(p) for n, p in (
            ("single", bm.make_policy(bm.SINGLE, objective)), ("padded", bm.make_policy(bm.MOH10, objective)),
            ("shared", shared_first_block(bm.make_policy(bm.MOH10, objective))))}, R, inner)
        rows.append((f"B=1 {objective} prediction: padded / shared first block", f"{bm.median_iqr(t['single'])[0]:.2f} ms",
                     " / ".join(f"{bm.median_iqr(t[n])[0]:.2f}" for n in ("padded", "shared")) + " ms",
                     " / ".join(f"{ratio(t, n, 'single'):.2f}x" for n in ("padded", "shared"))))

    # 6. The floor: the single horizon at batch 5 and 6 against batch 1; MoH at batch 1 beside.
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for objective, inner in (("flow", 5), ("regression", 20)):
            fns = {f"B={b}": bm.prediction(bm.SINGLE, objective, b) for b in (1, 5, 6)}
            fns["moh"] = bm.prediction(bm.MOH10, objective, 1)
            t = bm.interleaved_ms(fns, R, inner)
            res[f"floor_{objective}_{threads}"] = ratio(t, "B=5", "B=1")
            rows.append((f"{threads} thread{'s' * (threads > 1)}, {objective}: H=30 at B=5 / B=6; MoH at B=1",
                         f"{bm.median_iqr(t['B=1'])[0]:.2f} ms at B=1",
                         f"{bm.median_iqr(t['moh'])[0]:.2f} ms",
                         f"{ratio(t, 'B=5', 'B=1'):.2f}x / {ratio(t, 'B=6', 'B=1'):.2f}x; {ratio(t, 'moh', 'B=1'):.2f}x"))
    torch.set_num_threads(1)

    print(f"\n| measurement (one torch thread unless the row says two, median of {R} interleaved rounds) | H=30 | MoH{{3..30}} | ratio |")
    print("| --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print(f"\nbudget at 1.2x: {res['flow_budget_ms']:.2f} ms of extra time per flow prediction, "
          f"{100 * res['flow_budget_ms']:.0f} µs per Euler step; the transformer's extra per Euler step is "
          f"{res['core_extra_us_eager']:.0f} µs eager, {res['core_extra_us_compiled']:.0f} µs compiled, "
          f"of which attention {2 * res['attention_extra_us']:.0f} µs (two blocks); "
          f"pad-for-attention vs pad-free max |diff| {diff:.1e}; shared first block vs padded {shared_diff:.1e}")
    return res


if __name__ == "__main__":
    main()
