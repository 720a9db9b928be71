"""What every pasted section and figure of the pages is made of: the builders that remake each one
from the committed results in results/ (the decisive batches merged over their seeds, the studies,
the mazes, what each batch cost, the benchmarks' own tables).

Reading order: after `merge.py` and `claims.py`, whose merges and tables these call; `pages.py`
pastes what they return between the pages' markers (SOURCES) and redraws the figures (FIGURES).
Each builder reads only results/, so a fresh clone remakes every page in seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evidence import claims, comparable, family, figures, learning_curve, merge, paired, scale_winners, study_tables, tables
from experiment import registry
from experiment.registry import needs
from experiment.rollout import GATE_STEPS

ROOT = Path(__file__).resolve().parents[1]


def _curve_files() -> list[str]:
    """The learning curve's files (results/learning-curve/lc-S.json), in the order of S."""
    return sorted((str(p) for p in (ROOT / "results/learning-curve").glob("lc-*.json")),
                  key=lambda f: int(f.rsplit("-", 1)[1].split(".")[0]))


def learning_curve_page(path: Path | None = None, table: bool = True) -> str:
    """evidence/learning_curve.py on results/learning-curve/: its tables, or (table=False) the
    numbers its figure plots, drawn to `path` when one is given."""

    files = _curve_files()
    if path is not None:
        learning_curve.figure(files, str(path))
    return learning_curve.markdown(files) if table else learning_curve.curve_data(files)


def _batch_files(folder: str) -> list[Path]:
    """The batch files sS1-S2.json (or sS.json) of `folder`, in the order of their first seed."""
    return sorted((ROOT / folder).glob("s*.json"), key=lambda p: int(p.stem[1:].split("-")[0]))


def _merged_batches(folder: str, kind: str) -> dict | None:
    """The batches in `folder` (sS1-S2.json, of `kind` "runs" or "studies"), merged over their
    training seeds as `python -m evidence.merge seeds` merges them; None when the folder holds none."""

    files = _batch_files(folder)
    if not files:
        return None
    results = [(str(f.relative_to(ROOT) if f.is_relative_to(ROOT) else f), comparable.load(f, kind)) for f in files]
    return results[0][1] if len(results) == 1 else merge.merge_seeds(results)


def _decisive_merged() -> dict:
    """The decisive default runs (results/decisive/), merged over their training seeds."""
    merged = _merged_batches("results/decisive", "runs")
    if merged is None:
        raise ValueError("results/decisive/: holds no batch yet")
    return merged


def _study_folders() -> list[str]:
    """results/decisive/studies/ (C6, C7) and each results/decisive/studies-NAME/ (a study run in
    batches of its own: C8 `regression`, C5 `ablations`), in name order."""
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / "results/decisive").glob("studies*") if p.is_dir())


def _decisive_studies_merged(runs: dict) -> list[dict]:
    """Each folder of study batches, merged over its seeds and read only if comparable with the
    merged default `runs`; [] before any study batch."""

    groups = []
    for folder in _study_folders():
        merged = _merged_batches(folder, "studies")
        if merged is not None:
            comparable.require_beside(("results/decisive", runs), (folder, merged))
            groups.append(merged)
    return groups


def decisive(part: str):
    """The merged decisive runs' Claims table ("claims") or the run's tables."""
    def make() -> str:

        merged = _decisive_merged()
        if part == "claims":
            return claims.claims_markdown(merged, _decisive_studies_merged(merged))
        return tables.default_run_markdown(merged)
    return make


def decisive_verdicts() -> str:
    """The Claims table of the decisive runs in one short line per claim (the README's)."""
    merged = _decisive_merged()
    return claims.verdict_lines(merged, _decisive_studies_merged(merged))


