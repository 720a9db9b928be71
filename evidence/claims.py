"""The paper's claims, one line each, decided by paired comparisons on the toy's results.

Reading order: after `paired.py`, with `tables.py`; nothing here is the method. Each claim of arXiv 2511.19433
that the toy can test becomes a paired difference of success (`paired.py`) between two policies
evaluated on the same episodes, with the direction the paper claims, the paper's own number, and
a verdict read off the 95% interval against the margin delta (`paired.MARGIN`, fixed before the
decisive runs): "held", "not held", "level" (inside +-delta) or "undecided" (`paired.verdict`).
These rows are the pre-named primary comparisons; every other interval on the pages is
exploratory, and no verdict is read off a task a claim does not name. A claim that needs a study
the run did not include says which command would decide it. On the decisive episodes a study row
reads "interim" (no verdict) until all of its planned seeds are in (`PLANNED_SEEDS`).
"""

from __future__ import annotations

import numpy as np

from evidence import comparable, family, paired
from experiment.registry import (ABLATIONS, ATE_POLICIES, DENSE, H10, H20, H30, MATCHED, MOH3, REGRESSION_POLICIES,
                                 SCALE_SINGLES, TWICE_SEEDS, at_point, ate_label, regression_label)

BASELINE = H30
CEILING = "uninformative (ceiling)"
"""The verdict of a claim read on a task where both of its policies are at a ceiling or a floor
(`paired.at_ceiling`) and the interval is level or undecided: the task cannot tell."""
ATE_BASELINE = ATE_POLICIES[0][1]  # "baseline H=30": the temporal-ensemble study's label of H=30

# (id, claim, a, b, task, claimed sign of a - b, kind of claim, the paper's number). C1-C4 come from
# the default run (train_toy.py); C5-C8 from `--study` results. The paper's numbers: Table
# horizon_study and Table 1 (pi0.5, LIBERO), Table ablation_horizon_gap, section "Effect of Dynamic
# Inference" (its baseline is the single-horizon pi0.5 at H_max = 30), Table ablation_fusion,
# Table temporal_ensemble, Table l1_error.
DEFAULT_CLAIMS = [
    ("C1a", "short horizon wins on the shortest task", H10, H30, "reach", +1, "superior",
     "Spatial: H=10 − H=30 = +0.2"),
    ("C1b", "long horizon wins on the longest task", H30, H10, "push-park", +1, "superior",
     "Long: H=30 − H=10 = +3.0"),
    ("C2", "MoH{10,20,30} beats every single horizon (the best one shown)", MOH3, "best single",
     "average", +1, "superior", "98.3 − 97.7 (H=30) = +0.6"),
    ("C3", "dense MoH{3..30} beats MoH{10,20,30}", DENSE, MOH3, "average", +1, "superior",
     "d=3 99.0 − d=10 98.3 = +0.7"),
    ("C4", "dynamic inference (largest r) is not below the single-horizon baseline", "dynamic", BASELINE,
     "average", +1, "non-inferior", "2.5× throughput, still above the baseline"),
    ("C4b", "dynamic inference (largest r) beats fixed execution of about its throughput", "dynamic", MATCHED,
     "average", +1, "superior", "dynamic above fixed prefixes at every throughput (Fig. dynamic)"),
]
STUDY_CLAIMS = [
    ("C5", "ablation order: full MoH > no L_bal > average fusion > reweighting > identical ≈ baseline",
     "ablations", "99.0 > 98.5 > 98.4 > 98.1 > 97.9 ≈ 97.7"),
    ("C6", "ATE hurts the longest task", "ate", "Long: 95.4 → 90.6"),
    ("C7", "the executed actions' error grows with the horizon", "l1-error", "Table l1_error"),
    ("C8", "MoH helps π_reg too", "regression", "95.2 → 96.4"),
    ("C9", "(ours) at every scale point MoH{10,20,30} is at least level with that point's best single horizon",
     "scale", "not in the paper: its policies are one scale"),
]
# C5's order, read pair by pair (the rows of registry.ABLATIONS from the full MoH down), then
# identical ≈ baseline.
C5_ORDER = [label for label, _ in ABLATIONS[:0:-1]]
C5_LEVEL = (ABLATIONS[1][0], ABLATIONS[0][0])
# The decisive runs' plan (results/plan.json): their episodes (from seed DECISIVE_EVAL_SEED), each
# row's planned training seeds, and the scale points planned on the first three of C9's. Until a
# row's planned seeds are all in it reads "interim": the differences so far and no verdict, so that
# no verdict is read off the batches that happen to be in. Elsewhere a study row is read on the
# seeds its run has.
DECISIVE_EVAL_SEED = comparable.PLAN["decisive_eval_seed"]
PLANNED_SEEDS = {row: tuple(seeds) for row, seeds in comparable.PLAN["planned_seeds"].items()}
C9_THREE_SEED_POINTS = tuple(comparable.PLAN["c9_three_seed_points"])
# The points C9 is read on: the issue's widths and its third of the compute. Twice the steps is the
# plateau check beside them, exploratory (2026-12-19, before any W=128 result: one of its policies
# trains longer than a sitting here; docs/decisions.md, "C9 in batches of scale points").
C9_POINTS = ("W=16", "W=32", "W=64", "W=128", "W=32, 1/3 steps")


