"""Mutation testing of the method files: one small change at a time, and whether the spec notices.

Reading order: a tool beside the tests, not part of the method. The suite is this project's
executable spec (README, "Tests are the spec"); a spec that lets a wrong line pass is a hole in
it. This script makes every one-token change of a few kinds to the method code of `moh.py`,
`flow.py`, `consensus.py` and `policy.py` (the `Block` and `MoHPolicy` classes; `PolicyConfig`
is configuration), runs the method tests on each mutant, and lists what survived:

- an arithmetic operator swapped (+ -, * /, ** *) or one operand of a + or - dropped;
- a comparison flipped (< <=, > >=, == !=, is / is not), `and` / `or` swapped, a `not` or a
  unary minus dropped;
- a number changed (an int n -> n + 1, a float x -> 2x, 0.0 -> 1.0);
- a reduction swapped (sum / mean, max / min, amax / amin, all / any, cumprod / cumsum,
  square / abs);
- in a function whose name holds "loss", the value of an assignment detached from the graph;
- the four mutants of issue #25, written out as they were reported.

Input validation (`check_*` functions and every `if ...: raise` block) is left alone: the
bad-input tests cover it, and mutating error messages tells nothing about the method. A survivor
of the method tests is either an equivalent mutant (one that cannot change any result), listed
with the reason in `EQUIVALENT` below, or is run again against the whole suite; what survives
that is a hole in the spec. Each mutant runs in a worker process that keeps torch imported and calls
pytest in-process (about 2 s a mutant on this CPU instead of 8 s for a fresh interpreter).

    python benchmarks/mutate.py                 # every mutant; writes docs/mutation.md
    python benchmarks/mutate.py --list          # the mutants only
    python benchmarks/mutate.py --only moh.py   # one file (the report then covers that file)
"""

from __future__ import annotations

import argparse
import ast
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"moh.py": None, "flow.py": None, "consensus.py": None, "policy.py": {"Block", "MoHPolicy", "_runs"}}
METHOD_TESTS = ["tests/test_moh.py", "tests/test_flow.py", "tests/test_consensus.py", "tests/test_policy.py",
                "tests/test_bad_input.py", "tests/test_readme.py::test_readme_python_block_runs"]
OWN_TEST = {"moh.py": "tests/test_moh.py", "flow.py": "tests/test_flow.py", "consensus.py": "tests/test_consensus.py",
            "policy.py": "tests/test_policy.py"}
TIMEOUT_S = 120  # a mutant that makes the tests hang counts as killed

BINOP_SWAPS = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult}
COMPARE_SWAPS = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
                 ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is}
METHOD_SWAPS = {"sum": "mean", "mean": "sum", "max": "min", "min": "max", "amax": "amin", "amin": "amax",
                "all": "any", "any": "all", "cumprod": "cumsum", "cumsum": "cumprod", "square": "abs", "abs": "square"}

# The four mutants, as (file, the line's text, its replacement).
REPORTED = [
    ("policy.py", "total = l_mix + cfg.lambda_ind * l_ind + cfg.lambda_bal * l_bal",
     "total = l_mix + cfg.lambda_ind * l_ind"),
    ("policy.py", "total = l_mix + cfg.lambda_ind * l_ind + cfg.lambda_bal * l_bal",
     "total = l_mix + cfg.lambda_bal * l_bal"),
    ("policy.py", "l_mix = (step_w * error(fused - target)).mean()",
     "l_mix = (step_w * error(fused.detach() - target)).mean()"),
    ("policy.py", "v = fuse(per_v, alpha)  # the fused velocity, Eq. (13)",
     "v = per_v[:, -1]  # the fused velocity, Eq. (13)"),
]

