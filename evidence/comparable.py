"""What makes two results comparable, in one place, and the loader every results tool shares.

Reading order: the first file of `evidence/`; `paired.py`, `claims.py`, `merge.py` and the pages
read every results file through it. A results.json records what determines its numbers (its
config, the benchmark, the tasks, the episode and training seeds, the world size, and the code's
fingerprint, `experiment/provenance.py`). Whoever combines two results names the groups below
that must agree, and `require_comparable` refuses a mismatch with one line naming the field; no
tool keeps its own partial copy of this rule. What was fixed before the decisive runs (planned
seeds, certified fingerprints, studies run from their own commits) is data: results/plan.json.

- `benchmark`: the suite (its name and identity) and its tasks;
- `episodes`: the evaluation episode seeds (a paired difference needs the same episodes);
- `protocol`: how chunks are executed (--n-exec, Algorithm 1's r, n, m);
- `training`: everything that changes the weights but the seed;
- `code`: the fingerprint of the modules that train and evaluate;
- `seeds`: the training seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLAN_FILE = ROOT / "results" / "plan.json"

GROUPS = {
    "benchmark": ("suite", "suite_key", "tasks"),
    "episodes": ("config.eval_seed", "config.episodes_per_task"),
    "protocol": ("config.n_exec", "config.dynamic_r", "config.dynamic_n", "config.dynamic_m"),
    "training": ("config.objective", "config.quick", "config.demos_per_task", "config.width", "config.depth",
                 "config.heads", "config.context_tokens", "config.flow_steps", "config.train_steps",
                 "config.batch_size", "config.lr", "config.min_lr", "config.warmup_steps", "config.weight_decay",
                 "config.grad_clip", "config.balance_stats", "config.threads", "config.representation",
                 "config.per_index_norm", "config.ema", "config.tau_dist", "provenance.world_size"),
    "code": ("provenance.fingerprint",),
    "seeds": ("config.seeds",),
}
SAME_RUN = ("benchmark", "episodes", "protocol", "training", "code")
"""The groups two results on different training seeds must share to be combined (merged seeds, a
study read beside the default runs)."""


def load(path: str | Path, kind: str | None = None) -> dict:
    """A results.json, or ValueError with one line: a missing, empty or truncated file, one that is
    not a results object, or (kind "runs" or "studies") one of the other kind."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None
    if not text.strip():
        raise ValueError(f"{path}: the file is empty")
    try:
        result = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (truncated? {e.msg} at line {e.lineno})") from None
    if not isinstance(result, dict) or "config" not in result or not ({"runs", "studies"} & set(result)):
        raise ValueError(f"{path}: not a results.json of train_toy.py (expected an object with config and runs "
                         "or studies)")
    if kind == "runs" and "runs" not in result:
        raise ValueError(f"{path}: holds --study results; expected a default run's results.json (with runs)")
    if kind == "studies" and "studies" not in result:
        raise ValueError(f"{path}: holds a default run's results; expected a --study run's results.json")
    validate(result, str(path))
    return result


def _runs_hold_what_they_say(runs: list, tasks: list, episodes: int, label: str, where: str) -> None:
    """`validate` for each run of `runs`: its fields, no duplicate, the config's `episodes` per task,
    0/1 outcomes of the length it states, rates that are their outcomes' means."""
    keys = set()
    for i, r in enumerate(runs):
        name = f"{label}: {where}[{i}] ({r.get('name')!r}, seed {r.get('seed')})"
        missing = [k for k in ("name", "seed", "execution", "outcomes", "success", "avg_success") if k not in r]
        if missing:
            raise ValueError(f"{name}: lacks {missing}")
        if r.get("episodes_per_task", episodes) != episodes:
            raise ValueError(f"{name}: runs of [{r['episodes_per_task']}] episodes per task, "
                             f"config.episodes_per_task says {episodes}")
        key = (r["name"], r["seed"], r["execution"], r.get("r"), r.get("n_exec"))
        if key in keys:
            raise ValueError(f"{name}: a second run of the same policy, seed and execution")
        keys.add(key)
        if sorted(r["outcomes"]) != sorted(tasks):
            raise ValueError(f"{name}: outcomes of tasks {sorted(r['outcomes'])}, the file's tasks are {sorted(tasks)}")
        n = r.get("episodes_per_task")
        for task, out in r["outcomes"].items():
            if not isinstance(out, list) or any(o not in (0, 1) or isinstance(o, float) for o in out):
                raise ValueError(f"{name}: outcomes.{task}: expected a list of 0 and 1")
            if n is not None and len(out) != n:
                raise ValueError(f"{name}: outcomes.{task}: {len(out)} episodes, the run says {n}")
            if abs(r["success"].get(task, -1) - sum(out) / max(len(out), 1)) > 1e-9:
                raise ValueError(f"{name}: success.{task} is {r['success'].get(task)}, its outcomes give "
                                 f"{sum(out) / max(len(out), 1)}")
        if abs(r["avg_success"] - sum(r["success"][t] for t in tasks) / len(tasks)) > 1e-9:
            raise ValueError(f"{name}: avg_success is {r['avg_success']}, the mean of its tasks' success is not")