def default_comparisons(runs: list[dict], tasks: list[str], n_exec: int) -> list[dict]:
    """A default run's paired comparisons (exploratory beside the claims): every MoH set against
    every single horizon and the dense set against the sparse one, all with fixed execution of
    n_exec; the best single horizon against the worst on each task; dynamic inference at each r
    against fixed execution of n_exec, of about its throughput, and the baseline."""
    fixed = list(dict.fromkeys(r["name"] for r in runs if r["execution"] == "fixed" and r["n_exec"] == n_exec))
    singles = [n for n in fixed if len(next(r for r in runs if r["name"] == n)["horizons"]) == 1]
    mixtures = [n for n in fixed if n not in singles]
    out = [c for m in mixtures for s in singles for c in paired.compare(runs, m, s, tasks)]
    if {DENSE, MOH3} <= set(mixtures):
        out += paired.compare(runs, DENSE, MOH3, tasks)
    if len(singles) > 1:
        out += paired.best_against_worst(runs, singles, tasks)
    names = {r["name"] for r in runs}
    for name in dict.fromkeys(r["name"] for r in runs if r["execution"] == "dynamic"):
        out += [c for b in (DENSE, MATCHED, BASELINE) if b in names for c in paired.compare(runs, name, b, tasks)]
    return out


NEEDED = (H10, H20, H30, MOH3, DENSE, MATCHED)


def missing_for_claims(result: dict) -> list[str]:
    """What C1-C4 need that this default run lacks: its five policies with dynamic inference and
    the fixed-10 run of MoH{3..30}, on the toy's tasks ([] if it has everything)."""
    names = {r["name"] for r in result["runs"]}
    missing = [n for n in NEEDED if n not in names]
    if not any(r["execution"] == "dynamic" for r in result["runs"]):
        missing.append("dynamic inference")
    tasks = {*result["tasks"], "average"}
    missing += [f"task {t}" for t in dict.fromkeys(row[4] for row in DEFAULT_CLAIMS) if t not in tasks]
    return missing


def decidable(result: dict) -> bool:
    return not missing_for_claims(result)


def _best_single(runs: list[dict], n_exec: int) -> str:
    singles = {r["name"] for r in runs if len(r["horizons"]) == 1 and r["execution"] == "fixed"
               and r["n_exec"] == n_exec}
    return max(sorted(singles), key=lambda n: np.mean([r["avg_success"] for r in runs if r["name"] == n]))