def bottom_line() -> str:
    """The README's bottom line, every number from the committed results: what MoH buys (C2, C3),
    what it costs (results/perf/bench_moh-2.md), what made no difference (the balance loss and the
    gate in the ablations, C4b), where it did not help (PointMaze's C2, C9 at W=128), the regime."""
    merged = _decisive_merged()
    rows = {r["id"]: r for r in claims.default_claims(merged)}
    groups = {name: g for g in _decisive_studies_merged(merged) for name in g["studies"]}
    abl = groups["ablations"]["studies"]["ablations"]["runs"]
    full, no_bal, mean = (label for label, _ in registry.ABLATIONS[:0:-1][:3])  # C5's first three rows
    bal, gate = (paired.compare(abl, a, b, list(abl[0]["outcomes"]), only=["average"])[0]
                 for a, b in ((full, no_bal), (no_bal, mean)))
    mazes, want = _decisive_mazes(), list(claims.MAZE_TASKS.values())
    maze_runs, maze_tasks = merge.merge_tasks([(m, mazes[m]) for m in want])
    maze = {r["id"]: r for r in claims.default_claims({"runs": maze_runs, "tasks": maze_tasks,
                                                      "config": mazes[want[0]]["config"]}, claims.MAZE_TASKS)}["C2"]
    scale = groups["scale"]["studies"]["scale"]["runs"]
    best = claims.best_single_at(scale, "W=128")
    (wide,) = paired.compare(scale, registry.at_point(registry.MOH3, "W=128"), registry.at_point(best, "W=128"),
                             list(scale[0]["outcomes"]), only=["average"])
    bench = {line.split("|")[1].strip(): line.split("|")[3].split("(")[0].strip()
             for line in (ROOT / "results/perf/bench_moh-2.md").read_text().splitlines() if line.startswith("| optimizer")}
    singles = [100 * sum(r["avg_success"] for r in merged["runs"] if r["name"] == h and r["execution"] == "fixed"
                         and r["n_exec"] == merged["config"]["n_exec"]) / len(merged["config"]["seeds"])
               for h in registry.SINGLES]
    p, steps = claims._pts, merged["config"]["train_steps"]
    fam = lambda cid: f"{cid}, {rows[cid]['family']['verdict']} family-wise"  # noqa: E731
    return (f"- **What MoH buys on the toy:** {rows['C2']['a']} beats the best single horizon ({rows['C2']['b']}) by "
            f"{p(rows['C2'])} points ({fam('C2')}), and {rows['C3']['a']} adds {p(rows['C3'])} ({fam('C3')}).\n"
            f"- **What it costs:** a pad-free training step takes {bench['optimizer step, MoH{10,20,30} pad-free']} a "
            f"single horizon's for {{10, 20, 30}} and {bench['optimizer step, MoH{3..30} pad-free']} for {{3, …, 30}} "
            "on 2 CPU cores, about the token ratio Σh/H.\n"
            f"- **What made no difference:** the balance loss ({p(bal)}), the learned gate against average fusion "
            f"({p(gate)}), and dynamic inference against a fixed prefix as long ({p(rows['C4b'])}, C4b).\n"
            f"- **Where it showed no gain:** on PointMaze {maze['a']} − {maze['b']} is {p(maze)} ({maze['verdict']}); "
            f"at width 128 {registry.MOH3} − {best} is {p(wide)} (C9's part, {paired.verdict(wide['ci95'], +1, 'non-inferior')}).\n"
            f"- **The regime:** {steps:,} steps a policy, where the single horizons average "
            f"{min(singles):.1f}–{max(singles):.1f} %: {_regime_reading(steps)}; {_c2_status()}.\n")


def _c2_status(folder: str | None = None, planned=None) -> str:
    """Where C2 at 96,000 steps stands, in the README's words: the seeds landed so far, or, once the
    plan's seeds are all in, what training longer did to MoH's edge (the verdict of the
    family-wise interval, beside the 24,000-step difference)."""
    read = _c2_read(C2_FOLDER if folder is None else folder, planned)
    link = "([the ledger](docs/results.md#the-decisive-runs))"
    if read is None or read["verdict"] == "interim":
        landed = 0 if read is None else len(read["seeds"])
        return f"C2 there trains across sittings, {landed} of its {len(_c2_plan(planned))} seeds in {link}"
    decisive, earlier = _c2_earlier()
    free = read["free"]
    where = (f"; only {', '.join(free[:-1]) + ' and ' * (len(free) > 1) + free[-1]} can move it there "
             f"({', '.join(read['capped'])} at the ceiling)" if read["capped"] else "")
    return (f"trained to {read['steps']:,} steps (seeds {claims.seed_list(read['seeds'])}, fresh episodes), "
            f"{registry.MOH3} − {read['best']} is {claims._pts(read['c'])}, {100 * C2_CONFIDENCE:.1f} % "
            f"{_pct(read['strict'])}: **{read['verdict']}** family-wise, against {claims._pts(earlier)} at "
            f"{decisive['config']['train_steps']:,} steps "
            f"— {C2_EDGE[read['verdict']]}{where} {link}")


