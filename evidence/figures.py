"""The figures of a run and of the studies, each with its uncertainty, and the rollout GIF.

Reading order: plumbing, with `tables.py`; nothing here is the method. Every plot of a success
rate draws its 95% interval (over the training seeds with several, Wilson's over the episodes
with one) and says in its title which policy, seeds and episodes it shows; success axes run from
0 to 100 % unless said otherwise, so that a difference smaller than its interval does not look
large.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evidence import paired, tables
from experiment.output_files import atomic_write
from experiment.registry import DENSE, SCALE_MOH, SCALE_SINGLES, SPECS, at_point


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, data: str = "") -> None:
    """Write `fig` as PNG; `data`, the numbers it plots as text, goes into the file's Description
    field (`plotted_data` reads it back), so that a page check can tell a stale figure."""
    import matplotlib.pyplot as plt

    meta = {"Description": data} if data else None
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight", metadata=meta))
    plt.close(fig)


def plotted_data(path) -> str:
    """The Description a figure was saved with ("" when none, or no such file)."""
    from PIL import Image

    if not Path(path).exists():
        return ""
    with Image.open(path) as im:
        return im.text.get("Description", "")


def success_interval(runs: list[dict], task: str) -> tuple[float, float, float]:
    """(mean, low, high) in % of the success on `task` ("average": over the tasks) of `runs` (one
    per seed): a 95% t-interval over the seeds with several, Wilson's over the episodes with one
    (the average's episodes pooled over the tasks, as the success table does)."""

    vals = np.array([100 * (r["avg_success"] if task == "average" else r["success"][task]) for r in runs])
    if len(vals) > 1:
        half = paired.half_width_over_seeds(vals)
        return vals.mean(), vals.mean() - half, vals.mean() + half
    n = runs[0]["episodes_per_task"] * (len(runs[0]["success"]) if task == "average" else 1)
    lo, hi = paired.wilson(round(vals[0] / 100 * n), n)
    return vals[0], 100 * lo, 100 * hi


def _caption(runs: list[dict]) -> str:
    seeds = sorted({r["seed"] for r in runs})
    spread = "95 % over seeds" if len(seeds) > 1 else "95 % Wilson, episodes only"
    return f"seeds {seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}", spread


def horizon_figure(runs: list[dict], tasks: list[str], path) -> None:
    """Success per task against the single horizon, each MoH set as a line with its band (the
    paper's Fig. 1), on a 0-100 % axis."""
    plt = pyplot()
    fixed = [r for r in runs if r["execution"] == "fixed"]
    fig, axes = plt.subplots(1, len(tasks) + 1, figsize=(3.0 * (len(tasks) + 1), 3.1), sharey=True)
    singles = sorted({r["horizons"][0] for r in fixed if len(r["horizons"]) == 1})
    for ax, task in zip(axes, [*tasks, "average"]):
        stats = [success_interval([r for r in fixed if r["horizons"] == [h]], task) for h in singles]
        mean = np.array([s[0] for s in stats])
        err = np.array([[s[0] - s[1] for s in stats], [s[2] - s[0] for s in stats]])
        ax.errorbar(singles, mean, yerr=err, marker="o", color="black", capsize=3, label="single horizon")
        for i, name in enumerate(dict.fromkeys(r["name"] for r in fixed if len(r["horizons"]) > 1)):
            m, lo, hi = success_interval([r for r in fixed if r["name"] == name], task)
            ax.axhline(m, color=f"C{i}", ls="--", label=name)
            ax.axhspan(lo, hi, color=f"C{i}", alpha=0.12)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("horizon H")
        ax.set_xticks(singles)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("success, %")
    axes[-1].legend(fontsize=7, loc="lower right")
    seeds, spread = _caption(fixed)
    fig.suptitle(f"fixed execution of {fixed[0]['n_exec']}; {seeds}, {fixed[0]['episodes_per_task']} episodes per "
                 f"task; bars and bands: {spread}", fontsize=9, y=1.04)
    save_figure(fig, path)


def dynamic_figure(runs: list[dict], path) -> None:
    """Average success against throughput: dynamic inference at each r, and fixed prefixes, with
    95% intervals on success; the axis spans at least 40 points, so that differences smaller than
    the intervals stay small."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    lows, highs = [], []
    for (name, execution, r, n_exec), group in tables._groups(runs).items():
        if execution == "dynamic" or (execution == "fixed" and group[0]["horizons"] == list(SPECS[DENSE]["horizons"])):
            x = np.mean([g["throughput"] for g in group])
            m, lo, hi = success_interval(group, "average")
            dyn = execution == "dynamic"
            ax.errorbar(x, m, yerr=[[m - lo], [hi - m]], marker="o" if dyn else "s", color="C0" if dyn else "C1",
                        capsize=3)
            ax.annotate(f"r={r}" if dyn else f"fixed {n_exec}", (x, m), fontsize=7, xytext=(4, 3),
                        textcoords="offset points")
            lows.append(lo)
            highs.append(hi)
    centre = (min(lows) + max(highs)) / 2
    half = max(20.0, (max(highs) - min(lows)) / 2 + 3)
    ax.set_ylim(max(0.0, centre - half), min(100.0, centre + half))
    ax.set_xlabel("throughput (actions executed per chunk)")
    ax.set_ylabel("average success, %")
    seeds, spread = _caption(runs)
    ax.set_title(f"{DENSE}: dynamic inference (blue) and fixed prefixes (orange)\n{seeds}, "
                 f"{runs[0]['episodes_per_task']} episodes per task; bars: {spread}", fontsize=8)
    save_figure(fig, path)


def claims_points(rows: list[dict]) -> list[tuple[str, float, float, float, str]]:
    """(label, a - b, low, high in points, verdict) of each Claims row that has a difference."""
    return [(f"{r['id']}  {r['a']} − {r['b']}" + ("" if r["task"] == "average" else f" on {r['task']}"),
             round(100 * r["diff"], 1), round(100 * r["ci95"][0], 1), round(100 * r["ci95"][1], 1), r["verdict"])
            for r in rows if "diff" in r]


def claims_data(rows: list[dict], seeds: list[int], episodes: int) -> str:
    """What `claims_figure` plots, as text: its caption's seeds and episodes, then a line a row."""
    seed_text = f"training seeds {seeds[0]}–{seeds[-1]} ({len(seeds)})" if len(seeds) > 1 else f"training seed {seeds[0]}"
    lines = [f"{label}: {d:+.1f} [{lo:+.1f}, {hi:+.1f}] {verdict}" for label, d, lo, hi, verdict in claims_points(rows)]
    return "\n".join([f"{seed_text}, {episodes} episodes per task", *lines])


def claims_figure(rows: list[dict], seeds: list[int], episodes: int, margin: float, path) -> None:
    """The Claims rows as a forest plot: each paired difference with its 95% interval, the +-margin
    band in grey (an interval inside it reads "level"), the verdict beside each row."""
    plt = pyplot()
    points = claims_points(rows)
    fig, ax = plt.subplots(figsize=(7.0, 0.45 * len(points) + 1.4))
    ys = np.arange(len(points))[::-1]
    ax.axvspan(-100 * margin, 100 * margin, color="0.85", label=f"±δ = {100 * margin:.0f} points")
    ax.axvline(0, color="0.4", lw=0.8)
    for y, (label, d, lo, hi, verdict) in zip(ys, points):
        ax.errorbar(d, y, xerr=[[d - lo], [hi - d]], marker="o", color="black", capsize=3)
        ax.annotate(verdict, (1.01, y), xycoords=("axes fraction", "data"), va="center", fontsize=8)
    ax.set_yticks(ys, [p[0] for p in points], fontsize=8)
    span = max(10.0, *(abs(v) for p in points for v in p[2:4]))
    ax.set_xlim(-span - 1, span + 1)
    ax.set_xlabel("a − b, points of success (95 % interval)")
    ax.legend(fontsize=7, loc="lower left")
    data = claims_data(rows, seeds, episodes)
    ax.set_title(f"The Claims rows: {data.splitlines()[0]};\nintervals over the seeds and the episodes (paired.py)",
                 fontsize=9)
    save_figure(fig, path, data=data)


def gate_figure(alpha: dict[str, np.ndarray], horizons: list[int], path, title: str = "") -> None:
    """Mean gate weight per horizon (rows) and chunk step (columns), one panel per task, shown
    relative to uniform fusion (alpha * |H_k|: 1 = uniform, above 1 = favoured)."""
    plt = pyplot()
    tasks = list(alpha)
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 3.2))
    for ax, task in zip(np.atleast_1d(axes), tasks):
        a = np.asarray(alpha[task])
        rel = a * (a > 0).sum(axis=0, keepdims=True)
        im = ax.imshow(np.ma.masked_equal(rel, 0.0), aspect="auto", cmap="coolwarm", vmin=0.5, vmax=1.5)
        ax.set_yticks(range(len(horizons)), [str(h) for h in horizons], fontsize=8)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("chunk step k (0-based)", fontsize=9)
    np.atleast_1d(axes)[0].set_ylabel("horizon h", fontsize=9)
    fig.colorbar(im, ax=axes, fraction=0.02, label="weight / uniform weight")
    fig.suptitle(f"mean gate weight over every predicted chunk{': ' + title if title else ''}", fontsize=9)
    save_figure(fig, path)


