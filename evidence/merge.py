"""Results that accumulate: training seeds merged across runs, and mazes joined into one table.

Reading order: plumbing for the results, after `provenance.py`, whose rule decides what may be
combined; nothing here is the method.

- `merge_seeds`: runs of the same config, benchmark, episodes and code on disjoint training seeds
  (`--seeds 3 4 5` now, `--seeds 6 ... 19` later, possibly on another machine) become one result,
  as if one run had trained every seed: its runs, comparisons and tables are those of all seeds.
  The same for `--study` runs of the same studies (`merge_study_seeds`), for the studies whose
  record keeps every seed's numbers, and for the scale study's batches of points and seeds
  (`merge_scale`).
- `merge_tasks`: one result per maze (one task each) joined into one table whose average is over
  the mazes, for runs of the same config, episodes, seeds and code.

    python -m evidence.merge seeds OUT.json A.json B.json ...   # writes the merged results.json
    python -m evidence.merge tasks A.json B.json ...            # prints the joined tables (markdown)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evidence import claims, study_tables, tables
from evidence import comparable
from experiment import output_files
from experiment.registry import SCALE_POINTS, at_point, scale_policies

SUMMED = ("wall_seconds", "checkpoints_reused", "policies_trained")


def _seed_owners(results: list[tuple[str, dict]]) -> dict[int, str]:
    """training seed -> the label of the one result that holds it; ValueError naming the field
    when two results are not comparable or share a seed."""
    if len(results) < 2:
        raise ValueError("results: expected at least two files to merge")
    comparable.require_comparable(results, comparable.SAME_RUN)
    seen: dict[int, str] = {}
    for label, res in results:
        for seed in res["config"]["seeds"]:
            if seed in seen:
                raise ValueError(f"seeds: training seed {seed} is in both {seen[seed]} and {label}")
            seen[seed] = label
    return seen


def merge_seeds(results: list[tuple[str, dict]]) -> dict:
    """One result from (label, result) pairs on disjoint training seeds: default runs, or --study
    runs (`merge_study_seeds`); ValueError naming the field when two are not comparable or share
    a seed."""
    if results and all("studies" in res for _, res in results):
        scaled = any("scale" in res["studies"] for _, res in results)
        return merge_scale(results) if scaled else merge_study_seeds(results)
    seen = _seed_owners(results)
    kinds = {("studies" if "studies" in res else "runs"): label for label, res in results}
    if len(kinds) > 1:
        raise ValueError(f"{kinds['studies']}: holds --study results, {kinds['runs']} a default run's; "
                         "they cannot be merged")
    for label, res in results:
        names = sorted({r["name"] for r in res["runs"]})
        first = sorted({r["name"] for r in results[0][1]["runs"]})
        if names != first:
            raise ValueError(f"policies: {results[0][0]} has {first}, {label} has {names}")
        if res["expert_success"] != results[0][1]["expert_success"]:
            raise ValueError(f"expert_success: {label} differs from {results[0][0]} on the same episodes")
    base = results[0][1]
    cfg = {**base["config"], "seeds": sorted(seen)}
    rank = {name: i for i, name in enumerate(dict.fromkeys(r["name"] for r in base["runs"]))}

    def block(r: dict) -> int:  # train_toy's order: fixed execution, dynamic inference, matched fixed execution
        return 0 if r["execution"] == "fixed" and r["n_exec"] == cfg["n_exec"] else 1 if r["execution"] == "dynamic" else 2

    runs = sorted((r for _, res in results for r in res["runs"]), key=lambda r: (block(r), r["seed"], rank[r["name"]]))
    phases: dict[str, float] = {}
    for _, res in results:
        for k, v in res.get("phase_seconds", {}).items():
            phases[k] = phases.get(k, 0.0) + v
    first_seed = min(seen)
    gate = next(res["gate_weights"] for _, res in results if first_seed in res["config"]["seeds"])
    merged = {**base, "config": cfg, "runs": runs, "gate_weights": gate, "phase_seconds": phases,
              "comparisons": claims.default_comparisons(runs, base["tasks"], cfg["n_exec"]),
              "merged_from": _merged_from(results)}
    merged.update({k: sum(res.get(k, 0) for _, res in results) for k in SUMMED})
    return merged


def _merged_from(results: list[tuple[str, dict]]) -> list[dict]:
    """A merged result's record of its batches: each file, its training seeds, its commit and fingerprint."""
    return [{"file": label, "seeds": res["config"]["seeds"], "commit": res["provenance"]["commit"],
             "fingerprint": res["provenance"]["fingerprint"]}
            for label, res in results]


MERGEABLE_STUDIES = ("dynamic", "ate", "regression", "ablations", "density", "max-horizon", "l1-error")
"""Studies whose record keeps every seed's numbers; scale merges on its own (`merge_scale`); the
others (thresholds: one rollout; gate-weights: summaries over the seeds) run on all their seeds at once."""