# What the verdict of C2 at 96,000 steps says of MoH's edge (README); "level" is within ±MARGIN,
# wider than the paper's own +0.6, so it cannot tell an edge that size from none.
C2_EDGE = {"held": "MoH's edge survives",
           "not held": "the best single horizon beats MoH there",
           "level": (f"MoH's edge is gone, level with the best single horizon within ±{100 * paired.MARGIN:.0f} points "
                     "(an edge the paper's size would read the same)"),
           "undecided": "whether MoH's edge survives is undecided at the planned seeds"}


def _regime_reading(steps: int) -> str:
    """What the learning curve (decision 4) says of `steps`: the largest compute measured, or how
    the best single horizon there compares with the largest S."""
    read = learning_curve.reading(_curve_files())
    if steps == read["top"]:
        return "the largest compute measured, not a plateau the learning curve showed"
    c, level = read["against"][steps]
    within = f"within ±{100 * paired.MARGIN:.0f} points (decision 4's rule 2)"
    verdict = f"level with it {within}" if level else f"not level with it {within}: not a plateau"
    return (f"on the learning curve (validation episodes) {read['best']} there is {claims._pts(c)} points against "
            f"{read['top']:,} steps, {verdict}")


C2_FOLDER = "results/c2-96000"
C2_STEPS, C2_EVAL_SEED, C2_EPISODES = 96_000, 400_000, 200  # docs/benchmark.md, decision 4, "C2 at 96,000 steps"
C2_NAMES = (registry.H10, registry.H20, registry.H30, registry.MOH3)
C2_CONFIDENCE = 1 - family.ALPHA / len(family.FAMILY)  # Holm's strictest step: C3 and C4 are not run there


def _c2_earlier() -> tuple[dict, dict]:
    """The earlier regime C2 is set against: the decisive runs, merged, and their Claims row C2."""
    decisive = _decisive_merged()
    (earlier,) = [r for r in claims.default_claims(decisive) if r["id"] == "C2"]
    return decisive, earlier


def _c2_numbers(runs: list[dict], best: str, tasks: list[str], confidence: float) -> tuple[list[float], tuple]:
    """Each of C2_NAMES' mean average success (%), and MoH{10,20,30} − `best`'s interval at `confidence`."""
    _, ci = paired.paired_difference(paired.outcomes(runs, registry.MOH3, tasks)[1],
                                     paired.outcomes(runs, best, tasks)[1], confidence)
    return [100 * np.mean([r["avg_success"] for r in runs if r["name"] == n]) for n in C2_NAMES], ci


def _c2_plan(planned=None) -> list[int]:
    return list(comparable.PLAN["c2_96000_seeds"] if planned is None else planned)


def _pct(lo_hi) -> str:
    return f"[{100 * lo_hi[0]:+.1f}, {100 * lo_hi[1]:+.1f}]"