# Survivors that cannot change any result, keyed by (file, the original line stripped, the
# mutation's description), with the reason. Anything else that survives is a hole in the spec.
_KEEP = "keep = (n_act > 1) & (steps.sum(dim=1) > 0)  # I: intervals with |H_i| > 1 (and a step)"
_SPEED = ("only chooses which of the two execution paths runs, or whether the padded context is built once "
          "or per Euler step; the paths agree to float rounding (tests/test_policy.py pins that), so it changes "
          "the time, not a result")
_SAME_SHAPE = ("of the line's three indices 0, the two that survive read the next block's context keys, or the "
               "values instead of the keys: tensors of the same shape, and only the shape is used (the third, the "
               "batch size read as the head count, is killed)")
_NO_GRAD = "a tensor that takes no gradient (drawn noise, times or fixed weights): detaching it changes nothing"
EQUIVALENT: dict[tuple[str, str, str], str] = {
    ("moh.py", _KEEP, "value detached from the graph"): "a boolean mask: it has no gradient to detach",
    ("moh.py", _KEEP, ".sum( -> .mean("): "the entries are >= 0, so their sum is > 0 exactly when their mean is",
    ("moh.py", "n_act = active.sum(dim=1)", "value detached from the graph"): "a count of booleans: it has no gradient",
    ("moh.py", "def balance_loss(alpha: Tensor, horizons, eps: float = 1e-10, reduce_usage=None) -> Tensor:",
     "1e-10 -> 2e-10"): ("eps only guards a zero mean; the mean usage of an interval is 1 / (its active horizons), so "
                         "for the paper's sets (N <= 10) another 1e-10 moves CV^2 by under 1e-8 relative, below float32 "
                         "rounding (tests pin eps's place in Eq. 16 with an explicit eps)"),
    ("moh.py", "return alpha.sum() * 0.0", ".sum( -> .mean("):
        "both are exactly 0 with a graph to alpha (alpha is checked finite)",
    ("flow.py", "return torch.cat([angle.sin(), angle.cos()], dim=-1)", "drop '-'"):
        "angle is always (B, dim/2), where dim 1 is the last dim",
    ("policy.py", "noise = torch.randn(actions.shape, generator=generator).to(actions)",
     "value detached from the graph"): _NO_GRAD,
    ("policy.py", "tau = sample_tau(B, generator).to(actions)", "value detached from the graph"): _NO_GRAD,
    ("policy.py", "step_w = self.step_weights.to(actions)", "value detached from the graph"): _NO_GRAD,
    ("policy.py", "B, N = kvs[0][0].shape[0], len(self.horizons)", "0 -> 1"): _SAME_SHAPE,
    ("policy.py", "ctx_mask = torch.ones(N, kvs[0][0].shape[2], dtype=torch.bool, device=self.mask.device)", "0 -> 1"):
        _SAME_SHAPE,
    ("policy.py", "execution = execution or self.execution_for(tokens.shape[0])", "0 -> 1"): _SPEED,
    ("policy.py", "execution = execution or self.execution_for(B)", "or -> and"): _SPEED,
    ("policy.py", 'padded = self.padded_context(kvs) if execution == "padded" else None  # once, not per Euler step',
     "== -> !="): _SPEED,
}


@dataclass
class Mutant:
    file: str
    line: int  # 1-based, in the original file
    text: str  # the original line, stripped
    what: str  # the mutation, in words
    source: str  # the whole mutated file


# ---------------------------------------------------------------------------------------
# Making the mutants
# ---------------------------------------------------------------------------------------


def _is_validation(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and len(node.body) == 1 and isinstance(node.body[0], ast.Raise)


def _spans(tree: ast.Module, keep: set[str] | None) -> list[ast.AST]:
    """The expression nodes that may be mutated: inside the kept top-level definitions, outside
    docstrings, input checks, annotations and decorators."""
    out: list[ast.AST] = []

    def visit(node: ast.AST) -> None:
        if _is_validation(node) or (isinstance(node, ast.FunctionDef) and node.name.startswith("check")):
            return
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):  # a docstring
            return
        for name, child in ast.iter_fields(node):
            if name in ("annotation", "returns", "decorator_list"):
                continue
            for c in child if isinstance(child, list) else [child]:
                if isinstance(c, ast.AST):
                    if isinstance(c, ast.expr):
                        out.append(c)
                    visit(c)

    for top in tree.body:
        if isinstance(top, (ast.FunctionDef, ast.ClassDef)) and (keep is None or top.name in keep):
            visit(top)
    return out


