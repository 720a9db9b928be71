"""Does the best horizon move with scale? The `scale` study (ours, beyond the paper; issue #28).

Reading order: after `studies.py`, which runs it beside the paper's analyses
(`python train_toy.py --study scale`). Single horizons H = 10, 20, 30 and MoH {10, 20, 30} at
widths 16, 32 (the default run's own policies), 64 and 128, at a third of the recipe's training
steps (the under-trained regime, for contrast) and, on the first three seeds, at twice the steps
at width 128 (does the plateau hold for the widest model?); average fusion beside the gate at 64
and 128. It decides C9 (`claims.study_claims`): at every scale point MoH {10, 20, 30} is at
least level with that point's best single horizon.
"""

from __future__ import annotations

import numpy as np

from evidence import claims
from evidence import figures
from evidence import paired
from evidence import tables
from experiment.rollout import GATE_STEPS, run_record

# The scale study's points: (label, run-level overrides of the policy), the default run's own first
# among the widths; then the under-trained contrast and the widest width at twice the steps.
SCALE_POINTS = [("W=16", {"width": 16}), ("W=32", {}), ("W=64", {"width": 64}), ("W=128", {"width": 128}),
                ("W=32, 1/3 steps", {"steps_factor": 1 / 3}), ("W=128, 2x steps", {"width": 128, "steps_factor": 2})]
SCALE_SINGLES, SCALE_MOH, SCALE_MEAN = ("H=10", "H=20", "H=30"), "MoH{10,20,30}", "MoH{10,20,30} mean fusion"
SCALE_MEAN_AT = ("W=64", "W=128")  # where average fusion runs beside the gate
TWICE_SEEDS = 3  # the twice-the-steps point trains the run's first three seeds only


def points(selected: list[str] = ()) -> list[tuple[str, dict]]:
    """SCALE_POINTS, or those of them named in `selected` (--scale-points: a batch that fits a
    sitting; batches of points and seeds merge with `python ledger.py seeds`)."""
    return [(p, o) for p, o in SCALE_POINTS if not selected or p in selected]


def gate_summary(point: str, per_seed: dict[int, list[float]]) -> dict:
    """A scale point's gate record: each seed's mean weight per horizon (%), their mean and 95%
    half-width over the seeds (None for one seed); per seed, so that batches merge exactly."""
    seeds, w = sorted(per_seed), np.array([per_seed[s] for s in sorted(per_seed)])
    half = paired.half_width_over_seeds(w)
    return {"point": point, "weights_pct": w.mean(axis=0).tolist(), "half95_pct": None if half is None else half.tolist(),
            "seeds": seeds, "per_seed_pct": w.tolist()}


def seeds_of(name: str, seeds: list[int]) -> list[int]:
    """The training seeds a study trains policy `name` on: all, but the first three at twice the steps."""
    return seeds[:TWICE_SEEDS] if SCALE_POLICIES.get(name, {}).get("steps_factor", 1) > 1 else seeds


def scale_policies(point: str, overrides: dict) -> dict[str, str]:
    """base policy name -> the name it trains under at this scale point (the default run's at W=32)."""
    bases = [*SCALE_SINGLES, SCALE_MOH] + ([SCALE_MEAN] if point in SCALE_MEAN_AT else [])
    return {b: b if not overrides else f"{b} @{point}" for b in bases}


# The policies only the scale study trains, as studies.STUDY_POLICIES holds them.
SCALE_POLICIES = {SCALE_MEAN: {"horizons": (10, 20, 30), "fusion": "mean"}}
for _point, _over in SCALE_POINTS:
    for _base, _name in scale_policies(_point, _over).items():
        if _name != _base:
            _hs = (10, 20, 30) if "MoH" in _base else (int(_base[2:]),)
            SCALE_POLICIES[_name] = {"horizons": _hs, **_over, **({"fusion": "mean"} if _base == SCALE_MEAN else {})}


def study_scale(ctx: StudyContext) -> dict:
    """Single horizons 10, 20, 30 and MoH {10, 20, 30} at each scale point (Fig. 1 of the paper,
    once per width and training length), average fusion beside the gate at W = 64 and 128, and
    the gate's mean weight per horizon (first 3 steps of the executed chunks) at every point."""
    cfg, runs, gate = ctx.cfg, [], []
    for point, overrides in points(cfg.scale_points):
        seeds = seeds_of(scale_policies(point, overrides)[SCALE_MOH], cfg.seeds)
        for base, name in scale_policies(point, overrides).items():
            for seed in seeds:
                hs = list(ctx.policy(name, seed).horizons)
                runs.append({**run_record(f"{base} at {point}", cfg.objective, hs, "fixed", cfg.n_exec, None, seed,
                                          ctx.fixed(name, seed)), "point": point})
        gate.append(gate_summary(point, {s: (100 * np.mean([ctx.fixed(scale_policies(point, overrides)[SCALE_MOH], s)[t]
                                                            .alpha_mean[:, :GATE_STEPS].mean(axis=1) for t in ctx.tasks], axis=0)).tolist()
                                         for s in seeds}))
    scale_figure(runs, ctx.tasks, ctx.path("fig_study_scale.png"))
    return {"runs": runs, "gate": gate, "points": [p for p, _ in points(cfg.scale_points)]}