def _c2_read(folder: str = C2_FOLDER, planned=None, steps: int = C2_STEPS, eval_seed: int = C2_EVAL_SEED) -> dict | None:
    """The ledger of C2 at the learning curve's S, read: the seeds landed in `folder` (sS.json),
    merged; MoH{10,20,30} against the best single horizon on them, with the 95 % (`c`) and the
    98.3 % interval (`strict`: Holm's strictest step, C3 and C4 not run there); the verdict off
    `strict` once the plan's seeds (results/plan.json) are all in, "interim" until then; the tasks
    where all four are at a ceiling. None before a seed lands. A seed the plan does not name is an
    error, not skipped; the planned ones may land in any order (no verdict is read before the last)."""
    planned = _c2_plan(planned)
    merged = _merged_batches(folder, "runs")
    if merged is None:
        return None
    seeds = list(merged["config"]["seeds"])
    if not set(seeds) <= set(planned):
        raise ValueError(f"{folder}: holds training seeds {sorted(set(seeds) - set(planned))} that the plan "
                         f"({claims.seed_list(planned)}) does not name")
    cfg = merged["config"]
    if (cfg["train_steps"], cfg["eval_seed"], cfg["episodes_per_task"]) != (steps, eval_seed, C2_EPISODES):
        raise ValueError(f"{folder}: ran {cfg['train_steps']} steps on {cfg['episodes_per_task']} episodes a task "
                         f"from {cfg['eval_seed']}, expected {steps} on {C2_EPISODES} from {eval_seed}")
    runs, tasks = merged["runs"], merged["tasks"]
    best = claims._best_single(runs, cfg["n_exec"])
    (c,) = paired.compare(runs, registry.MOH3, best, tasks, only=["average"])
    means, strict = _c2_numbers(runs, best, tasks, C2_CONFIDENCE)
    capped = [t for t in tasks if paired.at_ceiling(runs, C2_NAMES, t)]
    return {"seeds": seeds, "steps": steps, "best": best, "c": c, "means": means, "strict": strict,
            "verdict": paired.verdict(strict) if len(seeds) == len(planned) else "interim",
            "capped": capped, "free": [t for t in tasks if t not in capped]}


def c2_ledger(folder: str = C2_FOLDER, planned=None, steps: int = C2_STEPS, eval_seed: int = C2_EVAL_SEED) -> str:
    """C2 at the learning curve's S, the ledger across sittings (`_c2_read`) as a table, with the
    decisive runs' row (the Claims table's regime) beside it."""
    read = _c2_read(folder, planned, steps, eval_seed)
    planned = _c2_plan(planned)
    landed = 0 if read is None else len(read["seeds"])
    status = (f"{landed} of the {len(planned)} planned training seeds ({claims.seed_list(planned)}) "
              f"{'is' if landed == 1 else 'are'} in")
    if read is None:
        row = f"| {steps:,} steps | none yet | " + " | ".join("—" for _ in C2_NAMES) + " | — | — | **not yet read** |"
    else:
        if read["capped"]:  # where the four cannot differ: the average moves with the other tasks only
            status += (f"; every policy at ≥ {100 * paired.CEILING:.0f} % (or every one ≤ {100 - 100 * paired.CEILING:.0f} %) "
                       f"on {', '.join(read['capped'])}, so the average moves with {', '.join(read['free'])}")
        row = (f"| {steps:,} steps | {claims.seed_list(read['seeds'])} | " + " | ".join(f"{v:.1f}" for v in read["means"])
               + f" | {read['best']}: {claims._pts(read['c'])} | {_pct(read['strict'])} | **{read['verdict']}** |")
    decisive, earlier = _c2_earlier()
    means, strict = _c2_numbers(decisive["runs"], earlier["b"], decisive["tasks"], C2_CONFIDENCE)
    lines = [f"| regime | training seeds | {' | '.join(C2_NAMES)} | MoH{{10,20,30}} − the best single | "
             f"{100 * C2_CONFIDENCE:.1f} % interval | verdict |", "| --- | --- | " + "--- | " * len(C2_NAMES) + "--- | --- | --- |",
             row, f"| {decisive['config']['train_steps']:,} steps (the Claims table) | {claims.seed_list(decisive['config']['seeds'])} | "
             + " | ".join(f"{v:.1f}" for v in means) + f" | {earlier['b']}: {claims._pts(earlier)} | {_pct(strict)} | "
             f"**{earlier['verdict']}**; family-wise {claims.family_cell(earlier['family'])} |"]
    before = decisive["config"]
    return ("\n".join(lines) + f"\n\n{status}; average success (%) over the tasks, {C2_EPISODES} episodes per task from "
            f"{eval_seed:,} at {steps:,} steps ({before['episodes_per_task']} from {before['eval_seed']:,} at "
            f"{before['train_steps']:,}); paired differences in points"
            + ("." if read is not None else f"; the first trains across sittings ({folder}/state/)."))


def family_plan_page() -> str:
    """The seeds the family's rows would need at a longer regime (`claims.family_plan`), on the decisive runs."""
    return claims.family_plan(_decisive_merged())