def _variants(node: ast.AST, in_loss: bool) -> list[tuple[str, ast.AST]]:
    """(description, replacement node) for each mutation of one expression node."""
    out = []
    if isinstance(node, ast.BinOp) and type(node.op) in BINOP_SWAPS:
        new = BINOP_SWAPS[type(node.op)]()
        out.append((f"{_op(node.op)} -> {_op(new)}", ast.BinOp(node.left, new, node.right)))
        if isinstance(node.op, (ast.Add, ast.Sub)):
            out.append((f"drop '{_op(node.op)} {ast.unparse(node.right)}'", node.left))
        if isinstance(node.op, ast.Add):
            out.append((f"drop '{ast.unparse(node.left)} +'", node.right))
    elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in COMPARE_SWAPS:
        new = COMPARE_SWAPS[type(node.ops[0])]()
        out.append((f"{_op(node.ops[0])} -> {_op(new)}", ast.Compare(node.left, [new], node.comparators)))
    elif isinstance(node, ast.BoolOp):
        new = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        out.append((f"{_op(node.op)} -> {_op(new)}", ast.BoolOp(new, node.values)))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
        out.append((f"drop '{_op(node.op)}'", node.operand))
    elif isinstance(node, ast.Constant) and type(node.value) in (int, float):
        new = node.value + 1 if isinstance(node.value, int) else (node.value * 2 if node.value else 1.0)
        out.append((f"{node.value!r} -> {new!r}", ast.Constant(new)))
    elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
          and node.func.attr in METHOD_SWAPS):
        swapped = ast.Attribute(node.func.value, METHOD_SWAPS[node.func.attr], ast.Load())
        out.append((f".{node.func.attr}( -> .{METHOD_SWAPS[node.func.attr]}(",
                    ast.Call(swapped, node.args, node.keywords)))
    if in_loss and getattr(node, "_assigned", False):
        out.append(("value detached from the graph",
                    ast.Call(ast.Attribute(node, "detach", ast.Load()), [], [])))
    return out


def _op(op: ast.AST) -> str:
    return {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.Lt: "<", ast.LtE: "<=",
            ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=", ast.Is: "is", ast.IsNot: "is not",
            ast.And: "and", ast.Or: "or", ast.USub: "-", ast.Not: "not"}[type(op)]


def mutants_of(file: str) -> list[Mutant]:
    src = (ROOT / file).read_text()
    lines = src.splitlines(keepends=True)
    tree = ast.parse(src)
    loss_nodes = set()
    for fn in ast.walk(tree):  # values assigned to one name inside a *loss* function: their detach mutant
        if isinstance(fn, ast.FunctionDef) and "loss" in fn.name:
            for st in ast.walk(fn):
                if (isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name)
                        and isinstance(st.value, (ast.Call, ast.BinOp)) and "check" not in ast.unparse(st.value)):
                    st.value._assigned = True
                    loss_nodes.add(id(st.value))
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line))
    out = []
    for node in _spans(tree, TARGETS[file]):
        start = offsets[node.lineno - 1] + len(lines[node.lineno - 1].encode()[:node.col_offset].decode())
        end = offsets[node.end_lineno - 1] + len(lines[node.end_lineno - 1].encode()[:node.end_col_offset].decode())
        for what, new in _variants(node, id(node) in loss_nodes):
            mutated = src[:start] + "(" + ast.unparse(ast.fix_missing_locations(new)) + ")" + src[end:]
            out.append(Mutant(file, node.lineno, lines[node.lineno - 1].strip(), what, mutated))
    for f, old, new in REPORTED:
        if f == file and old in src:
            line = src[:src.index(old)].count("\n") + 1
            out.append(Mutant(file, line, old, f"issue #25: {new}", src.replace(old, new, 1)))
    return out


