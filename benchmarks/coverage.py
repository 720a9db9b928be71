"""Does `paired.paired_difference`'s 95% interval cover the true difference 95% of the time?

Reading order: beside `paired.py`, whose interval this checks by simulation. A crossed design,
training seeds x shared episodes, with the paired difference of one seed on one episode

    d[s, e] = mu + u_s + v_e + w_se          (Gaussian), or
    d[s, e] = y_A[s, e] - y_B[s, e]          (logistic-binary: y_P ~ Bernoulli(sigmoid(logit_P[s, e])),
                                              logit_P = alpha_P + u_P,s + v_e + v_P,e)

in three regimes (seed-, episode- and interaction-dominated), at S = 3, 5, 20 seeds and E episodes,
each simulated `reps` times under several RNG seeds. The true difference of a binary design is
the population mean of p_A - p_B, computed once by Monte Carlo on a million draws.

    python benchmarks/coverage.py                 # 10,000 replications a cell, about a minute
    python benchmarks/coverage.py --reps 1000     # quicker

Prints one table: the coverage of the interval `paired.py` uses (t with S - 1 df) beside the
Welch-Satterthwaite interval it used before (the column that motivated the change) and the
normal (z) one.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evidence import paired  # noqa: E402

# (sd of the seed effect, of the episode effect, of the interaction) per regime; for the binary
# designs they are the sds on the logit scale of the policy-specific seed and episode effects,
# the interaction being the Bernoulli noise itself.
REGIMES = {"seed-dominated": (1.0, 0.05, 0.05), "episode-dominated": (0.02, 1.0, 0.05),
           "interaction-dominated": (0.02, 0.02, 1.0)}


def draw_differences(outcome: str, regime: str, S: int, E: int, rng: np.random.Generator) -> np.ndarray:
    """One simulated table d (S, E) of paired differences."""
    su, sv, sw = REGIMES[regime]
    if outcome == "gaussian":
        return (0.1 + rng.normal(0, su, (S, 1)) + rng.normal(0, sv, (1, E)) + rng.normal(0, sw, (S, E)))
    shared = rng.normal(0, 1.0, (1, E))  # episode difficulty, the same for both policies
    y = []
    for alpha in (0.6, 0.2):  # policy A's and policy B's baseline logit
        logit = alpha + rng.normal(0, su, (S, 1)) + shared + rng.normal(0, sv, (1, E))
        y.append(rng.random((S, E)) < 1 / (1 + np.exp(-logit)))
    return y[0].astype(float) - y[1].astype(float)


def true_difference(outcome: str, regime: str) -> float:
    if outcome == "gaussian":
        return 0.1
    rng = np.random.default_rng(12345)
    su, sv, _ = REGIMES[regime]
    n = 1_000_000
    shared = rng.normal(0, 1.0, n)
    p = [1 / (1 + np.exp(-(alpha + rng.normal(0, su, n) + shared + rng.normal(0, sv, n)))) for alpha in (0.6, 0.2)]
    return float(np.mean(p[0] - p[1]))


def welch_interval(d: np.ndarray) -> tuple[float, float]:
    """The interval paired.py used until 2026-12-15: the same variance, Welch-Satterthwaite df."""
    S, E = d.shape
    parts = [(d.mean(axis=0).var(ddof=1) / E, E - 1)] + ([(d.mean(axis=1).var(ddof=1) / S, S - 1)] if S > 1 else [])
    var = sum(v for v, _ in parts)
    df = var**2 / sum(v**2 / k for v, k in parts if v > 0)
    half = paired.t_quantile(0.975, round(df, 1)) * math.sqrt(var)
    return d.mean() - half, d.mean() + half


def normal_interval(d: np.ndarray) -> tuple[float, float]:
    _, var, _ = paired.interval_parts(d)
    return d.mean() - 1.96 * math.sqrt(var), d.mean() + 1.96 * math.sqrt(var)


def module_interval(d: np.ndarray) -> tuple[float, float]:
    mean, var, df = paired.interval_parts(d)
    half = paired.t_quantile(0.975, df) * math.sqrt(var)
    return mean - half, mean + half


METHODS = {"paired.py (t, S - 1 df)": module_interval, "Welch-Satterthwaite df": welch_interval,
           "normal (z)": normal_interval}


def coverage(outcome: str, regime: str, S: int, E: int, reps: int, rng_seeds=range(10), methods=METHODS
             ) -> dict[str, float]:
    """The fraction of replications (pooled over the RNG seeds) whose interval holds the truth."""
    truth = true_difference(outcome, regime)
    hits = {name: 0 for name in methods}
    for rng_seed in rng_seeds:
        rng = np.random.default_rng(rng_seed)
        for _ in range(reps):
            d = draw_differences(outcome, regime, S, E, rng)
            for name, method in methods.items():
                lo, hi = method(d)
                hits[name] += lo <= truth <= hi
    return {name: h / (reps * len(rng_seeds)) for name, h in hits.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=1000, help="replications per RNG seed (10 seeds a cell)")
    parser.add_argument("--episodes", type=int, default=100, help="E, episodes per seed")
    args = parser.parse_args(argv)
    print("| outcome | regime | seeds | " + " | ".join(METHODS) + " |\n" + "| --- " * (3 + len(METHODS)) + "|")
    for outcome in ("gaussian", "binary"):
        for regime in REGIMES:
            for S in (3, 5, 20):
                cov = coverage(outcome, regime, S, args.episodes, args.reps)
                print(f"| {outcome} | {regime} | {S} | " + " | ".join(f"{100 * c:.1f}" for c in cov.values()) + " |",
                      flush=True)
    print(f"\n{args.reps * 10} replications a cell (10 RNG seeds of {args.reps}), {args.episodes} episodes a seed.")


if __name__ == "__main__":
    main()
