"""The learning curve of decision 4 (docs/benchmark.md): single horizons against training steps.

Reading order: a design tool beside `train_toy.py`, whose runs it reads; nothing here is the
method. Each input is one `train_toy.py --policies H=10 H=20 H=30 --train-steps S` run on the
validation episodes; the runs must differ in nothing but their training steps (`provenance.py`).
Prints the curve (three-seed mean +- std of each horizon's average success), the paired
differences the decision reads (the best single horizon at the largest S against each smaller S),
the differences between consecutive S, and H=10 - H=30 at each S; draws the curve with its
intervals.

    python -m evidence.learning_curve results/learning-curve/lc-*.json --figure docs/fig_learning_curve.png
"""

from __future__ import annotations

import argparse

import numpy as np

from evidence import paired
from evidence import comparable
from experiment.registry import H10, H20, H30, SINGLES

HORIZONS = SINGLES


def load_curve(files: list[str]) -> tuple[list[int], list[dict], list[str]]:
    """The training steps (sorted), the runs of every file relabeled 'NAME @S', and the tasks."""
    results = [(f, comparable.load(f, "runs")) for f in files]
    steps = [res["config"]["train_steps"] for _, res in results]
    if len(set(steps)) != len(steps):
        raise ValueError(f"train_steps: expected one file per training length, got {steps}")
    for (f, res), s in zip(results, steps):  # the same runs but for the steps
        other = {**res, "config": {**res["config"], "train_steps": steps[0]}}
        comparable.require_comparable([(results[0][0], results[0][1]), (f, other)], tuple(comparable.GROUPS))
    runs = [{**r, "name": f"{r['name']} @{s}"} for (_, res), s in zip(results, steps) for r in res["runs"]
            if r["execution"] == "fixed"]
    return sorted(steps), runs, results[0][1]["tasks"]


def _mean_std(runs: list[dict], name: str) -> str:
    vals = [100 * r["avg_success"] for r in runs if r["name"] == name]
    return f"{np.mean(vals):.1f} ± {np.std(vals):.1f}"


def _pts(c: dict) -> str:
    return f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"


def best_horizon(steps: list[int], runs: list[dict]) -> str:
    """The single horizon with the highest mean average success at the largest S (rule 1)."""
    return max(HORIZONS, key=lambda h: np.mean([r["avg_success"] for r in runs if r["name"] == f"{h} @{steps[-1]}"]))


def reading(files: list[str]) -> dict:
    """Decision 4's reading of the curve: the largest S ("top"), the best single horizon there
    (rule 1), each smaller S's paired difference against it on the average with its level verdict
    ("against": S -> (comparison, level?)), the plateau (rule 2: the smallest level S, or None) and
    rule 3's estimate (the smallest S within -delta/2 of the top, or the top itself)."""
    steps, runs, tasks = load_curve(files)
    best, top, against = best_horizon(steps, runs), steps[-1], {}
    for s in steps[:-1]:
        (c,) = paired.compare(runs, f"{best} @{s}", f"{best} @{top}", tasks, only=["average"])
        against[s] = (c, paired.verdict(c["ci95"], +1, "level") == "held")
    plateau = next((s for s in steps[:-1] if against[s][1]), None)
    rule3 = next((s for s in steps[:-1] if against[s][0]["diff"] >= -paired.MARGIN / 2), top)
    return {"steps": steps, "top": top, "best": best, "against": against, "plateau": plateau, "rule3": rule3}


def markdown(files: list[str]) -> str:
    steps, runs, tasks = load_curve(files)
    seeds = sorted({r["seed"] for r in runs})
    read = reading(files)
    best, top, plateau, rule3 = read["best"], read["top"], read["plateau"], read["rule3"]
    lines = ["| training steps | " + " | ".join(HORIZONS) + f" | {best} − {best} @{top} | verdict |",
             "| --- " * (len(HORIZONS) + 3) + "|"]
    for s in steps:
        cells = [_mean_std(runs, f"{h} @{s}") for h in HORIZONS]
        if s == top:
            lines.append(f"| {s} | " + " | ".join(cells) + " | — | — |")
            continue
        c, level = read["against"][s]
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {_pts(c)} | {'level' if level else 'not level'} |")
    consecutive = ["| horizon | " + " | ".join(f"{a} → {b}" for a, b in zip(steps, steps[1:])) + " |",
                   "| --- " * len(steps) + "|"]
    for h in HORIZONS:
        cells = [_pts(paired.compare(runs, f"{h} @{b}", f"{h} @{a}", tasks, only=["average"])[0])
                 for a, b in zip(steps, steps[1:])]
        consecutive.append(f"| {h} | " + " | ".join(cells) + " |")
    gap = ["| training steps | " + " | ".join(f"{t}" for t in [*tasks, "average"]) + " |",
           "| --- " * (len(tasks) + 2) + "|"]
    for s in steps:
        cells = [_pts(c) for c in paired.compare(runs, f"{H10} @{s}", f"{H30} @{s}", tasks)]
        gap.append(f"| {s} | " + " | ".join(cells) + " |")
    return (f"### Average success (%) against training steps, mean ± std over training seeds {seeds}; "
            f"the best single horizon at {top} steps, {best}, against itself at each S (points, 95% interval)\n\n"
            + "\n".join(lines)
            + f"\n\nPlateau by rule 2 (level within ±{100 * paired.MARGIN:.0f} points of {top} steps): "
            + (f"**{plateau} steps**" if plateau else "**not shown** at any smaller S")
            + f". Estimate by rule 3 (the smallest S within −{100 * paired.MARGIN / 2:.0f} point of {top} steps): "
            + f"**{rule3} steps**.\n\n"
            + "### Each horizon from one training length to the next (points, 95% interval, average over tasks)\n\n"
            + "\n".join(consecutive)
            + "\n\n### H=10 − H=30 at each training length (points, 95% interval)\n\n" + "\n".join(gap) + "\n\n"
            + seed_plan(files, plateau or rule3))