def tasks_figure(path, suite=None, seed: int = 100_000) -> None:
    """One frame of every task of `suite` (the toy's by default) at the start of episode `seed`,
    with its expert's path, a legend of what the colours are, and the marks a suite names (the
    fork's cue)."""
    import experts
    from matplotlib.patches import Patch

    suite = suite or experts.TOY
    plt = pyplot()
    fig, axes = plt.subplots(1, len(suite.tasks), figsize=(2.7 * len(suite.tasks), 3.3), squeeze=False)
    for ax, task in zip(axes[0], suite.tasks):
        frame, path_px = suite.expert_path(task, seed)  # (h, w, 3), (T, 2) in pixels from the top left
        ax.imshow(frame)
        ax.plot(path_px[:, 0], path_px[:, 1], "-", color="C3", lw=1)
        for label, (x, y) in getattr(suite, "marks", lambda task, seed: {})(task, seed).items():
            ax.annotate(label, (x, y), xytext=(x - 55, y + 40), fontsize=7, color="black",
                        arrowprops={"arrowstyle": "->", "lw": 0.8})
        ax.set_title(f"{task} ({len(path_px)} steps)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    legend = [Patch(color=np.array(c) / 255, label=name) for name, c in getattr(suite, "colours", {}).items()]
    legend.append(Patch(color="C3", label="the expert's path"))
    fig.legend(handles=legend, loc="lower center", ncol=min(len(legend), 8), fontsize=7, frameon=False)
    fig.subplots_adjust(bottom=0.15)
    save_figure(fig, path)


def executed_chunks_figure(trace: list[dict], task: str, path) -> None:
    """The agent's path with each executed chunk in its own colour, and K_exec per replan."""
    import toy_env

    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(8, 3.6))
    for i, entry in enumerate(trace):
        chunk = (np.array(entry["chunk"])[: entry["k_exec"]] + 1) * toy_env.SIZE / 2
        start = (np.array(entry["agent"]) + 1) * toy_env.SIZE / 2
        path_xy = np.vstack([start, chunk])
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color=f"C{i % 10}", lw=2)
        ax.plot(*start, "k.", ms=4)
    ax.set_xlim(0, toy_env.SIZE)
    ax.set_ylim(0, toy_env.SIZE)
    ax.set_aspect("equal")
    ax.set_title(f"{task}: executed chunks (commanded targets)", fontsize=8)
    bx.bar(range(len(trace)), [e["k_exec"] for e in trace], color=[f"C{i % 10}" for i in range(len(trace))])
    bx.set_xlabel("replanning step")
    bx.set_ylabel("executed actions K_exec")
    save_figure(fig, path)