# ---------------------------------------------------------------------------------------
# Running them: workers that keep torch imported and call pytest in-process
# ---------------------------------------------------------------------------------------

_WORKDIR: Path | None = None


def _copy_tree() -> Path:
    work = Path(tempfile.mkdtemp(prefix="mutate-"))
    for path in [*ROOT.glob("*.py"), ROOT / "pyproject.toml", ROOT / "README.md"]:
        shutil.copy(path, work / path.name)
    shutil.copytree(ROOT / "tests", work / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    return work


def _init_worker() -> None:
    global _WORKDIR
    _WORKDIR = _copy_tree()
    os.chdir(_WORKDIR)
    sys.path[:0] = [str(_WORKDIR), str(_WORKDIR / "tests")]
    sys.dont_write_bytecode = True  # a mutated module must never be read back from a stale .pyc
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # pytest's own report of each mutant is not ours to print
    os.dup2(devnull, 2)
    import torch  # noqa: F401  (imported once per worker: the point of running in-process)


def _purge_modules() -> None:
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None) or ""
        if path.startswith(str(_WORKDIR)) or name in ("conftest", "strategies"):
            del sys.modules[name]


def _alarm(signum, frame):
    raise TimeoutError


def run_tests(mutant: Mutant | None, tests: list[str]) -> str:
    """'killed', 'survived' or 'timeout' (killed) for one mutant (None: the unmutated code)."""
    import pytest

    for f in TARGETS:
        shutil.copy(ROOT / f, _WORKDIR / f)
    if mutant is not None:
        (_WORKDIR / mutant.file).write_text(mutant.source)
    _purge_modules()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT_S)
    try:
        code = pytest.main(["-x", "-q", "-q", "-p", "no:cacheprovider", *tests])
    except TimeoutError:
        return "timeout"
    finally:
        signal.alarm(0)
    return "survived" if code == 0 else "killed"


def _job(args: tuple[int, Mutant]) -> tuple[int, str]:
    i, mutant = args
    own = OWN_TEST[mutant.file]
    return i, run_tests(mutant, [own, *[t for t in METHOD_TESTS if t != own]])


def whole_suite(mutant: Mutant | None) -> str:
    """A method-test survivor (None: the unmutated code) against every test, in a fresh
    interpreter, as CI runs them, with every folder the suite reads (the pages and their results)."""
    work = _copy_tree()
    try:
        for folder in ("benchmarks", "docs", "results"):
            shutil.copytree(ROOT / folder, work / folder, ignore=shutil.ignore_patterns("__pycache__"))
        for path in ROOT.glob("requirements*.txt"):
            shutil.copy(path, work / path.name)
        if mutant is not None:
            (work / mutant.file).write_text(mutant.source)
        proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"], cwd=work,
                              capture_output=True, text=True, env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
        return "survived" if proc.returncode == 0 else "killed"
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _cell(text: str) -> str:
    """Text fit for a markdown table cell: a `|` (as in `|H_i|`) would end the cell."""
    return text.replace("|", "\\|")


