"""Plumbing for `train_toy.py`: atomic file writes, confidence intervals, tables and figures.

Reading order: last; nothing here is the method. Tables follow the paper's Table 1 (rows:
policies; columns: tasks and their average) and its dynamic-inference figure.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------------------
# Files: written to a temporary name beside the target, then renamed (never half-written)
# ---------------------------------------------------------------------------------------


def atomic_write(path: str | Path, write) -> None:
    """Call `write(tmp_path)` then rename tmp_path onto `path`; on any error remove tmp_path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; outputs are ordinary readable files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def write_json(path: str | Path, obj) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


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


def mean_ci(rates: list[float], n: int, z: float = 1.96) -> float:
    """Half-width of the normal-approximation 95% interval of a mean of independent rates."""
    var = sum(p * (1 - p) / n for p in rates) / len(rates) ** 2
    return z * math.sqrt(var)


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
    """Success (%) per task and on average. One seed: the rate and its 95% interval
    (Wilson per task, normal approximation for the average); several: mean +- std over seeds."""
    lines = [_row(["policy", *tasks, "average", "throughput"]),
             _row(["---"] * (len(tasks) + 3))]
    for (name, *_), group in _groups(runs).items():
        cells = [name]
        for key in [*tasks, "average"]:
            vals = [g["avg_success"] if key == "average" else g["success"][key] for g in group]
            if len(group) > 1:
                cells.append(f"{100 * np.mean(vals):.1f} ± {100 * np.std(vals):.1f}")
                continue
            n = group[0]["episodes_per_task"]
            if key == "average":
                half = mean_ci([group[0]["success"][t] for t in tasks], n)
                lo, hi = max(0.0, vals[0] - half), min(1.0, vals[0] + half)
            else:
                lo, hi = wilson(round(vals[0] * n), n)
            cells.append(f"{100 * vals[0]:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]")
        cells.append(f"{np.mean([g['throughput'] for g in group]):.2f}")
        lines.append(_row(cells))
    return "\n".join(lines)


def expert_table(expert: dict[str, float], n: int) -> str:
    tasks = list(expert)
    lines = [_row(["scripted expert", *tasks, "average"]), _row(["---"] * (len(tasks) + 2))]
    cells = [f"{100 * expert[t]:.1f}" for t in tasks]
    lines.append(_row([f"success % ({n} episodes)", *cells, f"{100 * np.mean(list(expert.values())):.1f}"]))
    return "\n".join(lines)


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


def tasks_figure(path, seed: int = 100_000) -> None:
    """One frame of every toy task at the start of episode `seed`, with its expert's path."""
    import toy_env

    plt = pyplot()
    fig, axes = plt.subplots(1, len(toy_env.TASKS), figsize=(2.6 * len(toy_env.TASKS), 2.8))
    for ax, task in zip(axes, toy_env.TASKS):
        env = toy_env.make(task, render_mode="rgb_array")
        env.reset(seed=seed)
        ax.imshow(env.render(), extent=(0, toy_env.SIZE, 0, toy_env.SIZE))
        episode, _ = toy_env.run_expert(task, seed)
        xy = (episode.observations[:, toy_env.AGENT_XY] + 1) * toy_env.SIZE / 2
        ax.plot(xy[:, 0], xy[:, 1], "-", color="C3", lw=1)
        ax.set_title(f"{task} ({len(episode.actions)} steps)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    save_figure(fig, path)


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


# ---------------------------------------------------------------------------------------
# README: paste a run's output verbatim between markers, so that no table is retyped
# ---------------------------------------------------------------------------------------


def paste_into_readme(readme: str | Path, marker: str, text: str) -> None:
    """Replace what stands between `<!-- marker:start -->` and `<!-- marker:end -->`."""
    path = Path(readme)
    doc = path.read_text()
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    if start not in doc or end not in doc:
        raise ValueError(f"marker: {marker!r} has no start/end comments in {path}")
    head, rest = doc.split(start, 1)
    _, tail = rest.split(end, 1)
    write_text(path, f"{head}{start}\n{text.strip()}\n{end}{tail}")


def documents_with(marker: str, root: str | Path = ".") -> list[Path]:
    """README.md and the pages of docs/ that hold `<!-- marker:start -->`."""
    root = Path(root)
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    return [p for p in pages if p.exists() and f"<!-- {marker}:start -->" in p.read_text()]


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 3:
        raise SystemExit("usage: python report.py MARKER FILE  (pastes FILE between the markers, in README.md "
                         "or whichever page of docs/ holds them)")
    marker, source = sys.argv[1], Path(sys.argv[2]).read_text()
    pages = documents_with(marker)
    if not pages:
        raise SystemExit(f"error: no page of README.md or docs/ holds the marker {marker!r}")
    for page in pages:
        paste_into_readme(page, marker, source)
        print(f"pasted {sys.argv[2]} into {page} ({marker})")