def scale_pairs(runs: list[dict]) -> list[tuple[str, str]]:
    out = []
    for point in dict.fromkeys(r["point"] for r in runs):
        names = {r["name"] for r in runs if r["point"] == point}
        best = claims.best_single_at(runs, point)
        worst = min(SCALE_SINGLES, key=lambda h: np.mean([r["avg_success"] for r in runs
                                                          if r["name"] == f"{h} at {point}"]))
        out += [(f"{SCALE_MOH} at {point}", f"{best} at {point}"), (f"{best} at {point}", f"{worst} at {point}")]
        if f"{SCALE_MEAN} at {point}" in names:
            out.append((f"{SCALE_MOH} at {point}", f"{SCALE_MEAN} at {point}"))
    twice, names = "W=128, 2x steps", {r["name"] for r in runs}
    # does the widest point's plateau hold? (paired on the twice point's seeds)
    out += [(f"{h} at {twice}", f"{h} at W=128") for h in (*SCALE_SINGLES, SCALE_MOH)
            if {f"{h} at {twice}", f"{h} at W=128"} <= names]
    return out


def scale_figure(runs: list[dict], tasks: list[str], path=None) -> str:
    """One column per scale point: success against the single horizon with 95% intervals over the
    seeds, MoH {10, 20, 30} as a line with its band; rows: reach, push-park and the average. Drawn
    to `path` when one is given; returns the numbers it plots (kept in the PNG, see figures.py)."""
    points = list(dict.fromkeys(r["point"] for r in runs))
    rows = [t for t in ("reach", "push-park") if t in tasks] + ["average"]

    def stats(name, task):
        v = np.array([100 * (r["avg_success"] if task == "average" else r["success"][task]) for r in runs
                      if r["name"] == name])
        half = paired.half_width_over_seeds(v)
        return v.mean(), 0.0 if half is None else half, len(v)

    data = "\n".join(f"{p} | {b} | {t} | " + "{:.1f} ± {:.1f} ({})".format(*stats(f"{b} at {p}", t))
                     for p in points for t in rows for b in (*SCALE_SINGLES, SCALE_MOH))
    if path is None:
        return data
    plt = figures.pyplot()
    fig, axes = plt.subplots(len(rows), len(points), figsize=(2.4 * len(points), 2.2 * len(rows)), sharey=True,
                             squeeze=False)

    for i, task in enumerate(rows):
        for j, point in enumerate(points):
            ax = axes[i, j]
            hs = [int(h[2:]) for h in SCALE_SINGLES]
            m, h, n = zip(*(stats(f"{s} at {point}", task) for s in SCALE_SINGLES))
            ax.errorbar(hs, m, yerr=h, marker="o", color="black", capsize=3, label="single horizon")
            mm, mh, _ = stats(f"{SCALE_MOH} at {point}", task)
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
    figures.save_figure(fig, path, data)
    return data


def render_scale(rec: dict, cfg: dict, tasks: list[str]) -> str:
    gate = ["| scale point | " + " | ".join(f"h={h} (%)" for h in (10, 20, 30)) + " |", "| --- " * 4 + "|"]
    for g in rec["gate"]:
        cells = [f"{w:.1f}" + ("" if g["half95_pct"] is None else f" ± {h:.1f}")
                 for w, h in zip(g["weights_pct"], g["half95_pct"] or g["weights_pct"])]
        gate.append(f"| {g['point']} | " + " | ".join(cells) + " |")
    return (f"### Study `scale`: H = 10, 20, 30 and MoH {{10, 20, 30}} at each width and training length, fixed "
            f"execution of {cfg['n_exec']}, seeds {cfg['seeds']} (the twice-the-steps point: the first "
            f"{TWICE_SEEDS})\n\n{tables.success_table(rec['runs'], tasks)}\n\nThe gate of MoH {{10, 20, 30}} at each "
            "point: mean weight per horizon over the first 3 steps of its executed chunks, all tasks, ± the 95% "
            "interval over seeds (uniform: 33.3 at steps 1-10)\n\n" + "\n".join(gate) + "\n")