def default_claims(result: dict, task_of: dict | None = None, primary: bool = True) -> list[dict]:
    """C1-C4 decided on a default run's results.json (any number of training seeds); `task_of`
    maps the toy's tasks that C1 names to this benchmark's (the mazes: `MAZE_TASKS`). Each row's
    "family" is its family-wise verdict (`family.adjust`) if it is one of `family.FAMILY` and
    `primary` (the toy's table; the mazes are secondary), else None."""
    runs, tasks, rows, n_exec = result["runs"], result["tasks"], [], result["config"]["n_exec"]
    dynamic = [r for r in runs if r["execution"] == "dynamic"]
    throughput = lambda name: np.mean([r["throughput"] for r in runs if r["name"] == name])  # noqa: E731
    for cid, claim, a, b, task, sign, kind, paper in DEFAULT_CLAIMS:
        if b == "best single":
            b = _best_single(runs, n_exec)
        if a == "dynamic":
            r_max = max(r["r"] for r in dynamic)
            a = next(r["name"] for r in dynamic if r["r"] == r_max)
            claim = f"{claim} (throughput {throughput(a):.1f} against {throughput(b):.0f})"
        task = (task_of or {}).get(task, task)
        (c,) = paired.compare(runs, a, b, tasks, only=[task])
        ceiling = task != "average" and paired.at_ceiling(runs, (a, b), task)
        rows.append({"id": cid, "claim": claim, "paper": paper, "kind": kind, "sign": sign, **c,
                     "verdict": at_ceiling_reads(paired.verdict(c["ci95"], sign, kind), ceiling), "ceiling": ceiling})

    adjusted = family.adjust(rows, lambda row: _outcomes_of(result, row)) if primary else {}
    for row in rows:
        row["family"] = adjusted.get(row["id"])  # None: a secondary row
    return rows


def at_ceiling_reads(verdict: str, ceiling: bool) -> str:
    """A verdict read on a task at a ceiling: level or undecided there is `CEILING` (no room for the
    claimed difference to show); a decided one stands."""
    return CEILING if ceiling and verdict in ("level", "undecided") else verdict


def _outcomes_of(result: dict, row: dict):
    """A claim row's outcomes (a, b), (S, E, T) on the average or (S, E) on its task."""
    runs, tasks = result["runs"], result["tasks"]
    (_, oa), (_, ob) = paired.outcomes(runs, row["a"], tasks), paired.outcomes(runs, row["b"], tasks)
    if row["task"] == "average":
        return oa, ob
    return oa[..., tasks.index(row["task"])], ob[..., tasks.index(row["task"])]


def evidence_needed(runs: list[dict], tasks: list[str], row: dict, half_width: float = paired.MARGIN / 2) -> str:
    """For a row its seeds leave undecided: the training seeds (and episodes per task) that would
    bring its interval to +-half_width on this run's variance components, and how soft that is
    (the plan at the ends of the seed variance's 95% interval)."""
    if row["verdict"] not in ("undecided",):
        return "—"
    (seeds, a), (_, b) = paired.outcomes(runs, row["a"], tasks), paired.outcomes(runs, row["b"], tasks)
    if len(seeds) < 2:
        return "needs a run of >= 2 seeds to estimate"
    if row["task"] != "average":
        a, b = a[..., tasks.index(row["task"])], b[..., tasks.index(row["task"])]
    if not (a - b).any():
        return "no difference observed on any episode: cannot be sized"
    say = lambda plan: ("over 100 seeds" if plan is None else  # noqa: E731
                        f"{plan[0]} seeds" + ("" if plan[1] == a.shape[1] else f" × {plan[1]} episodes"))
    low, mid, high = paired.plan_range(a, b, half_width)
    if low == mid:  # the seed variance's estimate is at (or near) its floor of 0: its range moves the plan up only
        return f"{say(mid)} (95 % range of the seed variance: no fewer, up to {say(high)})"
    return f"{say(mid)} (95 % range of the seed variance: {say(low)} to {say(high)})"


def _pts(c: dict) -> str:
    return f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"


def _combined(verdicts: list[str]) -> str:
    """A claim made of several comparisons: held only if every part holds, not held if one is
    not held, level if every part is held or level, else undecided."""
    if "not held" in verdicts:
        return "not held"
    if all(v == "held" for v in verdicts):
        return "held"
    return "level" if all(v in ("held", "level") for v in verdicts) else "undecided"