def expected_half_width(d, seeds: int, episodes: int) -> float:
    """The 95% half-width paired.py's interval would have at `seeds` seeds and `episodes` episodes,
    on the variance components of the table d (S, E) (`paired.variance_components`)."""
    var_u, var_v, var_w = paired.variance_components(d)
    var = (var_u + var_w / episodes) / seeds + (var_v + var_w / seeds) / episodes
    return paired.t_quantile(0.975, min(seeds - 1, episodes - 1)) * float(np.sqrt(var))


def seed_plan(files: list[str], steps: int, episodes: int = 200) -> str:
    """For the decisive runs' seed counts: the variance components of the single horizons'
    paired differences on the average over tasks at `steps`, the half-width they predict at 10
    and 20 seeds, and the seeds a half-width of delta/2 would take (with the 95% range of the
    seed variance: paired.plan_range)."""
    _, runs, tasks = load_curve(files)
    lines = ["| difference (average over tasks) | seed, episode, interaction (points²) | half-width at 10 / 20 seeds "
             f"× {episodes} episodes | seeds for ±{100 * paired.MARGIN / 2:.0f} point (95 % range) |",
             "| --- | --- | --- | --- |"]
    for a, b in ((H10, H30), (H10, H20), (H20, H30)):
        (_, oa), (_, ob) = (paired.outcomes(runs, f"{n} @{steps}", tasks) for n in (a, b))
        d = (oa - ob).mean(axis=2)
        comps = ", ".join(f"{1e4 * v:.1f}" for v in paired.variance_components(d))
        halves = " / ".join(f"{100 * expected_half_width(d, s, episodes):.1f}" for s in (10, 20))
        say = lambda plan: "over 100" if plan is None else str(plan[0])  # noqa: E731
        low, mid, high = paired.plan_range(oa, ob, paired.MARGIN / 2, episode_factors=(episodes / d.shape[1],))
        lines.append(f"| {a} − {b} | {comps} | {halves} | {say(mid)} ({say(low)} to {say(high)}) |")
    return (f"### The variance of a paired difference at {steps} steps, for the decisive runs' seed counts\n\n"
            + "\n".join(lines) + "\n")


def curve_points(files: list[str]) -> tuple[list[int], dict[str, list[tuple[float, float]]], str]:
    """What `figure` plots: the training lengths, each horizon's (mean, 95% t half-width over the
    seeds' averages) in % at each, and the caption."""
    steps, runs, _ = load_curve(files)
    seeds = sorted({r["seed"] for r in runs})
    points = {}
    for h in HORIZONS:
        vals = [np.array([100 * r["avg_success"] for r in runs if r["name"] == f"{h} @{s}"]) for s in steps]
        points[h] = [(v.mean(), paired.t_quantile(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) for v in vals]
    caption = (f"single horizons, seeds {seeds[0]}–{seeds[-1]}, {runs[0]['episodes_per_task']} episodes per task; "
               "bars: 95 % over seeds")
    return steps, points, caption


def curve_data(files: list[str]) -> str:
    """`curve_points` as text: the figure's caption, then a line a horizon (mean ± half-width at each length)."""
    steps, points, caption = curve_points(files)
    return "\n".join([caption, "steps: " + " ".join(map(str, steps))]
                     + [f"{h}: " + " ".join(f"{m:.1f}±{half:.1f}" for m, half in pts) for h, pts in points.items()])


def figure(files: list[str], path: str) -> None:
    """Average success against training steps for each horizon: mean over seeds with a 95%
    t-interval over the seeds' averages, on an axis from 0 to 100 %."""
    from evidence import figures

    steps, points, caption = curve_points(files)
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for i, (h, pts) in enumerate(points.items()):
        ax.errorbar(steps, [m for m, _ in pts], yerr=[half for _, half in pts], marker="o", capsize=3,
                    color=f"C{i}", label=h)
    ax.set_xscale("log")
    ax.set_xticks(steps, [str(s) for s in steps])
    ax.minorticks_off()  # the log axis's own minor labels (3×10³, 2×10⁴) would overlap the steps' labels
    ax.set_ylim(0, 100)
    ax.set_xlabel("training steps (batch 64)")
    ax.set_ylabel("average success, % (validation)")
    ax.set_title(caption, fontsize=7)
    ax.legend(fontsize=7)
    figures.save_figure(fig, path, curve_data(files))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="+", help="results.json of the runs, one per training length")
    parser.add_argument("--figure", default="", help="also draw the curve to this PNG")
    args = parser.parse_args(argv)
    try:
        print(markdown(args.files), end="")
        if args.figure:
            figure(args.files, args.figure)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