def rollout_gif(films: dict[str, tuple[list[np.ndarray], bool]], title: str, path, fps: int = 4,
                height: int = 120) -> None:
    """One episode per task side by side as an animated GIF, each frame scaled to `height` pixels
    under its task's name and outcome; a finished episode holds its last frame. Drawn with Pillow
    (matplotlib's own image library) straight from the frames: a matplotlib figure redrawn per
    frame took most of a quick run's film phase."""
    from PIL import Image, ImageDraw, ImageFont

    font, pad, line = ImageFont.load_default(size=10), 4, 14
    panels = {task: [Image.fromarray(f).resize((round(f.shape[1] * height / f.shape[0]), height)) for f in frames]
              for task, (frames, _) in films.items()}
    width = pad + sum(shown[0].width + pad for shown in panels.values())
    n = max(len(shown) for shown in panels.values())
    movie = []
    for i in range(n):
        canvas = Image.new("RGB", (width, 2 * line + height + pad), "white")
        draw = ImageDraw.Draw(canvas)
        draw.text((pad, 1), title, fill="black", font=font)
        x = pad
        for (task, (_, success)), shown in zip(films.items(), panels.values()):
            draw.text((x, line + 1), f"{task}: {'success' if success else 'failure'}", fill="black", font=font)
            canvas.paste(shown[min(i, len(shown) - 1)], (x, 2 * line))
            draw.rectangle((x - 1, 2 * line - 1, x + shown[0].width, 2 * line + height), outline="gray")
            x += shown[0].width + pad
        movie.append(canvas)
    atomic_write(path, lambda tmp: movie[0].save(tmp, format="GIF", save_all=True, append_images=movie[1:],
                                                 duration=round(1000 / fps), loop=0))