def merge_scale(results: list[tuple[str, dict]]) -> dict:
    """One `--study scale` result from batches of its points and seeds (`--scale-points`), as if one
    run had trained every (point, seed) cell: runs joined in the study's order, each point's gate
    summarised again over all its seeds, the paired comparisons made again; ValueError naming the
    field when two are not comparable or hold the same cell."""

    if len(results) < 2:
        raise ValueError("results: expected at least two files to merge")
    comparable.require_comparable(results, comparable.SAME_RUN)
    owner, gates = {}, {}
    for label, res in results:
        if list(res["studies"]) != ["scale"]:
            raise ValueError(f"studies: {label} holds {list(res['studies'])}; scale batches merge only with scale "
                             "batches (run it on its own: --study scale)")
        for r in res["studies"]["scale"]["runs"]:
            if owner.setdefault((r["point"], r["seed"]), label) != label:
                raise ValueError(f"seeds: training seed {r['seed']} at scale point {r['point']} is in both "
                                 f"{owner[r['point'], r['seed']]} and {label}")
        for g in res["studies"]["scale"]["gate"]:
            if "per_seed_pct" not in g:
                raise ValueError(f"studies.scale.gate: {label} keeps no per-seed weights (an older run); rerun it")
            gates.setdefault(g["point"], {}).update(zip(g["seeds"], g["per_seed_pct"]))
    order = [p for p, _ in SCALE_POINTS]
    rank = {at_point(b, p): (i, j) for i, (p, o) in enumerate(SCALE_POINTS) for j, b in enumerate(scale_policies(p, o))}
    runs = sorted((r for _, res in results for r in res["studies"]["scale"]["runs"]),
                  key=lambda r: (*rank[r["name"]], r["seed"]))
    points = [p for p in order if p in gates]
    base, tasks = results[0][1], results[0][1]["tasks"]
    rec = {"runs": runs, "gate": [study_tables.gate_summary(p, gates[p]) for p in points], "points": points}
    rec["comparisons"] = study_tables.comparisons("scale", runs, tasks)
    seeds = sorted({s for _, res in results for s in res["config"]["seeds"]})
    return {**base, "config": {**base["config"], "seeds": seeds, "scale_points": points}, "studies": {"scale": rec},
            "wall_seconds": sum(res.get("wall_seconds", 0) for _, res in results),
            "merged_from": [{**m, "scale_points": res["config"].get("scale_points") or order}
                            for m, (_, res) in zip(_merged_from(results), results)]}


def merge_study_seeds(results: list[tuple[str, dict]]) -> dict:
    """One --study result from (label, result) pairs on disjoint training seeds, as if one run had
    trained every seed: each study's runs joined and its paired comparisons made again over all
    the seeds (`study_tables.comparisons`), l1-error's per-seed errors joined in seed order."""

    seen = _seed_owners(results)
    (label0, base), seeds = results[0], sorted(seen)
    names = list(base["studies"])
    for label, res in results:
        if list(res["studies"]) != names:
            raise ValueError(f"studies: {label0} has {names}, {label} has {list(res['studies'])}")
    merged_studies = {}
    for name in names:
        if name not in MERGEABLE_STUDIES:
            raise ValueError(f"studies: {name} keeps summaries over its seeds, which a merge cannot redo; "
                             f"run it on all its seeds at once")
        recs = [(label, res["studies"][name], res["config"]["seeds"]) for label, res in results]
        for key, value in recs[0][1].items():  # the study's own settings (ATE's alpha, the demos) must agree
            if key not in ("runs", "comparisons", "rows") and any(r.get(key) != value for _, r, _ in recs):
                raise ValueError(f"studies.{name}.{key}: differs between {label0} and another file")
        if name == "l1-error":
            rows = []
            for i, row in enumerate(recs[0][1]["rows"]):
                per_seed = {}
                for label, rec, batch_seeds in recs:
                    other = rec["rows"][i] if i < len(rec["rows"]) else {}
                    if (other.get("name"), other.get("split")) != (row["name"], row["split"]):
                        raise ValueError(f"studies.l1-error.rows: {label} does not have {label0}'s rows")
                    for t in base["tasks"]:
                        per_seed.update({(t, s): v for s, v in zip(batch_seeds, other["l1_cm"][t])})
                rows.append({**row, "l1_cm": {t: [per_seed[t, s] for s in seeds] for t in base["tasks"]}})
            merged_studies[name] = {**recs[0][1], "rows": rows}
            continue
        order = {n: i for i, n in enumerate(dict.fromkeys(r["name"] for r in recs[0][1]["runs"]))}
        for label, rec, _ in recs:
            if {r["name"] for r in rec["runs"]} != set(order):
                raise ValueError(f"studies.{name}.runs: {label} has other policies than {label0}")
        runs = sorted((r for _, rec, _ in recs for r in rec["runs"]), key=lambda r: (order[r["name"]], r["seed"]))
        merged_studies[name] = {**recs[0][1], "runs": runs}
        if "comparisons" in recs[0][1]:
            merged_studies[name]["comparisons"] = study_tables.comparisons(name, runs, base["tasks"])
    return {**base, "config": {**base["config"], "seeds": seeds}, "studies": merged_studies,
            "wall_seconds": sum(res.get("wall_seconds", 0) for _, res in results),
            "merged_from": _merged_from(results)}