def _sized(runs: list[dict], parts: list[tuple[dict, str]], task: str = "average") -> str:
    """`evidence_needed` for each undecided part (comparison, verdict) of a study's claim, named by
    its policies when the claim has several parts; "—" when none is undecided."""
    tasks = list(runs[0]["outcomes"])
    sized = [(c, evidence_needed(runs, tasks, {"a": c["a"], "b": c["b"], "task": task, "verdict": v}))
             for c, v in parts if v == "undecided"]
    if not sized:
        return "—"
    if len(parts) == 1:
        return sized[0][1]
    return "; ".join(f"{c['a']} − {c['b']}: {e}" for c, e in sized)


def _row(parts: list[tuple[str, str]], evidence: str = "—") -> dict:
    """A study claim's row from its parts (text, verdict): each part's verdict named where there
    are several, the claim's combined (`_combined`); "so_far" is the text without verdicts."""
    return {"ours": "; ".join(f"{t} ({v})" if len(parts) > 1 else t for t, v in parts),
            "so_far": "; ".join(t for t, _ in parts), "verdict": _combined([v for _, v in parts]), "evidence": evidence,
            "parts": parts}


def interim(row: dict, status: str) -> dict:
    """A row whose planned seeds are not all in: what it has so far, and no verdict."""
    return {"ours": f"interim: {status}; so far: {row['so_far']}", "so_far": row["so_far"], "verdict": "interim",
            "evidence": "—", "parts": row["parts"]}


def study_claims(studies: dict, seeds=(), plan: dict | None = None) -> dict[str, dict]:
    """C5, C6, C8 and C9 decided on a `--study` results.json's runs, C7 on its l1 errors (a
    t-interval over training seeds of the per-seed H=30 - H=10 error on held-out demonstrations,
    averaged over the tasks); each only where its study ran. A row whose `plan` (claim -> planned
    seeds) lists a seed the run's `seeds` lack is interim; C9 is interim until every scale point
    holds its planned seeds (no plan: every seed its runs hold). id -> {"ours", "so_far", "verdict", "evidence"}."""
    plan, rows = plan or {}, {}
    if "ablations" in studies:
        runs = studies["ablations"]["runs"]
        tasks = list(runs[0]["outcomes"])
        order = [(a, b, "superior") for a, b in zip(C5_ORDER, C5_ORDER[1:])] + [(*C5_LEVEL, "level")]
        parts = [(paired.compare(runs, a, b, tasks, only=["average"])[0], kind) for a, b, kind in order]
        verdicts = [paired.verdict(c["ci95"], +1, kind) for c, kind in parts]
        rows["C5"] = _row([(f"{c['a']} − {c['b']}: {_pts(c)}", v) for (c, _), v in zip(parts, verdicts)],
                          _sized(runs, [(c, v) for (c, _), v in zip(parts, verdicts)]))
    if "ate" in studies:
        runs = studies["ate"]["runs"]
        (c,) = paired.compare(runs, ate_label(ATE_BASELINE), ATE_BASELINE, list(runs[0]["outcomes"]), only=["push-park"])
        v = paired.verdict(c["ci95"], -1)
        rows["C6"] = _row([(f"H=30 + ATE − H=30 on push-park: {_pts(c)}", v)], _sized(runs, [(c, v)], "push-park"))
    if "l1-error" in studies:
        err = {(r["name"], r["split"]): np.mean(list(r["l1_cm"].values()), axis=0) for r in studies["l1-error"]["rows"]}
        d = err[H30, "held-out"] - err[H10, "held-out"]  # cm, one per training seed
        half = paired.half_width_over_seeds(d)
        half = np.inf if half is None else half
        ci = (d.mean() - half, d.mean() + half)
        rows["C7"] = _row([(f"l1 error of the first 5 actions, H=30 − H=10, held-out: {d.mean():+.2f} cm "
                            f"[{ci[0]:+.2f}, {ci[1]:+.2f}]", paired.verdict(ci, +1, margin=0.0))])
    if "regression" in studies:
        runs = studies["regression"]["runs"]
        tasks = list(runs[0]["outcomes"])
        parts = [paired.compare(runs, regression_label(DENSE), regression_label(b), tasks, only=["average"])[0]
                 for b in REGRESSION_POLICIES if b != DENSE]
        verdicts = [paired.verdict(c["ci95"], +1) for c in parts]
        rows["C8"] = _row([(f"{c['a']} − {c['b']}: {_pts(c)}", v) for c, v in zip(parts, verdicts)],
                          _sized(runs, list(zip(parts, verdicts))))
    if "scale" in studies:
        rows["C9"] = _scale_claim(studies["scale"]["runs"], studies["scale"]["points"], plan.get("C9"))
    for cid in [c for c in rows if c != "C9" and not set(plan.get(c, ())) <= set(seeds)]:
        rows[cid] = interim(rows[cid], f"training seed{'s' * (len(seeds) > 1)} {seed_list(seeds)} of the planned "
                                       f"{seed_list(plan[cid])}")
    return rows


