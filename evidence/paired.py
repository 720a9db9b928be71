"""Paired comparisons of two policies evaluated on the same episodes: the difference and its 95% interval.

Reading order: the statistics of `evidence/`, read with `tables.py`; nothing here is the method.
Every policy of a run is evaluated on the same episode seeds (the same for every training seed),
so two policies are compared episode by episode: d[s, e] = a[s, e] - b[s, e] of their outcomes
(0 or 1) on training seed s and episode e, which varies far less than either rate.

The interval: Var(d..) ~= var_s(d_s.) / S + var_e(d_.e) / E (each with the n - 1 divisor), the
sum of the seed and the episode term, which counts their interaction twice and so errs wide; then
d.. +- t * sqrt(Var) with Student's t at S - 1 degrees of freedom (E - 1 if fewer). It keeps 95 %
coverage in every crossed design simulated (`benchmarks/coverage.py`; why not Welch's df:
docs/decisions.md). With one training seed the seed term is left out and the interval covers the
episodes only. For the average over tasks the unit is (seed, episode index). Agreement on every
one of n pairs gives +- 3 / n (the rule of three); every interval is clipped to [-1, 1].

Verdicts read an interval against the margin delta fixed before the decisive runs (MARGIN):
"held", "not held", "level" (inside (-delta, +delta)) or "undecided" (`verdict`).

Shapes: S training seeds, E episodes, T tasks.
"""

from __future__ import annotations

import functools
import math

import numpy as np

MARGIN = 0.02
"""delta: two success rates within 2 points of each other are "level" (fixed 2026-12-15, docs/decisions.md)."""


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # the interval holds p; at p = 0 or 1 rounding can leave its end a hair inside (100 of 100: 1 - 1e-16)
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def _t_mass(t: float, df: float) -> float:
    """P(0 < T < |t|) for Student's t with df > 0 degrees of freedom, by Simpson's rule on the
    density in u = atan(x), which keeps the range finite."""
    df = min(df, 1e6)  # beyond, t is the normal to 1e-6 (and lgamma's differences lose digits)
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    u = np.linspace(0.0, math.atan(abs(t)), 2001)
    x = np.tan(u)
    f = np.exp(log_c - (df + 1) / 2 * np.log1p(x * x / df)) * (1 + x * x)  # density times dx/du
    h = u[1] - u[0]
    return float(h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum()))


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with df > 0 degrees of freedom (to about 1e-9)."""
    if not df > 0:
        raise ValueError(f"df: expected a number > 0, got {df}")
    if math.isnan(t):
        raise ValueError("t: expected a number, got nan")
    return 0.5 + _t_mass(t, df) if t >= 0 else 0.5 - _t_mass(t, df)


@functools.lru_cache(maxsize=None)
def t_quantile(p: float, df: float) -> float:
    """The p-quantile (p in (0.5, 1)) of Student's t with df > 0 degrees of freedom, by bisection on
    its CDF (accurate to about 1e-6 for p <= 0.999)."""
    if not 0.5 < p < 1:
        raise ValueError(f"p: expected a probability in (0.5, 1), got {p}")
    if not df > 0:
        raise ValueError(f"df: expected a number > 0, got {df}")
    lo, hi = 0.0, 1.0
    while _t_mass(hi, df) < p - 0.5:
        hi *= 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_mass(mid, df) < p - 0.5 else (lo, mid)
    return (lo + hi) / 2


def half_width_over_seeds(values, axis: int = 0):
    """The 95% half-width of the mean of `values` along `axis` (one entry per training seed):
    Student's t on S - 1 df times the standard error; None for fewer than two seeds."""
    v = np.asarray(values, dtype=float)
    if v.shape[axis] < 2:
        return None
    return t_quantile(0.975, v.shape[axis] - 1) * v.std(axis=axis, ddof=1) / np.sqrt(v.shape[axis])


def chi2_quantile(p: float, df: int) -> float:
    """The p-quantile of the chi-square distribution with df degrees of freedom, by bisection on
    its CDF (the regularized lower incomplete gamma function, summed as its power series)."""
    if not 0 < p < 1 or not df > 0:
        raise ValueError(f"p, df: expected p in (0, 1) and df > 0, got {p}, {df}")
    k = df / 2

    def cdf(x: float) -> float:
        y, term, n = x / 2, 1 / k, 0
        total = term
        while term > total * 1e-13:
            n += 1
            term *= y / (k + n)
            total += term
        return total * math.exp(-y + k * math.log(y) - math.lgamma(k))

    lo, hi = 1e-12, max(1.0, 4.0 * df)
    while cdf(hi) < p:
        hi *= 2
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return (lo + hi) / 2