def merge_tasks(results: list[tuple[str, dict]]) -> tuple[list[dict], list[str]]:
    """The runs of several results (one benchmark each, e.g. one maze each) as one run per
    (policy, execution, seed) over all their tasks, and the tasks; a policy missing from any file
    is left out. The average is then over the files' tasks."""
    if len(results) < 2:
        raise ValueError("results: expected at least two files to join")
    if any(res["suite"] == "toy" for _, res in results):
        raise ValueError("suite: merge_tasks joins the mazes of benchmarks/pointmaze.py, one task each; "
                         "the toy's runs hold every task already")
    comparable.require_comparable(results, ("episodes", "protocol", "training", "code", "seeds"))
    tasks = [t for _, res in results for t in res["tasks"]]
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"tasks: expected files with distinct tasks, got {tasks}")
    merged: dict[tuple, dict] = {}
    for _, res in results:
        for r in res["runs"]:
            key = (r["name"], r["execution"], r["r"], r["n_exec"], r["seed"])
            m = merged.setdefault(key, {**r, "success": {}, "outcomes": {}, "out_of_steps": {}, "throughputs": []})
            m["success"].update(r["success"])
            m["outcomes"].update(r["outcomes"])
            m["out_of_steps"].update(r.get("out_of_steps", {}))
            m["throughputs"].append(r["throughput"])
    out = []
    for m in merged.values():
        if set(m["out_of_steps"]) != set(tasks):
            del m["out_of_steps"]  # a file that did not count them: the table says "—"
        if set(m["success"]) == set(tasks):
            m["avg_success"] = float(np.mean([m["success"][t] for t in tasks]))
            m["throughput"] = float(np.mean(m.pop("throughputs")))
            out.append(m)
    return out, tasks


def tasks_markdown(results: list[tuple[str, dict]]) -> str:
    """One success table, the default comparisons and the experts over several results.json files."""
    runs, tasks = merge_tasks(results)
    cfg = results[0][1]["config"]
    fixed, dense = tables.main_and_dense(runs, cfg["n_exec"])
    expert = {t: v for _, res in results for t, v in res["expert_success"].items()}
    expert_out = {t: v for _, res in results for t, v in res.get("expert_out_of_steps", {}).items()}
    n, seeds = cfg["episodes_per_task"], cfg["seeds"]
    return (f"### Success rates ({n} episodes per task, training seeds {seeds}; fixed execution of {cfg['n_exec']})\n\n"
            f"{tables.success_table(fixed, tasks)}\n\n"
            + (f"### Dynamic inference (MoH{{3..30}}, Algorithm 1)\n\n{tables.success_table(dense, tasks)}\n\n"
               if any(r["execution"] == "dynamic" for r in runs) else "")
            + f"### Paired differences of success (points, a − b, 95% interval; see paired.py)\n\n"
            f"{tables.comparison_table(claims.default_comparisons(runs, tasks, cfg['n_exec']), tasks, runs)}\n\n"
            f"### Scripted expert (the same episode seeds)\n\n{tables.expert_table(expert, n, expert_out if set(expert_out) == set(tasks) else None)}\n")


if __name__ == "__main__":
    import sys

    usage = ("usage: python -m evidence.merge seeds OUT.json A.json B.json ...  (merge disjoint training seeds)\n"
             "       python -m evidence.merge tasks A.json B.json ...           (one table over several mazes)")
    args = sys.argv[1:]
    if len(args) < 3 or args[0] not in ("seeds", "tasks") or (args[0] == "seeds" and len(args) < 4):
        raise SystemExit(usage)
    try:
        if args[0] == "seeds":
            out, files = args[1], args[2:]
            resolved = [Path(f).resolve() for f in files]
            if Path(out).resolve() in resolved:
                raise ValueError(f"OUT: {out} is one of the files to merge; write the merge elsewhere")
            texts = [Path(f).read_bytes() if Path(f).is_file() else None for f in files]
            twice = [f for i, f in enumerate(files) if resolved[i] in resolved[:i]
                     or (texts[i] is not None and texts[i] in texts[:i])]
            if twice:
                raise ValueError(f"files: {twice[0]} is given twice (the same file, or a copy of another input)")
            merged = merge_seeds([(f, comparable.load(f)) for f in files])
            try:
                output_files.write_json(out, merged)
            except OSError as e:
                raise ValueError(f"OUT: cannot write {out} ({e.strerror or e})") from None
            print(f"merged training seeds {merged['config']['seeds']} of {len(files)} files into {out}")
        else:
            print(tasks_markdown([(f, comparable.load(f, "runs")) for f in args[1:]]))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
