"""The paper's claims, one line each, decided by paired comparisons on the toy's results.

Reading order: last, with `report.py`; nothing here is the method. Each claim of arXiv 2511.19433
that the toy can test becomes a paired difference of success (`paired.py`) between two policies
evaluated on the same episodes, with the sign the paper claims, the paper's own number, and a
verdict: "held" when the 95% interval lies on the claimed side of zero, "not held" when it lies
on the other side, "undecided" when it contains zero. A claim that needs a study the run did
not include says which command would decide it.
"""

from __future__ import annotations

import numpy as np

import paired

# (id, claim, a, b, task, claimed sign of a - b, the paper's number). C1-C4 come from the default
# run (train_toy.py); C5-C8 from `--study` results. The paper's numbers: Table horizon_study and
# Table 1 (pi0.5, LIBERO), Table ablation_horizon_gap, section "Effect of Dynamic Inference",
# Table ablation_fusion, Table temporal_ensemble, Table l1_error.
DEFAULT_CLAIMS = [
    ("C1a", "short horizon wins on the shortest task", "H=10", "H=30", "reach", +1,
     "Spatial: H=10 − H=30 = +0.2"),
    ("C1b", "long horizon wins on the longest task", "H=30", "H=10", "push-park", +1,
     "Long: H=30 − H=10 = +3.0"),
    ("C2", "MoH{10,20,30} beats every single horizon (the best one shown)", "MoH{10,20,30}", "best single",
     "average", +1, "98.3 − 97.7 (H=30) = +0.6"),
    ("C3", "dense MoH{3..30} beats MoH{10,20,30}", "MoH{3..30}", "MoH{10,20,30}", "average", +1,
     "d=3 99.0 − d=10 98.3 = +0.7"),
    ("C4", "dynamic inference (largest r) is not below fixed execution", "dynamic", "MoH{3..30}", "average", 0,
     "2.5× throughput, still above the baseline"),
]
STUDY_CLAIMS = [  # C5 is read as "every ablation row below the full MoH" (the order's strongest part)
    ("C5", "ablation order: full MoH > no L_bal > average fusion > reweighting > identical ≈ baseline",
     "ablations", "99.0 > 98.5 > 98.4 > 98.1 > 97.9 ≈ 97.7"),
    ("C6", "ATE hurts the longest task", "ate", "Long: 95.4 → 90.6"),
    ("C7", "the executed actions' error grows with the horizon", "l1-error", "Table l1_error"),
    ("C8", "MoH helps π_reg too", "regression", "95.2 → 96.4"),
]
NON_INFERIORITY = 0.02  # C4: "not below" is held when the interval's lower end is above -2 points


def default_comparisons(runs: list[dict], tasks: list[str]) -> list[dict]:
    """A default run's paired comparisons: every MoH set against every single horizon and the
    dense set against the sparse one, the best single horizon against the worst on each task,
    dynamic inference at each r against fixed execution (for the policies the run has)."""
    fixed = list(dict.fromkeys(r["name"] for r in runs if r["execution"] == "fixed"))
    singles = [n for n in fixed if len(next(r for r in runs if r["name"] == n)["horizons"]) == 1]
    mixtures = [n for n in fixed if n not in singles]
    out = [c for m in mixtures for s in singles for c in paired.compare(runs, m, s, tasks)]
    if {"MoH{3..30}", "MoH{10,20,30}"} <= set(mixtures):
        out += paired.compare(runs, "MoH{3..30}", "MoH{10,20,30}", tasks)
    if len(singles) > 1:
        out += paired.best_against_worst(runs, singles, tasks)
    dynamic = list(dict.fromkeys(r["name"] for r in runs if r["execution"] == "dynamic"))
    return out + [c for name in dynamic for c in paired.compare(runs, name, "MoH{3..30}", tasks)]


def decidable(result: dict) -> bool:
    """Whether the run has every policy and task C1-C4 compare (the default run's five policies,
    with dynamic inference, on the toy's tasks)."""
    names, tasks = {r["name"] for r in result["runs"]}, {*result["tasks"], "average"}
    if any(row[4] not in tasks for row in DEFAULT_CLAIMS):  # the claims name the toy's tasks
        return False
    return {"H=10", "H=20", "H=30", "MoH{10,20,30}", "MoH{3..30}"} <= names and any(
        r["execution"] == "dynamic" for r in result["runs"])


def _best_single(runs: list[dict]) -> str:
    singles = {r["name"] for r in runs if len(r["horizons"]) == 1 and r["execution"] == "fixed"}
    return max(sorted(singles), key=lambda n: np.mean([r["avg_success"] for r in runs if r["name"] == n]))


def default_claims(result: dict) -> list[dict]:
    """C1-C4 decided on a default run's results.json (any number of training seeds)."""
    runs, tasks, rows = result["runs"], result["tasks"], []
    dynamic = [r for r in runs if r["execution"] == "dynamic"]
    for cid, claim, a, b, task, sign, paper in DEFAULT_CLAIMS:
        if b == "best single":
            b = _best_single(runs)
        if a == "dynamic":
            r_max = max(r["r"] for r in dynamic)
            a = next(r["name"] for r in dynamic if r["r"] == r_max)
        (c,) = paired.compare(runs, a, b, tasks, only=[task])
        if sign == 0:  # non-inferiority
            verdict = ("held" if c["ci95"][0] > -NON_INFERIORITY else
                       "not held" if c["ci95"][1] < 0 else "undecided")
            thr = np.mean([r["throughput"] for r in runs if r["name"] == a])
            claim = f"{claim} (throughput {thr:.1f} against 5; margin −{100 * NON_INFERIORITY:.0f} points)"
        else:
            verdict = paired.verdict(c["ci95"], sign)
        rows.append({"id": cid, "claim": claim, "paper": paper, **c, "verdict": verdict})
    return rows