def family_page() -> str:
    """The primary family's step-down on the decisive runs (`claims.family_markdown`)."""
    return claims.family_markdown(_decisive_merged())


def ceilings() -> str:
    """Which tasks the decisive regime saturates: each policy's mean success (%) per task over the
    decisive seeds, fixed execution, a task marked where every single horizon is at a ceiling
    (`paired.at_ceiling`)."""
    merged = _decisive_merged()
    tasks, n_exec = merged["tasks"], merged["config"]["n_exec"]
    runs = [r for r in merged["runs"] if r["execution"] == "fixed" and r["n_exec"] == n_exec]
    names = list(dict.fromkeys(r["name"] for r in runs))
    rate = lambda name, t: 100 * np.mean([r["success"][t] for r in runs if r["name"] == name])  # noqa: E731
    lines = ["| task | " + " | ".join(names) + " | every single horizon at a ceiling |",
             "| --- " * (len(names) + 2) + "|"]
    for t in tasks:
        flag = "**yes**" if paired.at_ceiling(runs, registry.SINGLES, t) else "no"
        lines.append(f"| {t} | " + " | ".join(f"{rate(n, t):.1f}" for n in names) + f" | {flag} |")
    return ("\n".join(lines) + f"\n\nThe decisive runs, training seeds {claims.seed_list(merged['config']['seeds'])}, "
            f"{merged['config']['episodes_per_task']} episodes per task from seed {merged['config']['eval_seed']}, "
            f"fixed execution of {n_exec}; a ceiling is every single horizon at ≥ {100 * paired.CEILING:.0f} %.\n")


def decisive_gate() -> str:
    """What the learned gate does in the decisive runs: each MoH policy's mean weight per horizon
    (%) over the first GATE_STEPS steps of every chunk its fixed-execution evaluation predicted, for
    the run's first training seed (a run keeps the gate weights of its first seed only)."""

    merged = _decisive_merged()
    tasks, seed, out = merged["tasks"], merged["config"]["seeds"][0], []
    for name, per_task in merged["gate_weights"].items():
        hs = next(r["horizons"] for r in merged["runs"] if r["name"] == name)
        rows = [f"| {t} | " + " | ".join(f"{100 * sum(per_task[t][i][:GATE_STEPS]) / GATE_STEPS:.1f}"
                                        for i in range(len(hs))) + " |" for t in tasks]
        out.append(f"### Gate weights of {name} (%, mean α over the first {GATE_STEPS} steps of every chunk "
                   f"predicted in fixed execution, training seed {seed}; uniform: {100 / len(hs):.1f})\n\n"
                   "| task | " + " | ".join(f"h={h}" for h in hs) + " |\n" + "| --- " * (len(hs) + 1) + "|\n"
                   + "\n".join(rows))
    return "\n\n".join(out) + "\n"


def decisive_studies() -> str:
    """The study batches' tables, each study folder merged over its seeds (`_study_folders`)."""

    groups = _decisive_studies_merged(_decisive_merged())
    if not groups:
        raise ValueError("results/decisive/studies/: holds no study batch yet")
    return "\n\n".join(study_tables.markdown(merged).strip() for merged in groups)


MAZES = "results/decisive/mazes"  # one folder per maze (Medium/, Large/), each of seed batches sS1-S2.json


def _decisive_mazes() -> dict[str, dict]:
    """maze -> its batches merged over their training seeds, for each maze folder that holds one;
    Medium and Large first (`claims.MAZE_TASKS`: the shorter maze first), then any other by name."""

    order = list(claims.MAZE_TASKS.values())
    folders = sorted((p for p in (ROOT / MAZES).glob("*") if p.is_dir()),
                     key=lambda p: (order.index(p.name) if p.name in order else len(order), p.name))
    merged = {f.name: _merged_batches(str(f.relative_to(ROOT)), "runs") for f in folders}
    return {maze: res for maze, res in merged.items() if res is not None}