def _scale_claim(runs: list[dict], points: list[str], seeds=None) -> dict:
    """C9: at each of C9_POINTS, MoH{10,20,30} - that point's best single horizon, non-inferior
    within delta; interim until every one holds `seeds` (on the decisive plan, the first three at
    W=128: C9_THREE_SEED_POINTS)."""

    tasks, parts = list(runs[0]["outcomes"]), []
    plan, seeds = seeds is not None, sorted(seeds if seeds is not None else {r["seed"] for r in runs})
    seeds_at = {p: sorted({r["seed"] for r in runs if r["point"] == p}) for p in C9_POINTS}
    planned = {p: seeds[:TWICE_SEEDS] if plan and p in C9_THREE_SEED_POINTS else seeds for p in C9_POINTS}
    complete = [p for p in planned if set(planned[p]) <= set(seeds_at[p])]
    done = len(complete) == len(planned)
    for point in (p for p in points if p in C9_POINTS and seeds_at[p]):
        best = best_single_at(runs, point)
        (c,) = paired.compare(runs, at_point(MOH3, point), at_point(best, point), tasks, only=["average"])
        which = "" if done else f" (seed{'s' * (len(seeds_at[point]) > 1)} {seed_list(seeds_at[point])})"
        parts.append((c, f"{point}{which}: − {best} {_pts(c)}",
                      paired.verdict(c["ci95"], +1, "non-inferior")))
    row = _row([(text, v) for _, text, v in parts], _sized(runs, [(c, v) for c, _, v in parts]) if done else "—")
    if done:
        return row
    short = [p for p in planned if planned[p] != seeds]
    fewer = f"; {seed_list(planned[short[0]])} at {' and '.join(short)}" if short else ""
    return interim(row, f"{len(complete)} of {len(planned)} points have their planned seeds ({seed_list(seeds)}{fewer})")