def validate(result: dict, label: str = "results") -> None:
    """ValueError with one line unless a results file holds what it says: its runs' seeds are its
    config's (a study's a subset of them), their outcomes are 0/1 lists of the episodes they state,
    each rate is its outcomes' mean, and no policy, seed and execution appears twice."""
    cfg, tasks = result["config"], result.get("tasks")
    seeds = cfg.get("seeds")
    if not isinstance(seeds, list) or len(set(seeds)) != len(seeds):
        raise ValueError(f"{label}: config.seeds: expected distinct training seeds, got {seeds!r}")
    if not isinstance(tasks, list) or not tasks:
        raise ValueError(f"{label}: tasks: expected the list of the run's tasks, got {tasks!r}")
    for key in ("eval_seed", "episodes_per_task", *(("n_exec",) if "runs" in result else ())):
        value = cfg.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "eval_seed" else 1):
            raise ValueError(f"{label}: config.{key}: expected the run's setting, an integer, got {value!r}")
    if "runs" in result:
        _runs_hold_what_they_say(result["runs"], tasks, cfg["episodes_per_task"], label, "runs")
        held = sorted({r["seed"] for r in result["runs"]})
        if held != sorted(seeds):
            raise ValueError(f"{label}: config.seeds says {seeds}, its runs hold training seeds {held}")
    for study, rec in result.get("studies", {}).items():
        if isinstance(rec, dict) and "runs" in rec:
            _runs_hold_what_they_say(rec["runs"], tasks, cfg["episodes_per_task"], label, f"studies.{study}.runs")
            extra = sorted({r["seed"] for r in rec["runs"]} - set(seeds))
            if extra:
                raise ValueError(f"{label}: studies.{study}: runs of training seeds {extra} not in config.seeds {seeds}")


# Fields added to results after some were committed, at the value those were run with.
ADDED_LATER = {"config.flow_steps": 10, "config.ema": 0.0, "config.tau_dist": "beta"}


def field(result: dict, path: str, label: str = "results"):
    value = result
    for part in path.split("."):
        if not isinstance(value, dict) or part not in value:
            if path in ADDED_LATER:
                return ADDED_LATER[path]
            raise ValueError(f"{path}: {label} does not record it (written by an older version? rerun it)")
        value = value[part]
    return value