def maze_claims() -> str:
    """PointMaze's Claims table (`claims.maze_claims_markdown`) on Medium and Large joined, once both
    hold their planned training seeds (on the decisive episodes; `claims.PLANNED_SEEDS`)."""

    mazes, want, plan = _decisive_mazes(), list(claims.MAZE_TASKS.values()), claims.PLANNED_SEEDS["mazes"]
    missing = []
    for m in want:
        if m not in mazes:
            missing.append(f"{MAZES}/{m}/ (no batch)")
            continue
        cfg = mazes[m]["config"]
        if cfg["eval_seed"] == claims.DECISIVE_EVAL_SEED and not set(plan) <= set(cfg["seeds"]):
            missing.append(f"{MAZES}/{m}/ (training seeds {claims.seed_list(cfg['seeds'])} of {claims.seed_list(plan)})")
    if missing:
        return claims.maze_claims_markdown(None, missing)
    runs, tasks = merge.merge_tasks([(m, mazes[m]) for m in want])
    return claims.maze_claims_markdown({"runs": runs, "tasks": tasks, "config": mazes[want[0]]["config"]})


def maze_tables() -> str:
    """The mazes' tables: joined over the mazes once they hold the same training seeds, each maze's
    own before that (one maze in, or a maze whose batches are still landing)."""

    mazes = _decisive_mazes()
    if not mazes:
        return "| maze | batches |\n| --- | --- |\n" + "".join(f"| {m} | none yet |\n" for m in ("Medium", "Large"))
    if len(mazes) == 1:
        return tables.default_run_markdown(next(iter(mazes.values())))
    seeds = {m: res["config"]["seeds"] for m, res in mazes.items()}
    if len({tuple(s) for s in seeds.values()}) > 1:  # a paired table over mazes needs one set of seeds
        held = ", ".join(f"{m} {claims.seed_list(s)}" for m, s in seeds.items())
        return (f"Each maze's own tables until they hold the same training seeds (now {held}):\n\n"
                + "\n\n".join(f"**PointMaze {m}**\n\n" + tables.default_run_markdown(res).strip()
                              for m, res in mazes.items()) + "\n")
    return merge.tasks_markdown(list(mazes.items()))


def decisive_costs() -> str:
    """What each committed decisive batch cost, read from its own wall and phase seconds: one row
    per batch file, the default runs first, then the study batches."""

    def seconds(s: float) -> str:
        return f"{s:,.0f} s ({s / 60:,.0f} min)"

    rows = ["| batch | what | training seeds | wall time | training | MoH{3..30} training, per seed |",
            "| --- | --- | --- | --- | --- | --- |"]
    mazes = [(f"{MAZES}/{maze}", "runs") for maze in _decisive_mazes()]
    for folder, kind in [("results/decisive", "runs"), *mazes] + [(folder, "studies") for folder in _study_folders()]:
        for f in _batch_files(folder):
            res = comparable.load(f, kind)
            cfg, phases = res["config"], res.get("phase_seconds") or {}
            head = f"| `{f.relative_to(ROOT)}` | "
            wall, n_runs = seconds(res["wall_seconds"]), _runs_of(f)
            if n_runs > 1:  # resumed: the file's wall time is its last run's only
                wall += f" in the last of the {n_runs} runs it resumed across (their output: `{f.with_suffix('.log').name}`)"
            tail = f" | {', '.join(str(s) for s in cfg['seeds'])} | {wall} | "
            if kind == "studies":  # a study file keeps its wall time only, not its phases
                own, default = study_trains(cfg)
                points = f" (points {', '.join(cfg['scale_points'])})" if cfg.get("scale_points") else ""
                besides = (f"{default} default ones from checkpoints where on disk, else trained inside it too"
                           if default else "")  # the study file does not say which: its wall time holds both
                inside = "across those runs" if n_runs > 1 else "inside the wall time"
                rows.append(head + "studies " + ", ".join(f"`{s}`" for s in cfg["study"]) + points + tail
                            + (f"its own {own} policies a seed, {inside}{'; ' + besides if besides else ''} | — |"
                               if own else f"none of its own; {besides} | — |"))
                continue
            moh = [phases[k] for k in sorted(phases) if k.startswith(f"train {registry.DENSE} seed")]
            per_step = ", ".join(f"{s:,.0f} s ({1000 * s / cfg['train_steps']:.0f} ms a step)" for s in moh)
            reused = res.get("checkpoints_reused", 0)
            what = ("default runs" if folder == "results/decisive" else f"PointMaze {Path(folder).name}") + (f" ({reused} of {reused + res['policies_trained']} policies trained before it"
                                     " and loaded: not in its times)" if reused else "")
            rows.append(head + what + tail + f"{seconds(phases.get('training', 0.0))} | {per_step or '—'} |")
    if len(rows) == 2:
        raise ValueError("results/decisive/: holds no batch yet")
    return "\n".join(rows)


