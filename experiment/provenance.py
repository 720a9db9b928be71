"""The fingerprint of the code that trains and evaluates, and what a results.json records of it.

Reading order: plumbing of the experiment; nothing here is the method. A run records, when it
starts, the suite's identity, the commit, the world size and `fingerprint()`: a digest of the
code of every module at the top level and in `experiment/` (the rule `code_files`, not a list
that can drift), keyed by module name, read as its syntax tree without docstrings and import
lines (so a docstring, a comment, the layout or a module's move between folders leaves it as it
was), and of the torch, numpy and pymunk versions. Results of different fingerprints are not
combined (`evidence/comparable.py`) unless results/plan.json certifies one as computing what the
other does, by a rerun of a committed cell on one host.
"""

from __future__ import annotations

import ast
import hashlib
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE_FOLDERS = (".", "experiment")
"""Where the fingerprinted modules live: the method, the toy and train_toy.py at the top, the
experiment in its package; `evidence/`, `benchmarks/` and `tests/` read or measure, and are not in it."""


def code_files(root: Path | None = None) -> list[str]:
    """Every module the fingerprint covers, relative to the repository (or `root`), sorted by name."""
    root = root or ROOT
    files = [p.relative_to(root).as_posix() for folder in CODE_FOLDERS for p in (root / folder).glob("*.py")]
    return sorted(files, key=module_name)


def module_name(path: str) -> str:
    """A module's key in the fingerprint: its file name without the folder and `.py`."""
    return Path(path).stem


def _code_without_docs_or_imports(path: Path) -> str:
    """The module's syntax tree with docstrings (and field docstrings) and import statements
    removed and no line numbers: a change to a comment, a docstring, the layout or where an
    import comes from leaves it as it was."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            kept = [s for s in body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant)
                                            and isinstance(s.value.value, str))
                    and not isinstance(s, (ast.Import, ast.ImportFrom))]
            node.body = kept or [ast.Pass()]
    return ast.dump(tree)


def fingerprint(extra_files: tuple[str, ...] = (), root: Path | None = None) -> str:
    """A 16-hex-digit digest of the code of `code_files()` and `extra_files` (a suite's own modules,
    relative to the repository or `root`) and of the torch, numpy and pymunk versions: what must not
    change under merged results."""
    import numpy
    import pymunk
    import torch

    root = root or ROOT
    digest = hashlib.sha256(f"torch {torch.__version__} numpy {numpy.__version__} pymunk {pymunk.version}".encode())
    names = [*code_files(root), *extra_files]
    keys = [module_name(n) for n in names]
    if len(set(keys)) != len(keys):
        raise ValueError(f"code_files: two modules share a name ({sorted(k for k in keys if keys.count(k) > 1)}); "
                         "the fingerprint keys a module by its name")
    for key, name in sorted(zip(keys, names)):
        digest.update(key.encode() + b"\0" + _code_without_docs_or_imports(root / name).encode() + b"\0")
    return digest.hexdigest()[:16]


def commit(extra_files: tuple[str, ...] = ()) -> str:
    """The repository's commit, with '+dirty' when a fingerprinted file (or one of `extra_files`)
    differs from it or is not committed ('unknown' outside git)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *code_files(), *extra_files], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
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
    extra = tuple(getattr(suite, "code_files", ()))
    return {"suite": suite.name, "suite_key": suite.key(),
            "provenance": {"commit": commit(extra), "fingerprint": fingerprint(extra), "world_size": world_size}}