def interval_parts(d) -> tuple[float, float, int]:
    """The mean of d (S, E), its variance estimate (see the module docstring) and the degrees of
    freedom of its t: S - 1 (at most E - 1) with several seeds, E - 1 with one."""
    d = np.asarray(d, dtype=np.float64)
    S, E = d.shape
    var = d.mean(axis=0).var(ddof=1) / E  # episodes
    if S > 1:
        var += d.mean(axis=1).var(ddof=1) / S  # training seeds
    return float(d.mean()), float(var), min(S - 1, E - 1) if S > 1 else E - 1


def paired_difference(a, b, confidence: float = 0.95) -> tuple[float, tuple[float, float]]:
    """Mean of a - b and its 95% interval (see the module docstring), or its interval at another
    two-sided `confidence` in (0, 1) (the family's step-down reads some at 98.3 % or 97.5 %).

    a, b: outcomes (S, E) or (S, E, T) of two policies on the same episodes, one row per training
    seed (a 1-D array is one seed). With T tasks, the difference is averaged over them first.
    """
    if not 0 < confidence < 1:
        raise ValueError(f"confidence: expected a probability in (0, 1), got {confidence}")
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"a, b: expected the same shape (seeds, episodes[, tasks]), got {a.shape} and {b.shape}")
    if a.ndim == 1:
        a, b = a[None], b[None]
    if a.ndim not in (2, 3) or a.shape[0] < 1 or a.shape[1] < 2:
        raise ValueError(f"a: expected shape (seeds >= 1, episodes >= 2[, tasks]), got {a.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("a, b: expected finite outcomes")
    d, pairs = a - b, a.size
    if d.ndim == 3:
        d = d.mean(axis=2)  # (S, E): the difference averaged over tasks
    mean, var, df = interval_parts(d)
    # every pair alike: no variance to scale, so the rule of three bounds the unseen discordant pairs
    half = t_quantile((1 + confidence) / 2, df) * math.sqrt(var) if var > 0 else 3.0 / pairs
    return mean, (max(-1.0, mean - half), min(1.0, mean + half))  # a difference of rates lies in [-1, 1]


VERDICTS = ("held", "not held", "level", "undecided")


def verdict(ci: tuple[float, float], claim_sign: int = 1, kind: str = "superior", margin: float = MARGIN) -> str:
    """A claim about a - b read off its 95% interval, with claim_sign +1 if the claim says a > b
    (or a not below b), -1 if a < b; `margin` is delta.

    - "superior" (a beats b): "held" if the interval lies on the claimed side of zero, "not held"
      if on the other side, "level" if it lies inside (-delta, +delta), else "undecided";
    - "non-inferior" (a is not below b by more than delta): "held" if its lower end is above
      -delta, "not held" if its upper end is below -delta, else "undecided";
    - "level" (a and b are equal within delta): "held" if the interval lies inside (-delta, +delta),
      "not held" if it lies wholly outside it, else "undecided".
    """
    lo, hi = sorted((ci[0] * claim_sign, ci[1] * claim_sign))
    inside, outside = -margin < lo and hi < margin, lo > margin or hi < -margin
    if kind == "superior":
        return "held" if lo > 0 else "not held" if hi < 0 else "level" if inside else "undecided"
    if kind == "non-inferior":
        return "held" if lo > -margin else "not held" if hi < -margin else "undecided"
    if kind == "level":
        return "held" if inside else "not held" if outside else "undecided"
    raise ValueError(f"kind: expected 'superior', 'non-inferior' or 'level', got {kind!r}")


# ---------------------------------------------------------------------------------------
# Comparisons of the runs of a results.json
# ---------------------------------------------------------------------------------------


CEILING = 0.95
"""A task on which every policy of a comparison succeeds at least this often (or at most 1 - it)
is at a ceiling (a floor): there a difference has no room to show, and "level" says nothing."""


def ceiling_note() -> str:
    """What the ‡ on a comparison at a ceiling means, as every table's footnote says it."""
    return (f"‡ both policies at ≥ {100 * CEILING:.0f} % (or both ≤ {100 - 100 * CEILING:.0f} %) success on this task: "
            "a ceiling, where a difference has no room to show.")


def at_ceiling(runs: list[dict], names, task: str) -> bool:
    """Whether every policy of `names` has a mean success (over its training seeds) of at least
    CEILING, or every one at most 1 - CEILING, on `task` ("average": the average over tasks)."""
    rates = []
    for name in names:
        mine = [r["avg_success"] if task == "average" else r["success"][task] for r in runs if r["name"] == name]
        if not mine:
            raise ValueError(f"names: no run called {name!r}")
        rates.append(float(np.mean(mine)))
    return all(x >= CEILING for x in rates) or all(x <= 1 - CEILING for x in rates)


def outcomes(runs: list[dict], name: str, tasks: list[str]) -> tuple[list[int], np.ndarray]:
    """The training seeds of the runs called `name` and their outcomes (S, E, T), seeds in order."""
    chosen = sorted((r for r in runs if r["name"] == name), key=lambda r: r["seed"])
    if not chosen:
        raise ValueError(f"name: no run called {name!r}")
    return [r["seed"] for r in chosen], np.array([[r["outcomes"][t] for t in tasks] for r in chosen]).transpose(0, 2, 1)


def compare(runs: list[dict], a: str, b: str, tasks: list[str], only: list[str] | None = None) -> list[dict]:
    """The paired differences of success (a - b) on each task and on their average, as records
    {"a", "b", "task", "diff", "ci95", "seeds", "episodes_per_task"}; `only` keeps some of them."""
    seeds_a, oa = outcomes(runs, a, tasks)
    seeds_b, ob = outcomes(runs, b, tasks)
    if seeds_a != seeds_b or oa.shape != ob.shape:
        raise ValueError(f"runs: {a!r} and {b!r} were not evaluated on the same seeds and episodes")
    out = []
    for i, task in enumerate([*tasks, "average"]):
        if only is not None and task not in only:
            continue
        diff, ci = paired_difference(oa, ob) if task == "average" else paired_difference(oa[..., i], ob[..., i])
        out.append({"a": a, "b": b, "task": task, "diff": diff, "ci95": [ci[0], ci[1]], "seeds": len(seeds_a),
                    "episodes_per_task": oa.shape[1]})
    return out


def best_against_worst(runs: list[dict], names: list[str], tasks: list[str]) -> list[dict]:
    """On each task (and on the average), the best of `names` against the worst, by mean success."""
    out = []
    for task in [*tasks, "average"]:
        score = {n: np.mean([r["avg_success"] if task == "average" else r["success"][task]
                             for r in runs if r["name"] == n]) for n in names}
        ranked = sorted(names, key=lambda n: -score[n])
        out += compare(runs, ranked[0], ranked[-1], tasks, only=[task])
    return out


def variance_components(d) -> tuple[float, float, float]:
    """(sigma_u^2, sigma_v^2, sigma_w^2) of the two-way table d (S >= 2, E) by the usual mean
    squares: sigma_w^2 the residual mean square, sigma_u^2 = (MS_seeds - sigma_w^2) / E and
    sigma_v^2 = (MS_episodes - sigma_w^2) / S, each at least 0."""
    S, E = np.shape(d)
    ms_seeds, ms_episodes, ms_w = mean_squares(d)
    return max(0.0, (ms_seeds - ms_w) / E), max(0.0, (ms_episodes - ms_w) / S), ms_w


def mean_squares(d) -> tuple[float, float, float]:
    """(MS_seeds, MS_episodes, MS_residual) of the two-way table d (S >= 2, E)."""
    d = np.asarray(d, dtype=np.float64)
    S, E = d.shape
    row, col = d.mean(axis=1, keepdims=True), d.mean(axis=0, keepdims=True)
    ms_w = float(((d - row - col + d.mean()) ** 2).sum() / ((S - 1) * (E - 1)))
    return float(E * row.var(ddof=1)), float(S * col.var(ddof=1)), ms_w


def plan_for_half_width(a, b, target: float = 0.02, max_seeds: int = 100, episode_factors=(1, 2, 4, 8),
                        seed_scale: float = 1.0, confidence: float = 0.95) -> tuple[int, int] | None:
    """(training seeds, episodes per task) that would bring the 95% half-width of mean(a - b) to
    `target`: the fewest seeds at the fewest episodes (the measured count times 1, 2, 4 or 8).

    The variance components come from this run (`variance_components`, S >= 2 seeds); at S'
    seeds and E' episodes the estimator of this module then has the seed part
    (sigma_u^2 + sigma_w^2 / E') / S' and the episode part (sigma_v^2 + sigma_w^2 / S') / E', at
    S' - 1 df. `seed_scale` multiplies the seeds' mean square before sigma_u^2 is taken from it
    (for `plan_range`: that mean square, not sigma_u^2, is what has S - 1 df). None if no plan up
    to max_seeds and 8 times the episodes reaches the target. `confidence`: of the two-sided
    interval whose half-width is planned (a family's step-down reads some at 98.3 %)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = a - b if a.ndim == 2 else (a - b).mean(axis=2)
    S, E = d.shape
    if S < 2:
        raise ValueError(f"a: expected outcomes of at least 2 training seeds to size the seed term, got {S}")
    var_u, var_v, ms_w = variance_components(d)
    if seed_scale != 1.0:  # the seeds' mean square estimates sigma_w^2 + E sigma_u^2 >= sigma_w^2: an upper end
        ms_seeds = mean_squares(d)[0]  # starts from at least the residual's (seeds that agree exactly)
        var_u = max(0.0, (seed_scale * (max(ms_seeds, ms_w) if seed_scale > 1 else ms_seeds) - ms_w) / E)
    for factor in episode_factors:
        E2 = E * factor
        for S2 in range(2, max_seeds + 1):
            var = (var_u + ms_w / E2) / S2 + (var_v + ms_w / S2) / E2
            if t_quantile((1 + confidence) / 2, min(S2 - 1, E2 - 1)) * math.sqrt(var) <= target:
                return S2, E2
    return None


def plan_range(a, b, target: float = 0.02, **kwargs) -> tuple[tuple[int, int] | None, ...]:
    """`plan_for_half_width` at the seed variance's estimate and at the ends of its 95% interval
    (the seeds' mean square at chi-square with S - 1 df): how soft the plan is. With 3 seeds that
    mean square's interval runs from 0.27 to 39 times the estimate, so the plan is a rough guide,
    not a promise; a seed variance estimated at 0 still gets an upper end. (low, estimate, high)."""
    S = np.asarray(a).shape[0]
    factors = ((S - 1) / chi2_quantile(0.975, S - 1), 1.0, (S - 1) / chi2_quantile(0.025, S - 1))
    return tuple(plan_for_half_width(a, b, target, seed_scale=f, **kwargs) for f in factors)


def named_runs(results: dict, name: str, study: str | None = None) -> list[dict]:
    """The runs called `name` in a results.json, whatever their execution (fixed, dynamic, ATE):
    its top-level runs, or those of `study` in a `--study` run's file; one per training seed."""
    if study is None:
        runs = results.get("runs")
        if runs is None:
            raise ValueError(f"study: this file holds studies {sorted(results.get('studies', {}))}, "
                             "expected FILE:STUDY to name one")
    else:
        if study not in results.get("studies", {}):
            raise ValueError(f"study: expected one of {sorted(results.get('studies', {}))}, got {study!r}")
        runs = results["studies"][study].get("runs", [])
    chosen = [r for r in runs if r["name"] == name]
    if not chosen:
        raise ValueError(f"name: expected one of {sorted({r['name'] for r in runs})}, got {name!r} (quote each "
                         "name in the shell, e.g. 'MoH{3..30}': bash expands braces)")
    seeds = [r["seed"] for r in chosen]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"name: {name!r} names more than one run of a training seed (executions "
                         f"{sorted({r['execution'] for r in chosen})})")
    return chosen


if __name__ == "__main__":
    import sys

    from evidence import comparable

    usage = ("usage: python -m evidence.paired RESULTS_A NAME_A RESULTS_B NAME_B  (two results.json files, possibly the same, "
             "evaluated on the same episodes, each FILE or FILE:STUDY for a study's runs; prints NAME_A - NAME_B per task)")
    if len(sys.argv) != 5:
        raise SystemExit(usage)
    specs = [arg.rsplit(":", 1) if ":" in arg and arg.rsplit(":", 1)[0].endswith(".json") else [arg, None]
             for arg in sys.argv[1:5:2]]
    try:
        loaded = [(spec[0], comparable.load(spec[0])) for spec in specs]
        # the policies may differ in anything (that is what is compared), not the episodes they were run on
        comparable.require_comparable(loaded, ("benchmark", "episodes", "seeds", "code"))
        tasks = loaded[0][1]["tasks"]
        runs = [{**r, "name": tag} for tag, (_, res), (_, study), name in zip("ab", loaded, specs, sys.argv[2:5:2])
                for r in named_runs(res, name, study)]
        rows = compare(runs, "a", "b", tasks)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    print(f"| {sys.argv[2]} ({sys.argv[1]}) − {sys.argv[4]} ({sys.argv[3]}) | diff (points) | 95% interval |\n"
          "| --- | --- | --- |")
    flagged = [c["task"] for c in rows if at_ceiling(runs, ("a", "b"), c["task"])]
    for c in rows:
        mark = " ‡" if c["task"] in flagged else ""
        print(f"| {c['task']}{mark} | {100 * c['diff']:+.1f} | [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}] |")
    if flagged:
        print("\n" + ceiling_note())