def seed_list(seeds) -> str:
    """Training seeds as a reader writes them: "0–4" for a run of consecutive seeds, else "0, 2"."""
    seeds = sorted(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


def best_single_at(runs: list[dict], point: str) -> str:
    """The single horizon with the highest mean average success at a scale point (picked after the
    fact, so the winner's curse favours it against MoH)."""
    singles = [h for h in SCALE_SINGLES if any(r["name"] == at_point(h, point) for r in runs)]
    return max(singles, key=lambda h: np.mean([r["avg_success"] for r in runs if r["name"] == at_point(h, point)]))


def _header(family_column: bool = True) -> list[str]:
    fam = [f"family-wise ({', '.join(family.FAMILY)}, Holm)"] if family_column else []
    cols = ["", "claim", "paper", "ours: a − b, points [95% interval]", "verdict", *fam,
            f"seeds for ±{100 * paired.MARGIN / 2:.0f} point"]
    return ["| " + " | ".join(cols) + " |", "| " + " | ".join(["---"] * len(cols)) + " |"]


def family_cell(row: dict | None) -> str:
    """A row's family-wise verdict with Holm's adjusted p, or "secondary" for a row outside the family."""
    if row is None:
        return "secondary"
    return f"**{row['verdict']}** (Holm p = {row['p_holm']:.3f})"


def _default_lines(result: dict, rows: list[dict], primary: bool = True) -> list[str]:
    """The Claims table's lines of `rows` (`default_claims` of `result`)."""
    out = []
    for row in rows:
        ours = f"{row['a']} − {row['b']} on {row['task']}: {_pts(row)}" + (" ‡" if row["ceiling"] else "")
        fam = [family_cell(row["family"])] if primary else []
        out.append("| " + " | ".join([row["id"], row["claim"], row["paper"], ours, f"**{row['verdict']}**", *fam,
                                      evidence_needed(result["runs"], result["tasks"], row)]) + " |")
    return out


def _spread(cfg: dict) -> str:
    seeds = cfg["seeds"]
    return (f"training seed {seeds[0]}, episodes only" if len(seeds) == 1
            else f"{len(seeds)} training seeds ({seeds[0]}–{seeds[-1]}) and the episodes")


def _group_spread(group: dict) -> str:
    """_spread of a study result, unless it is scale batches whose points hold different seeds so far:
    then each point's row names its own."""
    scale = group["studies"].get("scale")
    if scale is not None:
        per_point = {}
        for r in scale["runs"]:
            per_point.setdefault(r["point"], set()).add(r["seed"])
        if len({frozenset(s) for s in per_point.values()}) > 1:
            return "each point's training seeds (named in its row) and the episodes"
    return _spread(group["config"])


# PointMaze's Claims table (fixed 2026-12-18, before any maze run of the plateau recipe; docs/decisions.md):
# C1-C4 on Medium and Large joined (`merge.merge_tasks`), C1a on the shorter maze, C1b on the longer,
# C2-C4b on the average over the two mazes.
MAZE_TASKS = {"reach": "Medium", "push-park": "Large"}


def maze_claims_markdown(result: dict | None, missing: list[str] = ()) -> str:
    """C1-C4 on PointMaze: `result` holds Medium and Large joined (runs, tasks, config); None with
    `missing` (what is not in yet: a maze folder, and what it holds) gives the table as one row saying so."""
    lines = _header(family_column=False)
    if result is None:
        lines.append("| C1–C4 | the toy's C1a–C4b, C1a on Medium and C1b on Large | as the toy's | not read yet | — | — |")
        return ("\n".join(lines) + "\n\nPointMaze Medium and Large, read once both hold their planned training seeds; "
                "not yet: " + ", ".join(missing) + ".\n")
    if sorted(result["tasks"]) != sorted(MAZE_TASKS.values()):
        raise ValueError(f"result: expected the mazes {sorted(MAZE_TASKS.values())} joined, got tasks {result['tasks']}")
    cfg = result["config"]
    lines += _default_lines(result, default_claims(result, MAZE_TASKS, primary=False), primary=False)
    return ("\n".join(lines) + f"\n\nPointMaze Medium and Large, {cfg['episodes_per_task']} episodes per maze from "
            f"seed {cfg['eval_seed']}; C1a on the shorter maze, C1b on the longer, the rest on the average over the "
            f"two; intervals over {_spread(cfg)} (`evidence/paired.py`); δ = {100 * paired.MARGIN:.0f} points, as the toy's.\n")


def claims_markdown(result: dict, studies_results: list[dict] = ()) -> str:
    """The Claims table: the paper's claim, its number, ours with the 95% interval, the verdict,
    and, for an undecided row, the evidence (seeds, episodes) an interval of +-delta/2 would take.
    `studies_results` are `--study` runs' results.json on the same episodes and config, each on
    training seeds of its own (studies run apart); no claim may be decided by two of them."""
    decided, seeds_of = {}, []
    for group in studies_results:
        decisive = group["config"].get("eval_seed") == DECISIVE_EVAL_SEED
        rows = study_claims(group["studies"], group["config"]["seeds"], PLANNED_SEEDS if decisive else None)
        if set(rows) & set(decided):
            raise ValueError(f"studies_results: {sorted(set(rows) & set(decided))} decided by two study results")
        decided.update(rows)
        if rows:
            seeds_of.append((sorted(rows), group))
    cfg = result["config"]
    delta = 100 * paired.MARGIN
    default_rows = default_claims(result)
    lines = _header() + _default_lines(result, default_rows)
    for cid, claim, study, paper in STUDY_CLAIMS:
        row = decided.get(cid)
        lines.append(f"| {cid} | {claim} | {paper} | {row['ours']} | **{row['verdict']}** | secondary | "
                     f"{row.get('evidence', '—')} |" if row else
                     f"| {cid} | {claim} | {paper} | not decided by this run: `--study {study}` | — | secondary | — |")

    source = "; ".join([f"C1–C4: {_spread(cfg)}"] + [f"{', '.join(ids)}: {_group_spread(g)}" for ids, g in seeds_of])
    return ("\n".join(lines) + f"\n\n{cfg['episodes_per_task']} episodes per task from seed {cfg['eval_seed']}; "
            f"intervals over {source} (`evidence/paired.py`); δ = {delta:.0f} points: **level** means the interval lies "
            "inside ±δ (for C5's last part, equality is the claim)"
            + ("; **interim**: the row's planned training seeds are not all in, so no verdict is read yet"
               if any(row["verdict"] == "interim" for row in decided.values()) else "")
            + (f"; ‡ both policies at ≥ {100 * paired.CEILING:.0f} % (or ≤ {100 - 100 * paired.CEILING:.0f} %) on the "
               f"task, a ceiling: a level or undecided interval there reads **{CEILING}**"
               if any(row["ceiling"] for row in default_rows) else "")
            + f". The family-wise column reads {', '.join(family.FAMILY)} together by Holm's step-down at "
            f"{100 * (1 - family.ALPHA):.0f} % family-wise (docs/decisions.md, \"The primary family\"); every other "
            "row is secondary, read at its own 95 %, and every other interval on the pages is exploratory.\n")


def family_markdown(result: dict) -> str:
    """The primary family's step-down on a default run: each row's raw 95 % interval and verdict,
    its decision p, the confidence its family verdict was read at, Holm's adjusted p and that
    verdict; then, as a check on the choice of family, the same step-down over all of C1a-C4b."""
    rows = default_claims(result)
    lines = ["| | ours, points [95% interval] | verdict at 95 % | decision p | read at | Holm p | family-wise |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in (r for r in rows if r["family"]):
        f = row["family"]
        at = "—" if f["confidence"] is None else f"{100 * f['confidence']:.1f} %"
        lines.append(f"| {row['id']} | {_pts(row)} | {row['verdict']} | {f['p']:.4f} | {at} | {f['p_holm']:.4f} | "
                     f"**{f['verdict']}** |")
    wide = family.adjust(rows, lambda r: _outcomes_of(result, r), names=[r["id"] for r in rows])
    ceiling = {r["id"]: r["ceiling"] for r in rows}
    check = ", ".join(f"{cid} {at_ceiling_reads(v['verdict'], ceiling[cid])} (Holm p = {v['p_holm']:.3f})"
                      for cid, v in wide.items())
    return ("\n".join(lines) + f"\n\nThe same step-down over all {len(rows)} rows C1a–C4b, a larger family than the one "
            f"named: {check}.\n")


def family_plan(result: dict) -> str:
    """For each row of the family: the training seeds (at the run's episodes) that would bring its
    interval at Holm's strictest step, 1 - ALPHA / m, to +-delta/2, on this run's variance
    components (`paired.plan_range`: the estimate and the seed variance's 95 % range)."""
    rows = [r for r in default_claims(result) if r["family"]]
    confidence = 1 - family.ALPHA / len(family.FAMILY)
    say = lambda plan: "over 100" if plan is None else str(plan[0])  # noqa: E731
    lines = [f"| | ours, points [95% interval] | seeds for ±{100 * paired.MARGIN / 2:.0f} point at "
             f"{100 * confidence:.1f} % (95 % range) |", "| --- | --- | --- |"]
    for row in rows:
        low, mid, high = paired.plan_range(*_outcomes_of(result, row), paired.MARGIN / 2, confidence=confidence,
                                           episode_factors=(1,))
        lines.append(f"| {row['id']} | {_pts(row)} | {say(mid)} ({say(low)} to {say(high)}) |")
    cfg = result["config"]
    return ("\n".join(lines) + f"\n\nOn the variance components of training seeds {seed_list(cfg['seeds'])}, "
            f"{cfg['episodes_per_task']} episodes per task.\n")


# The short form of the Claims table (README): each claim in a few words and the rule its verdict uses.
SHORT = {"C1a": "short horizon wins on the shortest task", "C1b": "long horizon wins on the longest task",
         "C2": "MoH{10,20,30} beats the best single horizon", "C3": "dense MoH{3..30} beats MoH{10,20,30}",
         "C4": "dynamic inference is not below H=30", "C4b": "dynamic inference beats a fixed prefix as long",
         "C5": "the ablation order of Table ablation_fusion", "C6": "ATE hurts the longest task",
         "C7": "the executed actions' error grows with H", "C8": "MoH helps π_reg too",
         "C9": "(ours) MoH level with the best single H at every scale"}
RULE_OF_KIND = {"superior": "superiority", "non-inferior": "non-inferiority"}  # DEFAULT_CLAIMS' kinds
STUDY_RULES = {"C5": "superiority, last part equivalence", "C6": "superiority", "C7": "superiority (δ = 0)",
               "C8": "superiority", "C9": "non-inferiority"}


def _short_ours(row: dict) -> str:
    """A study row's result in a few words: a single part's number, or how its parts were read."""
    parts = row["parts"]
    if len(parts) == 1:
        return parts[0][0].rsplit(": ", 1)[1]
    counts = {v: sum(p[1] == v for p in parts) for v in paired.VERDICTS}
    return f"{len(parts)} parts: " + ", ".join(f"{n} {v}" for v, n in counts.items() if n)


def verdict_lines(result: dict, studies_results: list[dict] = ()) -> str:
    """The Claims table in one short line per claim: claim, the paper's number, ours (a − b in
    points with its 95 % interval, or how a claim of several parts was read), the verdict and the
    rule it was read with. Every number from the same comparisons as `claims_markdown`."""
    lines = ["| | claim | paper | ours, points [95 % interval] | verdict | family-wise | rule |", "| --- " * 7 + "|"]
    for row in default_claims(result):
        fam = "secondary" if row["family"] is None else f"**{row['family']['verdict']}**"
        lines.append(f"| {row['id']} | {SHORT[row['id']]} | {row['paper']} | {_pts(row)} on {row['task']}"
                     f"{' ‡' if row['ceiling'] else ''} | **{row['verdict']}** | {fam} | {RULE_OF_KIND[row['kind']]} |")
    decided = {}
    for group in studies_results:
        decisive = group["config"].get("eval_seed") == DECISIVE_EVAL_SEED
        decided.update(study_claims(group["studies"], group["config"]["seeds"], PLANNED_SEEDS if decisive else None))
    for cid, _, study, paper in STUDY_CLAIMS:
        row = decided.get(cid)
        ours, verdict = (_short_ours(row), f"**{row['verdict']}**") if row else (f"needs `--study {study}`", "—")
        lines.append(f"| {cid} | {SHORT[cid]} | {paper} | {ours} | {verdict} | secondary | {STUDY_RULES[cid]} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        raise SystemExit("usage: python -m evidence.claims RESULTS_JSON [STUDIES_JSON ...]  (a default run's results.json "
                         "and, for C5-C9, --study runs' with the same config and episodes, each deciding claims "
                         "of its own; prints the Claims table)")
    try:
        result = comparable.load(sys.argv[1], "runs")
        studies_results = [comparable.load(f, "studies") for f in sys.argv[2:]]
        missing = missing_for_claims(result)
        if missing:
            raise ValueError(f"{sys.argv[1]}: C1-C4 need the default run's policies on the toy's tasks; it lacks "
                             + ", ".join(missing))
        for f, studies_result in zip(sys.argv[2:], studies_results):
            comparable.require_beside((sys.argv[1], result), (f, studies_result))
        print(claims_markdown(result, studies_results), end="")
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