def _shown(a, b, width: int = 60) -> tuple[str, str]:
    """Two differing values as JSON, each cut to about `width` characters around where they first
    differ (so that a long layout or list shows the part that differs, not a shared start)."""
    ta, tb = json.dumps(a, sort_keys=True), json.dumps(b, sort_keys=True)
    if max(len(ta), len(tb)) <= width:
        return ta, tb
    at = next((i for i, (x, y) in enumerate(zip(ta, tb)) if x != y), min(len(ta), len(tb)))
    start = max(0, at - width // 3)
    cut = lambda t: ("..." if start else "") + t[start:start + width] + ("..." if len(t) > start + width else "")  # noqa: E731
    return cut(ta), cut(tb)


def read_plan(path: Path = PLAN_FILE) -> dict:
    """results/plan.json: what was fixed before the decisive runs (see its "about")."""
    plan = json.loads(path.read_text())
    for key in ("decisive_eval_seed", "planned_seeds", "c9_three_seed_points", "certified", "own_commit"):
        if key not in plan:
            raise ValueError(f"{path}: {key}: missing; expected the plan's five entries")
    return plan


PLAN = read_plan()
EQUIVALENT_CODE = {c["fingerprint"]: c for c in PLAN["certified"]}
"""Fingerprints certified to compute exactly what another does: fingerprint -> {"as": that other
fingerprint, "control": a results file (from the repository's root) of a run with this code,
"reference": the same run with that code, on the same host (float kernels differ between CPUs, so
the same code and seed on another host gives other last digits)}. `certify` requires the control to
hold the reference's numbers, episode by episode (a test checks every entry), and results of the two
fingerprints then count as of the same code (`code_identity`, which follows a chain of them)."""
OWN_COMMIT = {study: [(o["commit"], o["fingerprint"]) for o in entries] for study, entries in PLAN["own_commit"].items()}
"""Studies whose decisive batches run from commits of their own: (commit, fingerprint) pairs; a
batch is read beside the default runs of another fingerprint only when it ran, clean, from one
of these commits with that commit's fingerprint."""


def code_identity(fp: str) -> str:
    """The fingerprint `fp` counts as when results are combined: the end of its chain of certified
    equivalents, or itself."""
    seen = {fp}
    while fp in EQUIVALENT_CODE:
        fp = EQUIVALENT_CODE[fp]["as"]
        if fp in seen:
            raise ValueError(f"results/plan.json: certified: fingerprint {fp} is certified as itself through a cycle")
        seen.add(fp)
    return fp


def certify(control: dict, reference: dict, added: dict | None = None, control_fingerprint: str | None = None) -> None:
    """ValueError unless `control` (a run of other code, on the reference's host) holds what
    `reference` holds: the same config but its folders, suite, tasks, and the same runs or studies
    record, every outcome and gate weight bit for bit.

    `added` names the fields that one side's code writes and the other's did not (a setting or a
    record added between the two commits: {"results": top-level keys, "config": keys, "runs": keys
    of each run}); each must be held by exactly one of the two files, and is left out of the
    comparison. `control_fingerprint` stands in for a control written before results recorded
    their provenance."""
    added = added or {}
    unknown = set(added) - {"results", "config", "runs"}
    if unknown:
        raise ValueError(f"added: expected the sections 'results', 'config' and 'runs', got {sorted(unknown)}")

    def holds(res: dict, section: str, key: str) -> bool:
        if section == "results":
            return key in res
        if section == "config":
            return key in res.get("config", {})
        return any(key in r for r in res.get("runs", []))

    both = sorted(f"{section}.{key}" for section, keys in added.items() for key in keys
                  if holds(control, section, key) == holds(reference, section, key))
    if both:
        raise ValueError(f"added: {both} held by both files or by neither; only a field one side's code "
                         "did not write is left out")
    drop = lambda d, keys: {k: v for k, v in d.items() if k not in keys}  # noqa: E731
    for path in ("suite", "suite_key", "tasks", "runs", "studies", "config"):
        a, b = ((None if path in added.get("results", []) else res.get(path)) for res in (control, reference))
        if path == "config":
            a, b = (drop(c, ("out", "ckpt_dir", *added.get("config", []))) for c in (control["config"], reference["config"]))
        if path == "runs" and a is not None:
            a, b = ([drop(r, added.get("runs", [])) for r in runs] for runs in (a, b))
        if a != b:
            raise ValueError(f"{path}: the control differs from its reference; the two codes do not compute the same")
    fingerprint = control["provenance"]["fingerprint"] if "provenance" in control else control_fingerprint
    if fingerprint is None:
        raise ValueError("control_fingerprint: the control records no provenance; name the fingerprint it ran")
    if fingerprint == reference["provenance"]["fingerprint"]:
        raise ValueError("provenance.fingerprint: the control ran the reference's own code; it certifies nothing")


def require_comparable(results: list[tuple[str, dict]], groups: tuple[str, ...]) -> None:
    """ValueError naming the first field of `groups` on which two of the (label, result) pairs differ
    (fingerprints as their `code_identity`)."""
    (label0, first), rest = results[0], results[1:]
    for label, other in rest:
        for group in groups:
            for path in GROUPS[group]:
                a, b = field(first, path, label0), field(other, path, label)
                if path == "provenance.fingerprint":
                    a, b = code_identity(a), code_identity(b)
                if a != b:
                    sa, sb = _shown(a, b)
                    raise ValueError(f"{path}: {label0} has {sa}, {label} has {sb}; results that "
                                     f"differ in {group} cannot be combined")



def require_beside(default: tuple[str, dict], study: tuple[str, dict]) -> None:
    """require_comparable for a --study result read beside a default run's (the Claims table): all of
    SAME_RUN, but the code for a study of OWN_COMMIT whose every batch ran, clean, from one of its
    commits with that commit's fingerprint."""
    names, res = list(study[1].get("studies", {})), study[1]
    batches = [(m["commit"], m.get("fingerprint")) for m in res.get("merged_from", [])] or [
        (res["provenance"]["commit"], res["provenance"]["fingerprint"])]
    pairs = OWN_COMMIT.get(names[0], []) if len(names) == 1 else []
    own = bool(pairs) and all(not c.endswith("+dirty") and any(c.startswith(commit) and fp == fingerprint
                                                                for commit, fingerprint in pairs)
                              for c, fp in batches)
    require_comparable([default, study], tuple(g for g in SAME_RUN if not (own and g == "code")))