def report(mutants: list[Mutant], status: list[str], seconds: float, files: list[str]) -> str:
    killed = sum(s != "survived" for s in status)
    rows = []
    for m, s in zip(mutants, status):
        if s == "survived":
            why = EQUIVALENT.get((m.file, m.text, m.what), "**unexplained: a hole in the spec**")
            rows.append(f"| `{m.file}:{m.line}` | `{_cell(m.text)}` | {_cell(m.what)} | {_cell(why)} |")
    per_file = []
    for f in files:
        mine = [s for m, s in zip(mutants, status) if m.file == f]
        per_file.append(f"| `{f}` | {len(mine)} | {sum(s != 'survived' for s in mine)} |")
    reported = [(m, s) for m, s in zip(mutants, status) if m.what.startswith("issue #25")]
    return ("| file | mutants | killed |\n| --- | --- | --- |\n" + "\n".join(per_file)
            + f"\n| all | {len(mutants)} | {killed} ({100 * killed / max(len(mutants), 1):.1f} %) |\n\n"
            + "The issue's four mutants: " + "; ".join(f"`{m.what[11:]}` {s}" for m, s in reported) + ".\n\n"
            + (("Survivors of the whole suite:\n\n| where | line | mutation | why it survives |\n"
                "| --- | --- | --- | --- |\n" + "\n".join(rows) + "\n") if rows else "No mutant survives.\n")
            + f"\n{len(mutants)} mutants in {seconds:.0f} s.\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=list(TARGETS), help="mutate one file only")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--list", action="store_true", help="print the mutants and stop")
    parser.add_argument("--out", default="", help="write the report here (default: print it)")
    args = parser.parse_args(argv)
    files = [args.only] if args.only else list(TARGETS)
    mutants = [m for f in files for m in mutants_of(f)]
    if args.list:
        for m in mutants:
            print(f"{m.file}:{m.line}: {m.what}    [{m.text}]")
        print(f"{len(mutants)} mutants")
        return 0
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.jobs, initializer=_init_worker) as pool:
        if pool.apply(run_tests, (None, METHOD_TESTS)) != "survived":
            raise SystemExit("error: the method tests fail on the unmutated code; fix them first")
        status = [""] * len(mutants)
        for done, (i, s) in enumerate(pool.imap_unordered(_job, list(enumerate(mutants))), 1):
            status[i] = s
            if s == "survived":
                print(f"phase=survivor {mutants[i].file}:{mutants[i].line} {mutants[i].what}    [{mutants[i].text}]",
                      flush=True)
            if done % 25 == 0 or done == len(mutants):
                print(f"phase=mutate done={done}/{len(mutants)} survived={status.count('survived')} "
                      f"elapsed_s={time.perf_counter() - t0:.0f}", flush=True)
    # the whole suite for what survives the method tests and is not explained as equivalent (an
    # equivalent mutant changes no result, so no test can kill it; it is reported with its reason)
    survivors = [i for i, s in enumerate(status) if s == "survived"
                 and (mutants[i].file, mutants[i].text, mutants[i].what) not in EQUIVALENT]
    if survivors and whole_suite(None) != "survived":  # else every survivor would read as killed
        raise SystemExit("error: the whole suite fails on the unmutated code in the copy; fix that first")
    with ThreadPoolExecutor(args.jobs) as threads:  # each runs the whole suite in its own interpreter
        for i, s in zip(survivors, threads.map(lambda i: whole_suite(mutants[i]), survivors)):
            status[i] = s
            print(f"phase=suite {mutants[i].file}:{mutants[i].line} {mutants[i].what}: {s}", flush=True)
    md = report(mutants, status, time.perf_counter() - t0, files)
    if args.out:
        sys.path.insert(0, str(ROOT))
        from experiment import provenance

        head = (f"# Mutation testing of the method files\n\nWhat `python benchmarks/mutate.py --out {args.out}` "
                f"printed on {time.strftime('%Y-%m-%d')} at commit {provenance.commit()} ({args.jobs} workers on this "
                "project's 2-core machine). It changes one token of the method code at a time (the kinds of change "
                "are listed in the script's docstring), runs the method tests on each mutant and the whole suite on "
                "what survives them unexplained; a mutant the suite kills is a change the spec notices. It does not run in CI "
                f"(this run took {(time.perf_counter() - t0) / 60:.0f} minutes); rerun it after changing a method file "
                "or its tests.\n\n")
        Path(args.out).write_text(head + md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