def evidence_needed(result: dict, row: dict, half_width: float = 0.02) -> str:
    """The training seeds (and episodes per task) that would bring this claim's interval to
    +-half_width, sized on this run's variance components (it needs >= 2 seeds)."""
    if len(result["config"]["seeds"]) < 2:
        return "needs a run of >= 2 seeds to estimate"
    tasks = result["tasks"]
    (_, a), (_, b) = paired.outcomes(result["runs"], row["a"], tasks), paired.outcomes(result["runs"], row["b"], tasks)
    if row["task"] != "average":
        a, b = a[..., tasks.index(row["task"])], b[..., tasks.index(row["task"])]
    plan = paired.plan_for_half_width(a, b, half_width)
    if plan is None:
        return "over 100 seeds even at 8 times the episodes"
    seeds, episodes = plan
    return f"{seeds} seeds" + ("" if episodes == a.shape[1] else f" × {episodes} episodes")


def _find(comparisons: list[dict], a: str, b: str, task: str) -> dict:
    return next(c for c in comparisons if c["a"] == a and c["b"] == b and c["task"] == task)


def _combined(verdicts: list[str]) -> str:
    """A claim made of several comparisons holds only if each part holds."""
    return "not held" if "not held" in verdicts else "held" if all(v == "held" for v in verdicts) else "undecided"


def study_claims(studies: dict) -> dict[str, dict]:
    """C5, C6 and C8 decided on a `--study` results.json's comparisons, C7 on its l1 errors (a
    t-interval over training seeds of the per-seed H=30 - H=10 error on held-out demonstrations,
    averaged over the tasks); each only where its study ran. id -> {"ours", "verdict"}."""
    rows, pts = {}, lambda c: f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"
    if "ablations" in studies:
        comps = studies["ablations"]["comparisons"]
        full = comps[0]["b"]  # every row is compared with the full MoH
        parts = [_find(comps, a, full, "average") for a in dict.fromkeys(c["a"] for c in comps)]
        rows["C5"] = {"ours": "; ".join(f"{c['a']} − full: {pts(c)}" for c in parts),
                      "verdict": _combined([paired.verdict(c["ci95"], -1) for c in parts])}
    if "ate" in studies:
        c = _find(studies["ate"]["comparisons"], "baseline H=30 + ATE", "baseline H=30", "push-park")
        rows["C6"] = {"ours": f"H=30 + ATE − H=30 on push-park: {pts(c)}", "verdict": paired.verdict(c["ci95"], -1)}
    if "l1-error" in studies:
        err = {(r["name"], r["split"]): np.mean(list(r["l1_cm"].values()), axis=0) for r in studies["l1-error"]["rows"]}
        d = err["H=30", "held-out"] - err["H=10", "held-out"]  # cm, one per training seed
        half = paired.t_quantile(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else np.inf
        ci = (d.mean() - half, d.mean() + half)
        rows["C7"] = {"ours": f"l1 error of the first 5 actions, H=30 − H=10, held-out: {d.mean():+.2f} cm "
                              f"[{ci[0]:+.2f}, {ci[1]:+.2f}]", "verdict": paired.verdict(ci, +1)}
    if "regression" in studies:
        parts = [c for c in studies["regression"]["comparisons"] if c["task"] == "average"]
        rows["C8"] = {"ours": "; ".join(f"{c['a']} − {c['b']}: {pts(c)}" for c in parts),
                      "verdict": _combined([paired.verdict(c["ci95"], +1) for c in parts])}
    return rows


def claims_markdown(result: dict, studies: dict | None = None) -> str:
    """The Claims table: the paper's claim, its number, ours with the 95% interval, the verdict,
    and the evidence (seeds, episodes) that an interval of +-2 points would take."""
    seeds = result["config"]["seeds"]
    lines = ["| | claim | paper | ours: a − b, points [95% interval] | verdict | evidence for ±2 points |",
             "| --- | --- | --- | --- | --- | --- |"]
    for row in default_claims(result):
        ours = (f"{row['a']} − {row['b']} on {row['task']}: {100 * row['diff']:+.1f} "
                f"[{100 * row['ci95'][0]:+.1f}, {100 * row['ci95'][1]:+.1f}]")
        lines.append(f"| {row['id']} | {row['claim']} | {row['paper']} | {ours} | **{row['verdict']}** | "
                     f"{evidence_needed(result, row)} |")
    decided = study_claims(studies or {})
    for cid, claim, study, paper in STUDY_CLAIMS:
        row = decided.get(cid)
        lines.append(f"| {cid} | {claim} | {paper} | {row['ours']} | **{row['verdict']}** | — |" if row else
                     f"| {cid} | {claim} | {paper} | not decided by this run: `--study {study}` | — | — |")
    spread = "episodes only (one training seed)" if len(seeds) == 1 else f"{len(seeds)} training seeds and the episodes"
    return ("\n".join(lines) + f"\n\nTraining seeds {seeds}, {result['config']['episodes_per_task']} episodes per "
            f"task; intervals over {spread} (`paired.py`).\n")


if __name__ == "__main__":
    import json
    import sys
    from pathlib import Path

    if len(sys.argv) not in (2, 3) or not all(Path(f).is_file() for f in sys.argv[1:]):
        raise SystemExit("usage: python claims.py RESULTS_JSON [STUDIES_JSON]  (a default run's results.json and, "
                         "for C5-C8, a --study run's on the same episodes; prints the Claims table)")
    studies = json.loads(Path(sys.argv[2]).read_text())["studies"] if len(sys.argv) == 3 else None
    print(claims_markdown(json.loads(Path(sys.argv[1]).read_text()), studies), end="")
