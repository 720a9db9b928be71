"""What makes two results comparable, in one place, and the loader every results tool shares.

Reading order: plumbing for the tools that read results (`paired.py`, `claims.py`, `report.py`,
`ledger.py`); nothing here is the method. A results.json records what determines its numbers:
its config, the benchmark (the suite's name and identity, e.g. a maze's layout and step limit),
the tasks, the episode seeds, the training seeds, the torch world size, and a fingerprint of the
code that trains and evaluates (`fingerprint`). Whoever combines two results names the groups
below that must agree, and `require_comparable` refuses a mismatch with one line naming the
field; no tool keeps its own partial copy of this rule.

- `benchmark`: the suite (its name and identity) and its tasks;
- `episodes`: the evaluation episode seeds (a paired difference needs the same episodes);
- `protocol`: how chunks are executed (--n-exec, Algorithm 1's r, n, m);
- `training`: everything that changes the weights but the seed;
- `code`: the fingerprint of the modules that train and evaluate;
- `seeds`: the training seeds.
"""

from __future__ import annotations

import ast
import hashlib
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The modules whose code determines a run's numbers (a suite may add its own, `code_files`).
CODE_FILES = ("moh.py", "flow.py", "consensus.py", "policy.py", "data.py", "training.py", "rollout.py",
              "distributed.py", "toy_env.py", "experts.py", "config.py", "train_toy.py", "studies.py", "scale.py")

GROUPS = {
    "benchmark": ("suite", "suite_key", "tasks"),
    "episodes": ("config.eval_seed", "config.episodes_per_task"),
    "protocol": ("config.n_exec", "config.dynamic_r", "config.dynamic_n", "config.dynamic_m"),
    "training": ("config.objective", "config.quick", "config.demos_per_task", "config.width", "config.depth",
                 "config.heads", "config.context_tokens", "config.flow_steps", "config.train_steps",
                 "config.batch_size", "config.lr", "config.min_lr", "config.warmup_steps", "config.weight_decay",
                 "config.grad_clip", "config.balance_stats", "config.threads", "config.representation",
                 "config.per_index_norm", "provenance.world_size"),
    "code": ("provenance.fingerprint",),
    "seeds": ("config.seeds",),
}
SAME_RUN = ("benchmark", "episodes", "protocol", "training", "code")
"""The groups two results on different training seeds must share to be combined (merged seeds, a
study read beside the default runs)."""


def _source_without_docs(path: Path) -> str:
    """The module's syntax tree with docstrings (and field docstrings) removed and no line
    numbers: a change to a comment, a docstring or the layout leaves it as it was."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            kept = [s for s in body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant)
                                            and isinstance(s.value.value, str))]
            node.body = kept or [ast.Pass()]
    return ast.dump(tree)


def fingerprint(extra_files: tuple[str, ...] = (), root: Path | None = None) -> str:
    """A 16-hex-digit digest of the code of CODE_FILES (and `extra_files`, relative to the
    repository, or to `root`) and of torch's version: what must not change under merged results."""
    import torch

    root = root or ROOT
    digest = hashlib.sha256(torch.__version__.encode())
    for name in (*CODE_FILES, *extra_files):  # a file an older commit did not have counts as absent
        code = _source_without_docs(root / name) if (root / name).exists() else "<absent>"
        digest.update(name.encode() + b"\0" + code.encode())
    return digest.hexdigest()[:16]


