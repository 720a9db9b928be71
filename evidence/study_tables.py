"""The tables of a `--study` run: each study's record as markdown, and the paired comparisons it reports.

Reading order: with `tables.py`, after the studies themselves (`experiment/studies.py`), whose
records these functions read; nothing here trains or evaluates. `complete` adds to a study's
record what is computed from its runs (the paired comparisons of `pairs`, the scale study's gate
mean and interval), `markdown` makes a run's results.md from its results.json, so a committed
result remakes its page.
"""

from __future__ import annotations

import numpy as np

from evidence import claims, paired, tables
from experiment.registry import (ABLATIONS, ATE_POLICIES, DENSE, DENSITY, MAX_HORIZON, REGRESSION_POLICIES,
                                 SCALE_MEAN, SCALE_MOH, SCALE_SINGLES, TWICE, TWICE_SEEDS, at_point, ate_label,
                                 fixed_label, regression_label)


def render_l1_error(rec: dict, cfg: dict, tasks: list[str]) -> str:
    head = "| policy | demos | " + " | ".join(tasks) + " | average |\n" + "| --- " * (len(tasks) + 3) + "|\n"
    lines = []
    for row in rec["rows"]:
        vals = [row["l1_cm"][t] for t in tasks]
        avg = np.mean(vals, axis=0)
        cells = [f"{np.mean(v):.2f} ± {np.std(v):.2f}" for v in vals] + [f"{np.mean(avg):.2f} ± {np.std(avg):.2f}"]
        lines.append(f"| {row['name']} | {row['split']} | " + " | ".join(cells) + " |")
    return (f"### Study `l1-error`: mean l1 error (cm) of the first 5 predicted actions, {rec['demos_per_task']} demos "
            f"per task, mean ± std over seeds {cfg['seeds']}\n\n{head}" + "\n".join(lines) + "\n")


def render_thresholds(rec: dict, cfg: dict, tasks: list[str]) -> str:
    lines = [f"| {s['replan']} | {s['env_step']} | {s['k_exec']} | {s['threshold']:.4f} |" for s in rec["steps"]]
    return (f"### Study `thresholds`: one `{rec['task']}` rollout (episode seed {rec['episode']}) of {DENSE}, "
            f"dynamic inference r={rec['r']}, n={cfg['dynamic_n']}, m={cfg['dynamic_m']}; success: {rec['success']}\n\n"
            "| replanning step | env step | executed actions | threshold |\n| --- | --- | --- | --- |\n"
            + "\n".join(lines) + "\n")


def render_gate_weights(rec: dict, cfg: dict, tasks: list[str]) -> str:
    hs = rec["horizons"]
    head = ("| variant | task | " + " | ".join(f"h={h}" for h in hs) + " | max std |\n"
            + "| --- " * (len(hs) + 3) + "|\n")
    lines = [f"| {r['variant']} | {r['task']} | " + " | ".join(f"{w:.2f}" for w in r["weights_pct"])
             + f" | {max(r['std_pct']):.2f} |" for r in rec["rows"]]
    return (f"### Study `gate-weights`: mean gate weight (%) per horizon over the first {rec['steps']} steps of each "
            f"chunk, fixed execution of {cfg['n_exec']}, mean over seeds {cfg['seeds']} (max std: the "
            f"largest std over seeds in the row)\n\n{head}" + "\n".join(lines) + "\n")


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


def gate_summary(point: str, per_seed: dict[int, list[float]]) -> dict:
    """A scale point's gate record: each seed's mean weight per horizon (%), their mean and 95%
    half-width over the seeds (None for one seed); per seed, so that batches merge exactly."""
    seeds, w = sorted(per_seed), np.array([per_seed[s] for s in sorted(per_seed)])
    half = paired.half_width_over_seeds(w)
    return {"point": point, "weights_pct": w.mean(axis=0).tolist(), "half95_pct": None if half is None else half.tolist(),
            "seeds": seeds, "per_seed_pct": w.tolist()}


def scale_pairs(runs: list[dict]) -> list[tuple[str, str]]:
    out = []
    for point in dict.fromkeys(r["point"] for r in runs):
        names = {r["name"] for r in runs if r["point"] == point}
        best = claims.best_single_at(runs, point)
        worst = min(SCALE_SINGLES, key=lambda h: np.mean([r["avg_success"] for r in runs
                                                          if r["name"] == at_point(h, point)]))
        out += [(at_point(SCALE_MOH, point), at_point(best, point)), (at_point(best, point), at_point(worst, point))]
        if at_point(SCALE_MEAN, point) in names:
            out.append((at_point(SCALE_MOH, point), at_point(SCALE_MEAN, point)))
    names = {r["name"] for r in runs}
    # does the widest point's plateau hold? (paired on the twice point's seeds)
    out += [(at_point(h, TWICE), at_point(h, "W=128")) for h in (*SCALE_SINGLES, SCALE_MOH)
            if {at_point(h, TWICE), at_point(h, "W=128")} <= names]
    return out


