"""Plumbing for `train_toy.py`: the tables of a run and the files it writes (figures: `figures.py`).

Reading order: last; nothing here is the method. Tables follow the paper's Table 1 (rows:
policies; columns: tasks and their average); every success cell carries its interval.
"""

from __future__ import annotations


import numpy as np

from evidence import paired, regime
from evidence.paired import wilson
from experiment.registry import DENSE, SPECS

# ---------------------------------------------------------------------------------------
# Tables (markdown, printed and saved as they are)
# ---------------------------------------------------------------------------------------


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def _groups(runs: list[dict]) -> dict[tuple, list[dict]]:
    """Runs that differ only by seed, keyed in first-seen order."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r["name"], r["execution"], r["r"], r["n_exec"]), []).append(r)
    return groups


def success_table(runs: list[dict], tasks: list[str]) -> str:
    """Success (%) per task and on average. One seed: the rate and its 95% interval (Wilson per
    task and on the pooled episodes for the average); several: mean +- std over seeds. Then the
    throughput, and the share of episodes that ran out of steps (neither success nor failure)."""
    lines = [_row(["policy", *tasks, "average", "throughput", "out of steps %"]),
             _row(["---"] * (len(tasks) + 4))]
    for (name, *_), group in _groups(runs).items():
        cells = [name]
        for key in [*tasks, "average"]:
            vals = [g["avg_success"] if key == "average" else g["success"][key] for g in group]
            if len(group) > 1:
                cells.append(f"{100 * np.mean(vals):.1f} ± {100 * np.std(vals):.1f}")
                continue
            n = group[0]["episodes_per_task"]
            if key == "average":  # Wilson on the pooled episodes: conservative for a mean of rates (Jensen)
                lo, hi = wilson(round(vals[0] * n * len(tasks)), n * len(tasks))
            else:
                lo, hi = wilson(round(vals[0] * n), n)
            cells.append(f"{100 * vals[0]:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]")
        cells.append(f"{np.mean([g['throughput'] for g in group]):.2f}")
        out = [sum(g["out_of_steps"].values()) / (g["episodes_per_task"] * len(tasks)) for g in group
               if "out_of_steps" in g]
        cells.append(f"{100 * np.mean(out):.1f}" if len(out) == len(group) else "—")
        lines.append(_row(cells))
    return "\n".join(lines)


def comparison_table(comparisons: list[dict], tasks: list[str], runs: list[dict], seeds_column: bool = False) -> str:
    """Paired differences a - b in points with their 95% intervals (paired.py), one row per pair;
    a cell where both policies are at a ceiling or a floor (`paired.at_ceiling`, from `runs`) is
    marked ‡; with `seeds_column`, also how many training seeds each row pairs (where rows differ)."""
    rows: dict[tuple[str, str], dict] = {}
    for c in comparisons:
        rows.setdefault((c["a"], c["b"]), {})[c["task"]] = c
    extra = ["training seeds"] if seeds_column else []
    lines = [_row(["a − b", *tasks, "average", *extra]), _row(["---"] * (len(tasks) + 2 + len(extra)))]
    flagged = False
    for (a, b), cells in rows.items():
        shown = []
        for task in [*tasks, "average"]:
            c = cells.get(task)
            mark = "‡" if c and paired.at_ceiling(runs, (a, b), task) else ""
            flagged = flagged or bool(mark)
            shown.append(f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]{mark}" if c else "")
        seeds = [str(next(iter(cells.values()))["seeds"])] if seeds_column else []
        lines.append(_row([f"{a} − {b}", *shown, *seeds]))
    if flagged:
        lines.append("\n" + paired.ceiling_note())
    return "\n".join(lines)


def expert_table(expert: dict[str, float], n: int, out_of_steps: dict[str, int] | None = None) -> str:
    """The scripted expert's success per task, and how many of its episodes ran out of steps."""
    tasks = list(expert)
    lines = [_row(["scripted expert", *tasks, "average"]), _row(["---"] * (len(tasks) + 2))]
    cells = [f"{100 * expert[t]:.1f}" for t in tasks]
    lines.append(_row([f"success % ({n} episodes)", *cells, f"{100 * np.mean(list(expert.values())):.1f}"]))
    if out_of_steps is not None:
        lines.append(_row(["episodes out of steps", *[str(out_of_steps[t]) for t in tasks],
                           str(sum(out_of_steps.values()))]))
    return "\n".join(lines)


def main_and_dense(runs: list[dict], n_exec: int) -> tuple[list[dict], list[dict]]:
    """The runs of the main table (fixed execution of n_exec) and of the dense MoH's table
    (MoH{3..30} with fixed execution of any length, and dynamic inference)."""
    fixed = [r for r in runs if r["execution"] == "fixed" and r["n_exec"] == n_exec]
    dense = [r for r in runs if r["execution"] == "dynamic" or (r["execution"] == "fixed"
                                                                  and r["horizons"] == list(SPECS[DENSE]["horizons"]))]
    return fixed, dense


def default_run_markdown(result: dict) -> str:
    """results.md of the default run: success tables, paired comparisons, experts, time by phase."""
    cfg, tasks, runs = result["config"], result["tasks"], result["runs"]
    fixed, dense = main_and_dense(runs, cfg["n_exec"])
    seeds, n = cfg["seeds"], cfg["episodes_per_task"]
    spread = ("over episodes only: one training seed cannot show the seed-to-seed spread" if len(seeds) == 1
              else f"over {len(seeds)} training seeds and the episodes")
    phases = result["phase_seconds"]
    slowest = sorted((k for k in phases if k.startswith(("train ", "evaluate "))), key=lambda k: -phases[k])[:4]
    dynamic = (f"### Dynamic inference (MoH{{3..30}}, Algorithm 1 with n={cfg['dynamic_n']}, m={cfg['dynamic_m']})"
               f"\n\n{success_table(dense, tasks)}\n\n") if any(r["execution"] == "dynamic" for r in runs) else ""
    actions = result.get("actions", cfg["representation"])  # "positions", "increments" or the env's own
    return (f"### Success rates, {regime.short(cfg['train_steps'], cfg['quick'])} ({cfg['objective']}, {actions}"
            f"{', per-step normalization' if cfg['per_index_norm'] else ''}, fixed execution of {cfg['n_exec']} "
            f"actions, {n} episodes per task from seed {cfg['eval_seed']}, training seeds {seeds})\n\n"
            f"{success_table(fixed, tasks)}\n\n{dynamic}"
            f"### Paired differences of success (points, a − b, 95% interval {spread}; see paired.py)\n\n"
            f"{comparison_table(result['comparisons'], tasks, runs)}\n\n"
            f"### Scripted experts (the same episode seeds)\n\n{expert_table(result['expert_success'], n, result.get('expert_out_of_steps'))}\n\n"
            f"wall time: {result['wall_seconds']:.0f} s ({result['policies_trained']} policies trained, "
            f"{result['checkpoints_reused']} loaded from checkpoints; {cfg['jobs']} processes of "
            f"{cfg['threads']} torch thread(s)); by phase: "
            + ", ".join(f"{k} {phases[k]:.0f} s" for k in phases if " " not in k)
            + "; slowest jobs: " + ", ".join(f"{k} {phases[k]:.0f} s" for k in slowest) + "\n")
