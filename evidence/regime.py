"""What regime a run trains in, said from the committed learning curve: a demo, or the claims' recipe.

Reading order: a reader beside `tables.py`, used by `train_toy.py` for its first and last lines and
by the tables' titles; nothing here is the method. A run of fewer steps than the recipe the
claims are read at (`experiment.config.PRESETS`) shows another ordering of the policies than the
decisive runs (docs/benchmark.md, decision 4: most of the short horizon's lead at 2,000 steps is that
long chunks take longer to learn), so its output says so, with what the learning curve measured
(results/learning-curve/, validation episodes) at its steps and at the recipe's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evidence import comparable
from experiment.config import PRESETS
from experiment.registry import SINGLES

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "results" / "learning-curve"
RECIPE = "24000-steps"
RECIPE_STEPS = PRESETS[RECIPE]["train_steps"]


def curve_levels(folder: Path = CURVE) -> dict[int, tuple[float, float]]:
    """Training steps -> (lowest, highest) three-seed mean average success (%) of the single
    horizons on the learning curve's validation episodes; {} if the folder holds no curve."""
    levels = {}
    for path in sorted(folder.glob("lc-*.json")):
        res = comparable.load(path, "runs")
        means = [100 * np.mean([r["avg_success"] for r in res["runs"] if r["name"] == h and r["execution"] == "fixed"])
                 for h in SINGLES if any(r["name"] == h for r in res["runs"])]
        if means:
            levels[res["config"]["train_steps"]] = (min(means), max(means))
    return levels


def _level(levels: dict, steps: int) -> str:
    lo, hi = levels[steps]
    return f"{lo:.0f} %" if round(lo) == round(hi) else f"{lo:.0f}–{hi:.0f} %"


def describe(train_steps: int, quick: bool = False, folder: Path = CURVE) -> str:
    """One line: the run's regime and where it stands against the claims' recipe."""
    return "regime: " + sentence(train_steps, quick, folder)


def sentence(train_steps: int, quick: bool = False, folder: Path = CURVE) -> str:
    """`describe`'s line without its "regime: ", for a page that says it in its own words."""
    if quick:
        return f"--quick, {train_steps:,} steps a policy: a smoke run of every code path; its numbers mean nothing"
    if train_steps == RECIPE_STEPS:
        return f"{train_steps:,} steps a policy, the recipe the claims are read at (--preset {RECIPE}; docs/results.md)"
    if train_steps > RECIPE_STEPS:
        return (f"{train_steps:,} steps a policy, {train_steps / RECIPE_STEPS:.1f}x the claims' recipe of "
                f"{RECIPE_STEPS:,} (docs/results.md)")
    try:
        levels, missing = curve_levels(folder), "the learning curve is not in this checkout"
    except ValueError as e:  # a damaged curve file is named, not a traceback before the run's first line
        levels, missing = {}, f"the learning curve cannot be read: {e}"
    if train_steps in levels and RECIPE_STEPS in levels:
        measured = (f"on the learning curve's validation episodes the single horizons reach {_level(levels, train_steps)} "
                    f"here and {_level(levels, RECIPE_STEPS)} at {RECIPE_STEPS:,}")
    elif RECIPE_STEPS in levels:
        measured = f"the single horizons reach {_level(levels, RECIPE_STEPS)} at {RECIPE_STEPS:,} on the learning curve"
    else:
        measured = missing
    return (f"{train_steps:,} steps a policy, a demo below the claims' {RECIPE_STEPS:,} ({measured}); its "
            "ordering of the policies need not be the decisive runs' — the claims are read in docs/results.md")


def short(train_steps: int, quick: bool = False) -> str:
    """The regime in a few words, for a table's title."""
    if quick:
        return f"--quick: a smoke run, {train_steps:,} steps a policy"
    if train_steps < RECIPE_STEPS:
        return f"a demo: {train_steps:,} steps a policy, below the claims' {RECIPE_STEPS:,}"
    if train_steps == RECIPE_STEPS:
        return f"the claims' recipe: {train_steps:,} steps a policy"
    return f"{train_steps:,} steps a policy, {train_steps / RECIPE_STEPS:.1f}x the claims' recipe"