def _runs_of(batch: Path) -> int:
    """How many runs a batch file took, resumed one after another (across sittings): the runs its
    log beside it (sS.log, each run's printed output in order, committed with a batch that
    resumed) started, 1 without one."""
    log = batch.with_suffix(".log")
    return sum(line.startswith("config ") for line in log.read_text().splitlines()) if log.exists() else 1


def study_trains(cfg: dict) -> tuple[int, int]:
    """How many policies a seed a study batch trains itself (those its studies need that are not
    default policies of flow), and how many default ones it needs besides (from the default
    batch's checkpoints where they were on disk, else trained inside its wall time too)."""

    needed = {(name, objective) for study in cfg["study"] for name, objective in needs(study, cfg.get("scale_points") or ())}
    own = {name for name, objective in needed if objective is not None or name not in cfg["policies"]}
    return len(own), len({name for name, _ in needed} - own)


def claims_figure(path: Path | None = None) -> str:
    """The Claims rows of the merged decisive runs as figures.claims_data gives them; drawn to
    `path` when one is given."""

    merged = _decisive_merged()
    rows, cfg = claims.default_claims(merged), merged["config"]
    if path is not None:
        figures.claims_figure(rows, cfg["seeds"], cfg["episodes_per_task"], paired.MARGIN, path)
    return figures.claims_data(rows, cfg["seeds"], cfg["episodes_per_task"])


def default_output() -> str:
    """What the default run printed (results/default/, kept by benchmarks/timings.py): its regime
    lines (first and last), the first line of each phase, then its first table."""
    printed = (ROOT / "results/default/stdout.txt").read_text().splitlines()
    seen, picked = set(), []
    for line in printed:
        phase = line.split(" ", 1)[0]
        if line.startswith("regime: "):
            picked.append(line)
        elif line.startswith("config "):
            picked.append(line[:96] + " ...")
        elif phase.startswith("phase=") and phase not in seen:
            seen.add(phase)
            picked.append(line if len(line) <= 120 else line[:116] + " ...")
    md = (ROOT / "results/default/results.md").read_text()
    first = md[md.index("### "):].split("\n### ", 1)[0].strip()
    return "```\n" + "\n".join(picked) + "\n```\n\n" + first


def scale_winners_page() -> str:
    """Does the best single horizon move with scale? Per point, the best against the worst on
    `reach` and `push-park`, from results/decisive/studies-scale/ merged (`scale_winners.scale_winners`)."""

    merged = _merged_batches("results/decisive/studies-scale", "studies")
    if merged is None:
        raise ValueError("results/decisive/studies-scale/: holds no batch yet")
    return scale_winners.scale_winners_markdown(merged["studies"]["scale"]["runs"])


SHIPPED = "results/checkpoints/24000-steps-seed0"  # the quick start's well-trained policies (train_toy.py's docstring)


def _outcomes(run: dict, tasks: list[str]) -> np.ndarray:
    return np.concatenate([np.asarray(run["outcomes"][t]) for t in tasks])


