"""Plumbing for `train_toy.py`: atomic file writes, confidence intervals, tables and figures.

Reading order: last; nothing here is the method. Tables follow the paper's Table 1 (rows:
policies; columns: tasks and their average) and its dynamic-inference figure.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from pathlib import Path

import numpy as np

import claims
from outputs import ResultSet, atomic_write, prepare_output, write_json, write_text  # noqa: F401 (the API)

# ---------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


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


def comparison_table(comparisons: list[dict], tasks: list[str]) -> str:
    """Paired differences a - b in points with their 95% intervals (paired.py), one row per pair."""
    rows: dict[tuple[str, str], dict] = {}
    for c in comparisons:
        rows.setdefault((c["a"], c["b"]), {})[c["task"]] = c
    lines = [_row(["a − b", *tasks, "average"]), _row(["---"] * (len(tasks) + 2))]
    for (a, b), cells in rows.items():
        shown = [f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]" if c else ""
                 for c in (cells.get(t) for t in [*tasks, "average"])]
        lines.append(_row([f"{a} − {b}", *shown]))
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
    dense = [r for r in runs if r["execution"] == "dynamic" or r["name"].startswith("MoH{3..30}")]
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
    return (f"### Success rates ({cfg['objective']}, {actions}"
            f"{', per-step normalization' if cfg['per_index_norm'] else ''}, fixed execution of {cfg['n_exec']} "
            f"actions, {n} episodes per task from seed {cfg['eval_seed']}, training seeds {seeds})\n\n"
            f"{success_table(fixed, tasks)}\n\n{dynamic}"
            f"### Paired differences of success (points, a − b, 95% interval {spread}; see paired.py)\n\n"
            f"{comparison_table(result['comparisons'], tasks)}\n\n"
            f"### Scripted experts (the same episode seeds)\n\n{expert_table(result['expert_success'], n, result.get('expert_out_of_steps'))}\n\n"
            f"wall time: {result['wall_seconds']:.0f} s ({result['policies_trained']} policies trained, "
            f"{result['checkpoints_reused']} loaded from checkpoints; {cfg['jobs']} processes of "
            f"{cfg['threads']} torch thread(s)); by phase: "
            + ", ".join(f"{k} {phases[k]:.0f} s" for k in phases if " " not in k)
            + "; slowest jobs: " + ", ".join(f"{k} {phases[k]:.0f} s" for k in slowest) + "\n")


def write_default_run(result: dict, files: "ResultSet", phases: "Phases", t_start: float, suite=None) -> str:
    """The default run's figures, results.md and results.json into `files`; returns results.md.
    `suite` draws the tasks' figure (the toy's by default)."""
    runs, tasks, dense = result["runs"], result["tasks"], "MoH{3..30}"
    fixed, dense_runs = main_and_dense(runs, result["config"]["n_exec"])
    with phases("figures"):
        horizon_figure(fixed, tasks, files.path("fig_horizons.png"))
        if any(r["execution"] == "dynamic" for r in runs):
            dynamic_figure(dense_runs, files.path("fig_dynamic.png"))
        if dense in result["gate_weights"]:
            horizons = next(r["horizons"] for r in runs if r["name"] == dense)
            gate_figure(result["gate_weights"][dense], horizons, files.path("fig_gate_weights.png"))
        tasks_figure(files.path("fig_tasks.png"), suite)
    result.update(wall_seconds=time.perf_counter() - t_start, phase_seconds=phases.seconds)
    md = default_run_markdown(result)
    write_text(files.path("results.md"), md)
    if claims.decidable(result):
        write_text(files.path("claims.md"), claims.claims_markdown(result))
    write_json(files.path("results.json"), result)
    return md


class Phases:
    """Wall-clock seconds by phase of a run: `with phases("training"): ...`."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------


def save_figure(fig, path) -> None:
    import matplotlib.pyplot as plt

    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def horizon_figure(runs: list[dict], tasks: list[str], path) -> None:
    """Success per task against the single horizon, MoH as horizontal lines (the paper's Fig. 1)."""
    plt = pyplot()
    fixed = [r for r in runs if r["execution"] == "fixed"]
    fig, axes = plt.subplots(1, len(tasks) + 1, figsize=(3.2 * (len(tasks) + 1), 3), sharey=True)
    for ax, task in zip(axes, [*tasks, "average"]):
        get = lambda r: r["avg_success"] if task == "average" else r["success"][task]  # noqa: E731
        singles = sorted({r["horizons"][0] for r in fixed if len(r["horizons"]) == 1})
        ys = [np.mean([get(r) for r in fixed if r["horizons"] == [h]]) for h in singles]
        ax.plot(singles, ys, "o-", color="black", label="single horizon")
        for i, name in enumerate(dict.fromkeys(r["name"] for r in fixed if len(r["horizons"]) > 1)):
            y = np.mean([get(r) for r in fixed if r["name"] == name])
            ax.axhline(y, color=f"C{i}", ls="--", label=name)
        ax.set_title(task)
        ax.set_xlabel("horizon H")
        ax.set_xticks(singles)
    axes[0].set_ylabel("success rate")
    axes[-1].legend(fontsize=7, loc="lower right")
    save_figure(fig, path)