def scale_figure(runs: list[dict], tasks: list[str], path=None) -> str:
    """One column per scale point: success against the single horizon with 95% intervals over the
    seeds, MoH {10, 20, 30} as a line with its band; rows: reach, push-park and the average. Drawn
    to `path` when one is given; returns the numbers it plots (kept in the PNG, `save_figure`)."""
    points = list(dict.fromkeys(r["point"] for r in runs))
    rows = [t for t in ("reach", "push-park") if t in tasks] + ["average"]

    def stats(name, task):
        v = np.array([100 * (r["avg_success"] if task == "average" else r["success"][task]) for r in runs
                      if r["name"] == name])
        half = paired.half_width_over_seeds(v)
        return v.mean(), 0.0 if half is None else half, len(v)

    data = "\n".join(f"{p} | {b} | {t} | " + "{:.1f} ± {:.1f} ({})".format(*stats(at_point(b, p), t))
                     for p in points for t in rows for b in (*SCALE_SINGLES, SCALE_MOH))
    if path is None:
        return data
    plt = pyplot()
    fig, axes = plt.subplots(len(rows), len(points), figsize=(2.4 * len(points), 2.2 * len(rows)), sharey=True,
                             squeeze=False)

    for i, task in enumerate(rows):
        for j, point in enumerate(points):
            ax = axes[i, j]
            hs = [SPECS[h]["horizons"][0] for h in SCALE_SINGLES]
            m, h, n = zip(*(stats(at_point(s, point), task) for s in SCALE_SINGLES))
            ax.errorbar(hs, m, yerr=h, marker="o", color="black", capsize=3, label="single horizon")
            mm, mh, _ = stats(at_point(SCALE_MOH, point), task)
            ax.axhline(mm, color="C0", label=SCALE_MOH)
            ax.axhspan(mm - mh, mm + mh, color="C0", alpha=0.15)
            ax.set_ylim(0, 100)
            ax.set_xticks(hs)
            if i == 0:
                ax.set_title(f"{point} ({n[0]} seed{'s' * (n[0] > 1)})", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{task}: success %", fontsize=8)
            if i == len(rows) - 1:
                ax.set_xlabel("horizon H", fontsize=8)
    axes[0, -1].legend(fontsize=6, loc="lower right")
    fig.suptitle(f"scale study: {runs[0]['episodes_per_task']} episodes per task; bars and bands: 95 % over seeds",
                 fontsize=8)
    save_figure(fig, path, data)
    return data