def host_measurement() -> str:
    """The same training (seed 0, the five default policies at 24,000 steps, 0452275's code) on two
    hosts, every policy and execution on the decisive episodes: the committed decisive batch s0-1
    (its seed 0) against the retraining whose checkpoints are shipped (SHIPPED/trained.json), and
    those checkpoints evaluated by today's code with --evaluate-only (SHIPPED/evaluated.json)."""

    there = comparable.load(ROOT / "results/decisive/s0-1.json", "runs")
    here = comparable.load(ROOT / SHIPPED / "trained.json", "runs")
    now = comparable.load(ROOT / SHIPPED / "evaluated.json", "runs")
    for name, res in (("trained.json", here), ("evaluated.json", now)):
        if res["config"]["eval_seed"] != there["config"]["eval_seed"] or res["config"]["seeds"] != [0]:
            raise ValueError(f"{SHIPPED}/{name}: expected training seed 0 on the decisive episodes "
                             f"(eval_seed {there['config']['eval_seed']}), got seeds {res['config']['seeds']}, "
                             f"eval_seed {res['config']['eval_seed']}")
    tasks = there["tasks"]

    def by_label(res):
        return {(r["name"], r["n_exec"]): r for r in res["runs"] if r["seed"] == 0}

    a, b, c = by_label(there), by_label(here), by_label(now)
    if set(a) != set(b) or set(b) != set(c):
        raise ValueError(f"{SHIPPED}: its runs are not the decisive batch's: {sorted(set(a) ^ set(b) | set(b) ^ set(c))}")
    rows = ["| policy, training seed 0 | decisive batch s0-1 (its host) | retrained on another host | "
            "difference (points) | episodes that differ | the shipped checkpoints, today's code |",
            "| --- | --- | --- | --- | --- | --- |"]
    gaps = []
    for label in a:  # in the decisive file's order
        x, y, z = (_outcomes(r[label], tasks) for r in (a, b, c))
        gaps.append(100 * (y.mean() - x.mean()))
        same = "the same, every episode" if np.array_equal(y, z) else \
            f"{100 * z.mean():.1f} ({int((y != z).sum())} episodes differ)"
        rows.append(f"| {a[label]['name']} | {100 * x.mean():.1f} | {100 * y.mean():.1f} | {gaps[-1]:+.1f} | "
                    f"{int((x != y).sum())} of {len(x)} | {same} |")
    return ("\n".join(rows) + f"\n\nAverage success over the five tasks, {there['config']['episodes_per_task']} "
            f"episodes each from {there['config']['eval_seed']:,}; the retraining from {here['provenance']['commit']} "
            f"(fingerprint {here['provenance']['fingerprint']}), the checkpoints evaluated from "
            f"{now['provenance']['commit']} (fingerprint {now['provenance']['fingerprint']}). Largest difference "
            f"between the hosts: {max(gaps, key=abs):+.1f} points; mean {np.mean(gaps):+.1f}.")


def committed(name: str):
    """A table a benchmark printed, committed as it printed it."""
    return lambda: (ROOT / "results" / name).read_text().strip()


SOURCES = {
    "learning-curve": learning_curve_page,
    "coverage": committed("coverage.md"),
    "bench": committed("perf/bench_moh-1.md"),
    "bench2": committed("perf/bench_moh-2.md"),
    "levers": committed("perf/latency_levers.md"),
    "training-levers": committed("perf/training_levers.md"),
    "block-mask": committed("perf/block_mask.md"),
    "first-run-levers": committed("perf/first_run_levers.md"),
    "timings": committed("perf/timings.md"),
    "decisive-claims": decisive("claims"),
    "decisive-verdicts": decisive_verdicts,
    "bottom-line": bottom_line,
    "family": family_page,
    "family-plan": family_plan_page,
    "c2-96000": c2_ledger,
    "ceilings": ceilings,
    "decisive": decisive("tables"),
    "decisive-gate": decisive_gate,
    "decisive-studies": decisive_studies,
    "decisive-costs": decisive_costs,
    "decisive-scale-winners": scale_winners_page,
    "decisive-maze-claims": maze_claims,
    "decisive-mazes": maze_tables,
    "default-output": default_output,
    "host-measurement": host_measurement,
}
"""marker -> the function that makes its section's text from the committed results."""


def scale_figure(path: Path | None = None) -> str:
    """C9's figure from results/decisive/studies-scale/, merged: the numbers it plots ("" before a batch)."""

    merged = _merged_batches("results/decisive/studies-scale", "studies")
    return "" if merged is None else figures.scale_figure(merged["studies"]["scale"]["runs"], merged["tasks"], path)


FIGURES = {"docs/fig_study_scale.png": scale_figure, "docs/fig_claims.png": claims_figure,
           "docs/fig_learning_curve.png": lambda path=None: learning_curve_page(path, table=False)}
"""figure -> the function that gives the numbers it plots (and draws it, given a path): each PNG
carries those numbers in its Description field, so that a stale figure is found like a stale table."""