def commit() -> str:
    """The repository's commit, with '+dirty' when a code file differs from it ('unknown' outside git)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *CODE_FILES], cwd=ROOT, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


class CodeChangedError(RuntimeError):
    """The code on disk changed after the run started: its numbers would not be of its fingerprint."""


def check_unchanged(expected: str, extra_files: tuple[str, ...] = ()) -> None:
    """Raise CodeChangedError unless the code on disk still has the fingerprint `expected` (a
    worker process checks this before each job, so a run never mixes two versions of the code)."""
    now = fingerprint(extra_files)
    if now != expected:
        raise CodeChangedError(f"the code changed on disk after this run started (fingerprint {expected}, now {now}); "
                               "rerun it, or run long jobs from a git worktree of a fixed commit")


def record(suite, world_size: int) -> dict:
    """What a results.json stores beside its config: the suite's identity and the provenance. Call
    it when the run starts, so that the fingerprint is of the code that runs, not of files edited
    while it ran."""
    return {"suite": suite.name, "suite_key": suite.key(),
            "provenance": {"commit": commit(), "fingerprint": fingerprint(getattr(suite, "code_files", ())),
                           "world_size": world_size}}


# ---------------------------------------------------------------------------------------
# Reading results, and the one rule for combining them
# ---------------------------------------------------------------------------------------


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
    return result


# Fields added to results after some were committed, at the value those were run with.
ADDED_LATER = {"config.flow_steps": 10}


def field(result: dict, path: str, label: str = "results"):
    value = result
    for part in path.split("."):
        if not isinstance(value, dict) or part not in value:
            if path in ADDED_LATER:
                return ADDED_LATER[path]
            raise ValueError(f"{path}: {label} does not record it (written by an older version? rerun it)")
        value = value[part]
    return value


def _short(value) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 60 else text[:57] + "..."


EQUIVALENT_CODE: dict[str, dict[str, str]] = {
    # 66e1561 adds resuming a killed training to a67fdb8's code: the W=16 seed-0 cell, killed once
    # mid-MoH and resumed, against the same cell from a67fdb8, both on one host (2026-12-20)
    "c5a86a39412965cd": {"as": "e1e154dd5d86aa51",
                         "control": "results/decisive/certified/scale-s0-W16-66e1561.json",
                         "reference": "results/decisive/certified/scale-s0-W16-a67fdb8.json"},
}
"""Fingerprints certified to compute exactly what another does: fingerprint -> {"as": that other
fingerprint, "control": a results file (from the repository's root) of a run with this code,
"reference": the same run with that code, on the same host (float kernels differ between CPUs, so
the same code and seed on another host gives other last digits)}. `certify` requires the control to
hold the reference's numbers, episode by episode (a test checks every entry), and results of the two
fingerprints then count as of the same code (`code_identity`). For a change that adds a capability
without touching what a policy is trained or evaluated with, e.g. resuming a killed training
(docs/decisions.md, "The twice-the-steps point resumes")."""


def code_identity(fp: str) -> str:
    """The fingerprint `fp` counts as when results are combined: its certified equivalent, or itself."""
    return EQUIVALENT_CODE.get(fp, {}).get("as", fp)


def certify(control: dict, reference: dict) -> None:
    """ValueError unless `control` (a run of other code, on the reference's host) holds what
    `reference` holds: the same config but its folders, suite, tasks, and the same runs or studies
    record, every outcome and gate weight bit for bit."""
    for path in ("suite", "suite_key", "tasks", "runs", "studies", "config"):
        a, b = control.get(path), reference.get(path)
        if path == "config":
            a, b = ({k: v for k, v in c.items() if k not in ("out", "ckpt_dir")} for c in (a, b))
        if a != b:
            raise ValueError(f"{path}: the control differs from its reference; the two codes do not compute the same")
    if control["provenance"]["fingerprint"] == reference["provenance"]["fingerprint"]:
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
                    raise ValueError(f"{path}: {label0} has {_short(a)}, {label} has {_short(b)}; results that "
                                     f"differ in {group} cannot be combined")


OWN_COMMIT = {"scale": ("a67fdb8", "66e1561")}
"""Studies whose decisive batches run from commits of their own (docs/decisions.md, "C9 in batches of
scale points"): read beside the default runs of another fingerprint when every batch ran from one of
them (a later one only with a fingerprint certified as the first's, `EQUIVALENT_CODE`)."""


def require_beside(default: tuple[str, dict], study: tuple[str, dict]) -> None:
    """require_comparable for a --study result read beside a default run's (the Claims table): all of
    SAME_RUN, but the code for a study of OWN_COMMIT whose every batch ran from one of its commits, clean."""
    names, res = list(study[1].get("studies", {})), study[1]
    commits = [m["commit"] for m in res.get("merged_from", [])] or [res["provenance"]["commit"]]
    own = len(names) == 1 and OWN_COMMIT.get(names[0]) is not None and all(
        c.startswith(OWN_COMMIT[names[0]]) and not c.endswith("+dirty") for c in commits)  # str.startswith(tuple)
    require_comparable([default, study], tuple(g for g in SAME_RUN if not (own and g == "code")))


def backfill(result: dict, at_commit: str) -> dict:
    """A toy run's results.json written before results recorded their provenance (commit ac11c1b
    and earlier), given the suite and the provenance its numbers came from: the fingerprint of the
    code at `at_commit`, the commit it was run at, marked as filled in afterwards."""
    import tempfile

    if "provenance" in result:
        raise ValueError("results: already record their provenance")
    if result.get("suite", "toy") != "toy":
        raise ValueError("results: only a toy run can be backfilled (a maze's identity is not in its old file)")
    with tempfile.TemporaryDirectory() as tmp:
        if subprocess.run(["git", "cat-file", "-e", f"{at_commit}^{{commit}}"], cwd=ROOT).returncode:
            raise ValueError(f"commit: {at_commit} is not a commit of this repository")
        for name in CODE_FILES:
            shown = subprocess.run(["git", "show", f"{at_commit}:{name}"], cwd=ROOT, capture_output=True, text=True)
            if shown.returncode == 0:  # a file the commit did not have yet stays absent
                (Path(tmp) / name).write_text(shown.stdout)
        digest = fingerprint(root=Path(tmp))
    return {**result, "suite": "toy", "suite_key": {},
            "provenance": {"commit": at_commit, "fingerprint": digest, "world_size": 1, "backfilled": True}}


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 4 or sys.argv[1] != "backfill":
        raise SystemExit("usage: python provenance.py backfill RESULTS_JSON COMMIT  (adds the provenance of a toy "
                         "run written before results recorded it, from the commit it ran at; rewrites the file)")
    try:
        filled = backfill(load(sys.argv[2]), sys.argv[3])
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    from experiment.output_files import write_json

    write_json(sys.argv[2], filled)
    print(f"{sys.argv[2]}: provenance of commit {sys.argv[3]} (fingerprint {filled['provenance']['fingerprint']})")