def tasks_figure(path, suite=None, seed: int = 100_000) -> None:
    """One frame of every task of `suite` (the toy's by default) at the start of episode `seed`,
    with its expert's path."""
    import experts

    suite = suite or experts.TOY
    plt = pyplot()
    fig, axes = plt.subplots(1, len(suite.tasks), figsize=(2.6 * len(suite.tasks), 2.8), squeeze=False)
    for ax, task in zip(axes[0], suite.tasks):
        frame, path_px = suite.expert_path(task, seed)  # (h, w, 3), (T, 2) in pixels from the top left
        ax.imshow(frame)
        ax.plot(path_px[:, 0], path_px[:, 1], "-", color="C3", lw=1)
        ax.set_title(f"{task} ({len(path_px)} steps)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    save_figure(fig, path)


def rollout_gif(films: dict[str, tuple[list[np.ndarray], bool]], title: str, path, fps: int = 4) -> None:
    """One episode per task side by side as an animated GIF (matplotlib's Pillow writer); a
    finished episode holds its last frame."""
    from matplotlib import animation

    plt = pyplot()
    fig, axes = plt.subplots(1, len(films), figsize=(2.2 * len(films), 2.5))
    shown = []
    for ax, (task, (frames, success)) in zip(np.atleast_1d(axes), films.items()):
        shown.append(ax.imshow(frames[0]))
        ax.set_title(f"{task}: {'success' if success else 'failure'}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=8)
    n = max(len(frames) for frames, _ in films.values())

    def draw(i):
        for image, (frames, _) in zip(shown, films.values()):
            image.set_data(frames[min(i, len(frames) - 1)])
        return shown

    movie = animation.FuncAnimation(fig, draw, frames=n, blit=False)

    def save(tmp: str) -> None:  # Pillow picks the format from the name, so write NAME.tmp.gif first
        try:
            movie.save(tmp + ".gif", writer=animation.PillowWriter(fps=fps), dpi=60)
            os.replace(tmp + ".gif", tmp)
        finally:
            Path(tmp + ".gif").unlink(missing_ok=True)

    atomic_write(path, save)
    plt.close(fig)


def dynamic_figure(runs: list[dict], path) -> None:
    """Average success against throughput: dynamic inference at each r, and fixed prefixes."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for (name, execution, r, n_exec), group in _groups(runs).items():
        if execution == "dynamic" or (execution == "fixed" and "3..30" in name):
            x = np.mean([g["throughput"] for g in group])
            y = np.mean([g["avg_success"] for g in group])
            ax.plot(x, y, "o" if execution == "dynamic" else "s", color="C0" if execution == "dynamic" else "C1")
            ax.annotate(f"r={r}" if execution == "dynamic" else f"fixed {n_exec}", (x, y), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("throughput (actions executed per chunk)")
    ax.set_ylabel("average success rate")
    save_figure(fig, path)


def gate_figure(alpha: dict[str, np.ndarray], horizons: list[int], path) -> None:
    """Mean gate weight per horizon (rows) and chunk step (columns), one panel per task, shown
    relative to uniform fusion (alpha * |H_k|: 1 = uniform, above 1 = favoured)."""
    plt = pyplot()
    tasks = list(alpha)
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.4 * len(tasks), 2.8))
    for ax, task in zip(np.atleast_1d(axes), tasks):
        a = np.asarray(alpha[task])
        rel = a * (a > 0).sum(axis=0, keepdims=True)
        im = ax.imshow(np.ma.masked_equal(rel, 0.0), aspect="auto", cmap="coolwarm", vmin=0.5, vmax=1.5)
        ax.set_yticks(range(len(horizons)), [str(h) for h in horizons], fontsize=6)
        ax.set_title(task)
        ax.set_xlabel("chunk step k")
    np.atleast_1d(axes)[0].set_ylabel("horizon h")
    fig.colorbar(im, ax=axes, fraction=0.02, label="weight / uniform weight")
    save_figure(fig, path)