def pairs(study: str, runs: list[dict]) -> list[tuple[str, str]]:
    """The (a, b) policies whose paired difference a - b a study reports (paired.py)."""
    names = list(dict.fromkeys(r["name"] for r in runs))
    if study == "dynamic":
        return [(n, fixed_label(DENSE, 5)) for n in names if n != fixed_label(DENSE, 5)]
    if study == "ate":
        (_, base), (_, dense) = ATE_POLICIES
        return [(ate_label(base), base), (ate_label(dense), dense), (dense, base)]
    if study == "regression":
        return [(regression_label(DENSE), regression_label(b)) for b in REGRESSION_POLICIES if b != DENSE]
    if study == "ablations":
        return [(n, ABLATIONS[-1][0]) for n, _ in ABLATIONS[:-1]]
    if study == "density":
        return [(n, DENSITY[0][0]) for n, _ in DENSITY[1:]] + [(n, DENSITY[3][0]) for n, _ in DENSITY[1:] if n != DENSITY[3][0]]
    if study == "scale":
        return scale_pairs(runs)
    if study == "max-horizon":
        return [(MAX_HORIZON[i + 1][0], MAX_HORIZON[i][0]) for i in range(0, len(MAX_HORIZON), 2)]
    return []


def comparisons(study: str, runs: list[dict], tasks: list[str]) -> list[dict]:
    """The paired differences a study reports on its runs: `pairs`, on every task and the average,
    each on the training seeds both policies hold (the scale study's twice-the-steps point trains
    only the first three)."""
    def both(a, b):
        common = {r["seed"] for r in runs if r["name"] == a} & {r["seed"] for r in runs if r["name"] == b}
        return [r for r in runs if r["name"] in (a, b) and r["seed"] in common]
    return [c for a, b in pairs(study, runs) for c in paired.compare(both(a, b), a, b, tasks)]


def complete(study: str, record: dict, tasks: list[str]) -> dict:
    """A study's record as results.json holds it: the scale study's gate with its mean and
    interval over seeds (`gate_summary`), then the paired comparisons the study reports."""
    if study == "scale":
        record["gate"] = [gate_summary(g["point"], dict(zip(g["seeds"], g["per_seed_pct"]))) for g in record["gate"]]
    if pairs(study, record.get("runs", [])):
        record["comparisons"] = comparisons(study, record["runs"], tasks)
    return record


def runs_table(name: str, title: str):
    """The render function of a study whose record is its runs: a heading, then the success table.
    `title` is formatted with the run's config and the record (e.g. "{n_exec}")."""
    def render(rec: dict, cfg: dict, tasks: list[str]) -> str:
        return (f"### Study `{name}`: {title.format(**cfg, **rec)}, seeds {cfg['seeds']}\n\n"
                f"{tables.success_table(rec['runs'], tasks)}\n")
    return render


RENDER = {"dynamic": runs_table("dynamic", "fixed prefixes against Algorithm 1 (n={dynamic_n}, m={dynamic_m})"),
          "l1-error": render_l1_error, "thresholds": render_thresholds,
          "ate": runs_table("ate", "adaptive temporal ensemble (alpha={alpha}, K={k}) against MoH"),
          "regression": runs_table("regression", "one-step L1 regression policies (pi_reg), fixed execution of {n_exec}"),
          "ablations": runs_table("ablations", "mixture and balance variants at H_max = 30, stride 3, fixed "
                                               "execution of {n_exec}"),
          "density": runs_table("density", "H_max = 30 with horizon stride d, fixed execution of {n_exec}"),
          "max-horizon": runs_table("max-horizon", "10 horizon groups with H_max = 10, 30, 50 against single "
                                                   "horizons, fixed execution of {n_exec}"),
          "gate-weights": render_gate_weights, "scale": render_scale}


def markdown(result: dict) -> str:
    """results.md of a --study run, made from its results.json (so a committed result remakes its page)."""
    cfg, tasks, sections = result["config"], result["tasks"], []
    for name, rec in result["studies"].items():
        md = RENDER[name](rec, cfg, tasks)
        if "comparisons" in rec:  # merged scale batches may pair different seeds row by row
            n = sorted({c["seeds"] for c in rec["comparisons"]})
            over = f"the {n[0]} training seed(s)" if len(n) == 1 else "each row's training seeds (its last column)"
            md += (f"\nPaired differences of success (points, a − b, 95% interval over {over} and the episodes; "
                   f"see paired.py):\n\n{tables.comparison_table(rec['comparisons'], tasks, rec['runs'], len(n) > 1)}\n")
        sections.append(md)
    return "\n".join(sections) + f"\nwall time: {result['wall_seconds']:.0f} s\n"


