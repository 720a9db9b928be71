"""Spec of the tools around a run: what may be combined (`provenance.py`, one rule for every
reader), the readers' one-line errors (`claims.py`, `paired.py`, `merge.py`), pasting into the
pages (`pages.py`) and what it pastes (`page_sources.py`), and a run's ownership of its output folder
(`output_files.py`). Each test is one of the probes an adversarial user ran, named after the rule it pins."""

import contextlib
import copy
import io
import json
import os
import runpy
import shutil
import subprocess
import sys
import traceback
import warnings
from pathlib import Path

import numpy as np
import pytest

from evidence import claims
from evidence import merge
from experiment import output_files
from evidence import pages
from evidence import comparable
from experiment import provenance
from evidence import scale_winners, study_tables
from experiment import registry
from evidence import page_sources
import train_toy as tt
from experiment import training
from policy import PolicyConfig

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--quick", "--jobs", "1"]


@pytest.fixture(scope="module")
def runs(quick_runs):
    """The results.json of the session's quick runs: seeds 0 and 1 together ("both"), seed 1 alone
    ("one"), and "zero", both's seed-0 half written as its own file (what a run of seed 0 alone
    writes, as the workers test shows for seed 1)."""
    both = json.loads((quick_runs["both"] / "results.json").read_text())
    zero = quick_runs["both"].parent / "zero.json"
    if not zero.exists():
        zero.write_text(json.dumps({**both, "config": {**both["config"], "seeds": [0]},
                                    "runs": [r for r in both["runs"] if r["seed"] == 0]}))
    return {"both": quick_runs["both"] / "results.json", "zero": zero, "one": quick_runs["one"] / "results.json"}


def cli(*args):
    """(exit code, stdout, stderr) of `python -m MODULE ARGS...`, run in this process as Python
    runs a module's main (a SystemExit's message goes to stderr with code 1; any other exception
    is a traceback), so each call does not pay for importing torch again."""
    assert args[0] == "-m", args
    out, err, code = io.StringIO(), io.StringIO(), 0
    argv, cwd = sys.argv, os.getcwd()
    try:
        os.chdir(ROOT)
        sys.argv = [args[1], *args[2:]]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # runpy's note that the module is imported already
            try:
                runpy.run_module(args[1], run_name="__main__", alter_sys=True)
            except SystemExit as e:
                if isinstance(e.code, str):
                    print(e.code, file=sys.stderr)
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except Exception:  # noqa: BLE001 (as the interpreter would: a traceback, code 1)
                traceback.print_exc()
                code = 1
    finally:
        sys.argv = argv
        os.chdir(cwd)
    return code, out.getvalue(), err.getvalue()


def _retasked(res: dict, task: str) -> dict:
    """`res` as if run on one task `task`: each run's reach outcomes become that task's (a file
    that holds what it says, `comparable.validate`)."""
    return {**res, "tasks": [task], "runs": [{**r, "outcomes": {task: r["outcomes"]["reach"]},
                                              "success": {task: r["success"]["reach"]},
                                              "avg_success": r["success"]["reach"],
                                              "out_of_steps": {task: r["out_of_steps"]["reach"]}} for r in res["runs"]]}


def one_line_error(code, err, *needles):
    assert code != 0 and err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


def saved(tmp_path, name, obj):
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return str(path)


# -- one rule, in one place ------------------------------------------------------------------


def test_results_record_the_suite_the_code_fingerprint_and_the_commit(runs):
    res = json.loads(runs["zero"].read_text())
    assert res["suite"] == "toy" and res["suite_key"] == {}
    assert res["provenance"]["fingerprint"] == provenance.fingerprint() and res["provenance"]["world_size"] == 1
    assert res["provenance"]["commit"]


def test_the_fingerprint_ignores_docstrings_comments_imports_and_folders_but_not_code(tmp_path, monkeypatch):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "m.py").write_text('"""doc"""\nimport os\ndef f():\n    """doc"""\n    return 1  # note\n')
    monkeypatch.setattr(provenance, "ROOT", tmp_path)
    base = provenance.fingerprint()
    (tmp_path / "m.py").write_text('"""other"""\nfrom os import path\n\ndef f():\n    return 1\n')
    assert provenance.fingerprint() == base
    (tmp_path / "m.py").rename(tmp_path / "experiment" / "m.py")  # a move between the covered folders
    assert provenance.code_files() == ["experiment/m.py"] and provenance.fingerprint() == base
    (tmp_path / "experiment" / "m.py").write_text('def f():\n    return 2\n')
    assert provenance.fingerprint() != base


def test_every_module_of_the_method_the_toy_and_the_experiment_is_fingerprinted_and_no_reader_is():
    names = provenance.code_files()
    for path in ("moh.py", "flow.py", "consensus.py", "policy.py", "toy_env.py", "experts.py", "train_toy.py"):
        assert path in names, path
    assert {p.relative_to(ROOT).as_posix() for p in (ROOT / "experiment").glob("*.py")} <= set(names)
    assert not [n for n in names if n.startswith(("evidence/", "benchmarks/", "tests/"))]


def test_the_fingerprint_changes_with_the_numpy_or_pymunk_version(monkeypatch):
    import numpy
    import pymunk

    base = provenance.fingerprint()
    monkeypatch.setattr(numpy, "__version__", "0.0.0")
    assert provenance.fingerprint() != base
    monkeypatch.undo()
    monkeypatch.setattr(pymunk, "version", "0.0.0")
    assert provenance.fingerprint() != base


def test_an_uncommitted_edit_to_any_fingerprinted_file_marks_the_commit_dirty(tmp_path, monkeypatch):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "m.py").write_text("x = 1\n")
    (tmp_path / "notes.txt").write_text("not code\n")
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "c"], check=True)
    monkeypatch.setattr(provenance, "ROOT", tmp_path)
    assert not provenance.commit().endswith("+dirty")
    (tmp_path / "notes.txt").write_text("edited\n")
    assert not provenance.commit().endswith("+dirty")
    (tmp_path / "experiment" / "m.py").write_text("x = 2\n")
    assert provenance.commit().endswith("+dirty")


@pytest.mark.parametrize("path, value, field", [("config.train_steps", 13, "config.train_steps"),
                                                ("config.eval_seed", 5, "config.eval_seed"),
                                                ("suite_key", {"maze_map": [[1]]}, "suite_key"),
                                                ("provenance.fingerprint", "0" * 16, "provenance.fingerprint")])
def test_results_that_differ_in_a_group_are_refused_naming_the_field(runs, path, value, field):
    a = json.loads(runs["zero"].read_text())
    b = copy.deepcopy(a)
    *parents, last = path.split(".")
    target = b
    for part in parents:
        target = target[part]
    target[last] = value
    with pytest.raises(ValueError, match=f"^{field}: A has .*, B has "):
        comparable.require_comparable([("A", a), ("B", b)], tuple(comparable.GROUPS))


# -- claims.py --------------------------------------------------------------------------------


@pytest.mark.parametrize("content, message", [("", "empty"), ('{"config": {', "not valid JSON"), ("{}", "not a results"),
                                              ("[]", "not a results")])
def test_claims_refuses_an_empty_truncated_or_foreign_file_in_one_line(tmp_path, content, message):
    one_line_error(*cli("-m", "evidence.claims", saved(tmp_path, "r.json", content))[::2], message)


@pytest.mark.parametrize("args", [(), ("--help",), ("-h",)])
def test_claims_without_a_file_or_asked_for_help_prints_its_usage_not_a_read_error(args):
    code, _, err = cli("-m", "evidence.claims", *args)
    assert code != 0 and err.startswith("usage: python -m evidence.claims RESULTS_JSON") and "cannot read" not in err, err


def test_claims_refuses_files_in_the_wrong_places_and_runs_that_cannot_decide(runs, tmp_path):
    res = json.loads(runs["zero"].read_text())
    study = {k: v for k, v in res.items() if k != "runs"} | {"studies": {}}
    one_line_error(*cli("-m", "evidence.claims", saved(tmp_path, "s.json", study))[::2], "holds --study results")
    one_line_error(*cli("-m", "evidence.claims", str(runs["zero"]), str(runs["zero"]))[::2], "expected a --study run")
    lacking = {**res, "runs": [r for r in res["runs"] if r["name"] != "H=20"]}
    one_line_error(*cli("-m", "evidence.claims", saved(tmp_path, "l.json", lacking))[::2], "lacks H=20")
    maze = {**_retasked(res, "UMaze"), "suite": "UMaze"}
    one_line_error(*cli("-m", "evidence.claims", saved(tmp_path, "m.json", maze))[::2], "lacks task reach")


def test_claims_refuses_a_study_of_other_episodes_or_config(runs, tmp_path):
    res = json.loads(runs["zero"].read_text())
    for field, value in (("episodes_per_task", 4), ("train_steps", 99)):
        study = {k: v for k, v in res.items() if k != "runs"} | {"studies": {}}
        study["config"] = {**study["config"], field: value}
        one_line_error(*cli("-m", "evidence.claims", str(runs["zero"]), saved(tmp_path, "s.json", study))[::2], f"config.{field}")


def test_an_undecided_row_without_any_difference_is_not_sized_and_c4_names_the_real_throughputs(runs):
    res = json.loads(runs["both"].read_text())
    same = copy.deepcopy(res)
    for r in same["runs"]:
        if r["name"] == "H=30":
            r["outcomes"] = next(x for x in same["runs"] if x["name"] == "H=10" and x["seed"] == r["seed"])["outcomes"]
    row = next(r for r in claims.default_claims(same) if r["id"] == "C1a")
    assert claims.evidence_needed(same["runs"], same["tasks"], {**row, "verdict": "undecided"}).startswith("no difference")
    c4 = next(r for r in claims.default_claims(res) if r["id"] == "C4")
    assert c4["b"] == "H=30" and c4["kind"] == "non-inferior" and "against 5)" in c4["claim"]
    two = copy.deepcopy(res)
    for r in two["runs"]:
        if r["execution"] == "fixed" and r["n_exec"] == 5:
            r["n_exec"], r["throughput"] = 2, 2.0
    two["config"]["n_exec"] = 2
    assert "against 2)" in next(r for r in claims.default_claims(two) if r["id"] == "C4")["claim"]


# -- paired.py and merge.py ------------------------------------------------------------------


def test_paired_refuses_an_empty_file_and_two_mazes_of_different_layouts(runs, tmp_path):
    one_line_error(*cli("-m", "evidence.paired", saved(tmp_path, "e.json", ""), "H=10", str(runs["zero"]), "H=10")[::2], "empty")
    res = json.loads(runs["zero"].read_text())
    a = {**_retasked(res, "UMaze-custom-aaaa"), "suite": "UMaze-custom-aaaa", "suite_key": {"maze_map": [[1, 0]]}}
    b = {**a, "suite_key": {"maze_map": [[0, 1]]}}
    one_line_error(*cli("-m", "evidence.paired", saved(tmp_path, "a.json", a), "H=10", saved(tmp_path, "b.json", b), "H=10")[::2],
                   "suite_key")
    code, out, _ = cli("-m", "evidence.paired", str(runs["zero"]), "H=10", str(runs["zero"]), "H=30")
    assert code == 0 and "| average |" in out


def test_merged_seeds_equal_the_run_that_trained_them_together(runs):
    both = json.loads(runs["both"].read_text())
    merged = merge.merge_seeds([(str(runs["zero"]), json.loads(runs["zero"].read_text())),
                                 (str(runs["one"]), json.loads(runs["one"].read_text()))])
    assert merged["config"]["seeds"] == [0, 1] and merged["runs"] == both["runs"]
    assert merged["comparisons"] == both["comparisons"] and merged["gate_weights"] == both["gate_weights"]
    assert [m["seeds"] for m in merged["merged_from"]] == [[0], [1]]


def test_the_merge_command_writes_the_merged_file_and_says_which_seeds(runs, tmp_path):
    out = tmp_path / "merged.json"
    code, stdout, err = cli("-m", "evidence.merge", "seeds", str(out), str(runs["zero"]), str(runs["one"]))
    assert code == 0 and "merged training seeds [0, 1] of 2 files" in stdout, err
    merged = comparable.load(out, "runs")
    assert merged["runs"] == json.loads(runs["both"].read_text())["runs"]


def test_merging_refuses_shared_seeds_other_fingerprints_and_other_configs(runs):
    zero, one = (json.loads(runs[k].read_text()) for k in ("zero", "one"))
    with pytest.raises(ValueError, match="^seeds: training seed 0 is in both"):
        merge.merge_seeds([("A", zero), ("B", zero)])
    for path, value in (("provenance", {**one["provenance"], "fingerprint": "f" * 16}),
                        ("config", {**one["config"], "lr": 0.1})):
        with pytest.raises(ValueError, match="cannot be combined"):
            merge.merge_seeds([("A", zero), ("B", {**one, path: value})])
    with pytest.raises(ValueError, match="^policies: "):
        merge.merge_seeds([("A", zero), ("B", {**one, "runs": [r for r in one["runs"] if r["name"] != "H=10"]})])


def _study_result(both: dict, seeds: list[int]) -> dict:
    """A --study result on `seeds` made from the quick two-seed run's records: its fixed runs
    renamed into the ATE study's rows, and an l1-error row per single horizon."""

    rename = {"H=30": "baseline H=30", "H=10": "baseline H=30 + ATE", registry.DENSE: registry.DENSE,
              "MoH{10,20,30}": f"{registry.DENSE} + ATE"}
    runs = sorted(({**r, "name": rename[r["name"]]} for r in both["runs"]
                   if r["name"] in rename and r["execution"] == "fixed" and r["n_exec"] == 5 and r["seed"] in seeds),
                  key=lambda r: (list(rename.values()).index(r["name"]), r["seed"]))  # a study's order
    tasks = both["tasks"]
    l1 = [{"name": n, "split": split, "l1_cm": {t: [0.1 * s + i + len(t) for s in seeds] for t in tasks}}
          for i, n in enumerate(("H=10", "H=30")) for split in ("train", "held-out")]
    rest = {k: v for k, v in both.items() if k not in ("runs", "comparisons", "gate_weights", "expert_success")}
    return {**rest, "config": {**both["config"], "seeds": seeds, "study": ["ate", "l1-error"]},
            "studies": {"ate": {"runs": runs, "alpha": 0.1, "k": 2, "comparisons": study_tables.comparisons("ate", runs, tasks)},
                        "l1-error": {"rows": l1, "demos_per_task": 3}}}


def test_study_results_on_disjoint_seeds_merge_into_what_one_run_of_all_the_seeds_holds(runs):
    both = json.loads(runs["both"].read_text())
    joint, zero, one = (_study_result(both, seeds) for seeds in ([0, 1], [0], [1]))
    merged = merge.merge_seeds([("one", one), ("zero", zero)])  # in any order
    assert merged["config"]["seeds"] == [0, 1] and merged["studies"] == joint["studies"]
    assert merged["studies"]["ate"]["comparisons"] != zero["studies"]["ate"]["comparisons"]
    assert [m["seeds"] for m in merged["merged_from"]] == [[1], [0]]
    assert set(claims.study_claims(merged["studies"])) == {"C6", "C7"}


def test_merging_study_results_refuses_other_studies_settings_summaries_and_a_default_run(runs):
    both = json.loads(runs["both"].read_text())
    zero, one = _study_result(both, [0]), _study_result(both, [1])
    cases = [({**one, "studies": {"ate": one["studies"]["ate"]}}, "^studies: zero has \\['ate', 'l1-error'\\]"),
             ({**one, "studies": {**one["studies"], "ate": {**one["studies"]["ate"], "alpha": 0.2}}},
              "^studies.ate.alpha: differs"),
             (json.loads(runs["one"].read_text()), "^zero: holds --study results, one a default run's")]
    for other, message in cases:
        with pytest.raises(ValueError, match=message):
            merge.merge_seeds([("zero", zero), ("one", other)])
    summary = {"task": "reach", "steps": []}
    with pytest.raises(ValueError, match="^studies: thresholds keeps summaries over its seeds"):
        merge.merge_seeds([("zero", {**zero, "studies": {"thresholds": summary}}),
                            ("one", {**one, "studies": {"thresholds": summary}})])
    with pytest.raises(ValueError, match="^seeds: training seed 0 is in both"):
        merge.merge_seeds([("zero", zero), ("again", zero)])


def _scale_result(both: dict, cells: dict[str, list[int]]) -> dict:
    """A --study scale result holding `cells` (scale point -> training seeds) made from the quick
    two-seed run's records: its single horizons and MoH{10,20,30} at each point (the same outcomes
    at every point), and a gate weight per seed that depends on the point and the seed."""

    bases = [*registry.SCALE_SINGLES, registry.SCALE_MOH]
    runs = [{**r, "name": f"{r['name']} at {point}", "point": point}
            for point in (p for p, _ in registry.SCALE_POINTS if p in cells) for b in bases for r in both["runs"]
            if r["name"] == b and r["execution"] == "fixed" and r["n_exec"] == 5 and r["seed"] in cells[point]]
    gate = [study_tables.gate_summary(point, {s: [10.0 * s + len(point), 50.0, 40.0 - 10 * s - len(point)] for s in seeds})
            for point, seeds in cells.items()]
    rest = {k: v for k, v in both.items() if k not in ("runs", "comparisons", "gate_weights", "expert_success")}
    seeds = sorted({s for v in cells.values() for s in v})
    return {**rest, "config": {**both["config"], "seeds": seeds, "study": ["scale"], "scale_points": list(cells)},
            "studies": {"scale": {"runs": runs, "gate": gate, "points": list(cells),
                                  "comparisons": study_tables.comparisons("scale", runs, both["tasks"])}}}


def test_scale_batches_of_points_and_seeds_merge_into_what_one_run_of_every_cell_holds(runs):
    both = json.loads(runs["both"].read_text())
    joint = _scale_result(both, {"W=16": [0, 1], "W=32": [0, 1]})
    parts = [_scale_result(both, cells) for cells in ({"W=32": [0, 1]}, {"W=16": [1]}, {"W=16": [0]})]
    merged = merge.merge_seeds([(f"b{i}", part) for i, part in enumerate(parts)])  # in any order
    assert merged["studies"] == joint["studies"] and merged["config"]["seeds"] == [0, 1]
    assert merged["studies"]["scale"]["gate"][0]["half95_pct"] is not None  # one seed a batch, two merged
    assert [m["scale_points"] for m in merged["merged_from"]] == [["W=32"], ["W=16"], ["W=16"]]
    assert set(claims.study_claims(merged["studies"])) == {"C9"}
    with pytest.raises(ValueError, match="^seeds: training seed 0 at scale point W=16 is in both b0 and b1"):
        merge.merge_seeds([("b0", parts[2]), ("b1", joint)])
    with pytest.raises(ValueError, match="^studies: b1 holds \\['ate', 'l1-error'\\]; scale batches merge only"):
        merge.merge_seeds([("b0", parts[0]), ("b1", _study_result(both, [1]))])
    old = copy.deepcopy(parts[1])
    del old["studies"]["scale"]["gate"][0]["per_seed_pct"]
    with pytest.raises(ValueError, match="^studies.scale.gate: b1 keeps no per-seed weights"):
        merge.merge_seeds([("b0", parts[0]), ("b1", old)])


def test_c9_has_no_verdict_until_every_scale_point_holds_its_planned_seeds(runs):
    """C9 runs in batches over sittings: a verdict read off the first batches would be read before
    its planned cells (seeds 0-4; 0-2 at W=128) are in, so until then the row is interim. Twice
    the steps is the plateau check beside C9, not one of its points (2026-12-19)."""

    both = json.loads(runs["both"].read_text())  # seeds 0, 1; seeds 2-5 relabel their records
    both = {**both, "runs": both["runs"] + [{**r, "seed": r["seed"] + k} for k in (2, 4) for r in both["runs"]]}
    seeds = list(claims.PLANNED_SEEDS["C9"])
    plan = {p: seeds[:registry.TWICE_SEEDS] if p in claims.C9_THREE_SEED_POINTS or o.get("steps_factor", 1) > 1 else seeds
            for p, o in registry.SCALE_POINTS}
    res = _scale_result(both, plan)
    full = claims.study_claims(res["studies"], plan={"C9": seeds})["C9"]
    assert full["verdict"] in claims.paired.VERDICTS and full["ours"].count("(") == len(claims.C9_POINTS) == 5
    assert "2x steps" not in full["ours"]  # a verdict per point of C9, none for the plateau check
    assert claims.C9_POINTS == tuple(p for p, o in registry.SCALE_POINTS if o.get("steps_factor", 1) <= 1)  # no drift
    for short in ({**plan, "W=64": [0, 1, 2, 3]}, {p: v for p, v in plan.items() if p != "W=16"},
                  {**plan, "W=128": [0, 1]}):
        row = claims.study_claims(_scale_result(both, short)["studies"], plan={"C9": seeds})["C9"]
        assert row["verdict"] == "interim" and row["evidence"] == "—"
        assert row["ours"].startswith("interim: 4 of 5 points have their planned seeds (0–4; 0–2 at W=128)")
    for without_twice in ({p: v for p, v in plan.items() if p != "W=128, 2x steps"}, {**plan, "W=128, 2x steps": [0]}):
        row = claims.study_claims(_scale_result(both, without_twice)["studies"], plan={"C9": seeds})["C9"]
        assert row["verdict"] == full["verdict"] and row["ours"] == full["ours"]  # the check does not hold C9 back
    extra = claims.study_claims(_scale_result(both, {**plan, "W=128": [0, 1, 2, 3]})["studies"], plan={"C9": seeds})["C9"]
    assert extra["verdict"] in claims.paired.VERDICTS  # more seeds than planned still read
    two = {p: [0, 1] for p in plan}  # without a plan: complete on the seeds its run holds
    assert claims.study_claims(_scale_result(both, two)["studies"])["C9"]["verdict"] in claims.paired.VERDICTS
    assert claims.study_claims(_scale_result(both, two)["studies"], plan={"C9": seeds})["C9"]["verdict"] == "interim"
    (twice,) = [c for c in res["studies"]["scale"]["comparisons"] if c["task"] == "average"
                and (c["a"], c["b"]) == ("H=10 at W=128, 2x steps", "H=10 at W=128")]
    assert twice["seeds"] == 3  # paired on the three seeds the twice-the-steps point trains


def test_each_scale_points_winner_is_its_best_single_horizon_on_the_task_against_its_worst(runs):
    """The issue's second question, "does the push-park winner move?", is read per point off the
    best single horizon *on that task* against the worst on it; the average's best-against-worst
    pair (the study table's row) names another pair wherever the task ranks them differently."""
    both = json.loads(runs["both"].read_text())
    scale_runs = _scale_result(both, {"W=16": [0, 1], "W=64": [0, 1]})["studies"]["scale"]["runs"]
    for r in scale_runs:  # at W=64, H=10 solves push-park only and H=30 every task but push-park
        solved = {"H=10 at W=64": lambda t: t == "push-park", "H=30 at W=64": lambda t: t != "push-park"}.get(r["name"])
        if solved:
            r["outcomes"] = {t: [float(solved(t))] * len(v) for t, v in r["outcomes"].items()}
            r["success"] = {t: float(solved(t)) for t in r["outcomes"]}
            r["avg_success"] = float(np.mean(list(r["success"].values())))
    rows = scale_winners.scale_winners(scale_runs)
    assert claims.best_single_at(scale_runs, "W=64") == "H=30"  # best on the average ...
    assert next(r for r in rows if (r["point"], r["task"]) == ("W=64", "push-park"))["a"] == "H=10 at W=64"  # ... not here
    assert [(r["point"], r["task"]) for r in rows] == [(p, t) for p in ("W=16", "W=64") for t in ("reach", "push-park")]
    for r in rows:
        mean = {n: np.mean([x["success"][r["task"]] for x in scale_runs if x["name"] == n])
                for n in {x["name"] for x in scale_runs if x["point"] == r["point"] and len(x["horizons"]) == 1}}
        assert mean[r["a"]] == max(mean.values()) and mean[r["b"]] == min(mean.values()) and r["diff"] >= 0
        assert r["a"].endswith(f" at {r['point']}") and r["seeds"] == 2
        assert r["verdict"] == claims.paired.verdict(r["ci95"], +1, "superior")
    assert "Does the winner on `push-park` move?" in scale_winners.scale_winners_markdown(scale_runs)
    twice = [{**r, "name": r["name"].replace("W=64", "W=128, 2x steps"), "point": "W=128, 2x steps"}
             for r in scale_runs if r["point"] == "W=64"]  # the plateau check is not a point of the question
    assert scale_winners.scale_winners(scale_runs + twice) == rows
    with pytest.raises(ValueError, match="^tasks: expected some of \\['reach'"):
        scale_winners.scale_winners(scale_runs, tasks=("stack",))


def test_the_push_park_winner_moves_only_when_two_points_decidedly_crown_different_horizons():
    def row(point, best, verdict, task="push-park"):
        return {"point": point, "task": task, "a": f"{best} at {point}", "verdict": verdict}

    moved = [row("W=16", "H=10", "held"), row("W=64", "H=30", "held"), row("W=64", "H=10", "held", "reach")]
    assert scale_winners.winner_moves(moved).startswith("it moves: H=10 at `W=16`, H=30 at `W=64`")
    assert scale_winners.winner_moves(moved, "reach").startswith("it does not move: H=10")
    same = [row("W=16", "H=10", "held"), row("W=64", "H=10", "held")]
    assert scale_winners.winner_moves(same) == "it does not move: H=10 is decidedly best at every point"
    one = [row("W=16", "H=10", "held"), row("W=32, 1/3 steps", "H=30", "undecided")]
    assert scale_winners.winner_moves(one) == ("not shown to move: decidedly best only H=10 at `W=16`; "
                                        "no decided winner at `W=32, 1/3 steps`")  # different, but not both decided
    assert scale_winners.winner_moves([row("W=16", "H=10", "level")]) == "not shown to move: no point has a decided winner"
    with pytest.raises(ValueError, match="^rows: expected best-against-worst records on 'push-park'"):
        scale_winners.winner_moves(moved[2:])


def test_the_claims_note_says_each_scale_point_has_its_own_seeds_while_their_seeds_differ(runs):
    """Batches land point by point: while W=16 holds seeds 0-1 and W=32 seed 0 only, "C9: 2 training
    seeds (0–1)" would say that every point's interval is over two seeds."""
    both = json.loads(runs["both"].read_text())
    uneven = claims._group_spread(_scale_result(both, {"W=16": [0, 1], "W=32": [0]}))
    assert uneven == "each point's training seeds (named in its row) and the episodes"
    assert claims._group_spread(_scale_result(both, {"W=16": [0, 1], "W=32": [0, 1]})) == "2 training seeds (0–1) and the episodes"


def test_the_study_page_says_how_many_seeds_each_comparison_pairs_when_rows_differ(runs):
    """Merged scale batches pair W=16 on seeds 0-1 and W=32 on seed 0: a header "over the 2 training
    seed(s)" would pass W=32's episodes-only intervals off as two seeds' (it did, until 2026-12-19)."""

    both = json.loads(runs["both"].read_text())
    page = study_tables.markdown({**_scale_result(both, {"W=16": [0, 1], "W=32": [0]}), "wall_seconds": 1.0})
    assert "over each row's training seeds (its last column) and the episodes" in page and "2 training seed(s)" not in page
    rows = {line.split(" | ")[0].strip("| "): line for line in page.splitlines() if " − " in line and "at W=" in line}
    assert rows and all(line.endswith(" | 2 |" if "W=16" in a else " | 1 |") for a, line in rows.items())
    even = study_tables.markdown({**_scale_result(both, {"W=16": [0, 1], "W=32": [0, 1]}), "wall_seconds": 1.0})
    assert "over the 2 training seed(s) and the episodes" in even and "training seeds |" not in even


def test_only_a_scale_result_from_its_own_commit_is_read_beside_default_runs_of_other_code(runs, monkeypatch):
    both = json.loads(runs["both"].read_text())
    monkeypatch.setattr(comparable, "OWN_COMMIT", {"scale": [("abc1234", "1" * 16)]})  # code no rerun certified

    def moved(res, commit, fp):  # as if run from another commit, with other code
        return {**res, "provenance": {**res["provenance"], "commit": commit, "fingerprint": fp}}

    own, own_fp = comparable.OWN_COMMIT["scale"][0]
    scale_res = _scale_result(both, {"W=32": [0, 1]})
    comparable.require_beside(("runs", both), ("scale", moved(scale_res, own + "12345", own_fp)))
    for study, commit, fp in ((scale_res, "0452275abcde", own_fp), (scale_res, own + "12345+dirty", own_fp),
                              (scale_res, own + "12345", "0" * 16),  # its commit, but not its commit's code
                              (_study_result(both, [0, 1]), own + "12345", own_fp)):
        with pytest.raises(ValueError, match="^provenance.fingerprint: runs has"):
            comparable.require_beside(("runs", both), ("study", moved(study, commit, fp)))


def test_a_certified_fingerprint_combines_as_its_equivalent_and_an_uncertified_one_does_not(runs, monkeypatch):
    both = json.loads(runs["both"].read_text())
    fp = both["provenance"]["fingerprint"]

    def of_code(res, code):
        return {**res, "provenance": {**res["provenance"], "fingerprint": code}}

    monkeypatch.setattr(comparable, "EQUIVALENT_CODE", {"f" * 16: {"as": fp}})
    comparable.require_comparable([("a", both), ("b", of_code(both, "f" * 16))], comparable.SAME_RUN)
    with pytest.raises(ValueError, match="^provenance.fingerprint: a has"):
        comparable.require_comparable([("a", both), ("b", of_code(both, "e" * 16))], comparable.SAME_RUN)


def test_certify_passes_an_identical_rerun_of_other_code_and_refuses_any_differing_outcome(runs):
    both = json.loads(runs["both"].read_text())
    rerun = {**both, "config": {**both["config"], "out": "elsewhere", "ckpt_dir": "elsewhere/ckpt"},
             "provenance": {**both["provenance"], "fingerprint": "f" * 16}}
    comparable.certify(rerun, both)
    flipped = json.loads(json.dumps(rerun))
    task = next(iter(flipped["runs"][0]["outcomes"]))
    flipped["runs"][0]["outcomes"][task][0] ^= 1
    with pytest.raises(ValueError, match="^runs: the control differs"):
        comparable.certify(flipped, both)
    with pytest.raises(ValueError, match="^config: the control differs"):
        comparable.certify({**rerun, "config": {**rerun["config"], "train_steps": 1}}, both)
    with pytest.raises(ValueError, match="^provenance.fingerprint: the control ran the reference's own code"):
        comparable.certify({**rerun, "provenance": both["provenance"]}, both)


@pytest.mark.parametrize("fp", sorted(comparable.EQUIVALENT_CODE))
def test_a_certified_fingerprint_has_a_committed_control_that_holds_its_reference_exactly(fp):
    entry = comparable.EQUIVALENT_CODE[fp]
    control, reference = (comparable.load(ROOT / entry[k]) for k in ("control", "reference"))
    # a control from before results recorded provenance names its fingerprint in the entry
    ran = control["provenance"]["fingerprint"] if "provenance" in control else entry["control_fingerprint"]
    assert ran == fp and reference["provenance"]["fingerprint"] == entry["as"]
    comparable.certify(control, reference, entry.get("added"), entry.get("control_fingerprint"))
    assert "provenance" not in control or not control["provenance"]["commit"].endswith("+dirty")  # it ran from a commit


def test_certify_leaves_out_only_fields_one_side_never_wrote_and_needs_a_fingerprint_for_an_old_control(runs):
    """A field one side's code adds is left out of the comparison only where the other side lacks
    it, so that naming a field in 'added' cannot hide a difference in it; either side may be newer."""
    both = json.loads(runs["both"].read_text())
    old = {k: v for k, v in both.items() if k != "provenance"}
    old["runs"] = [{k: v for k, v in r.items() if k != "throughput"} for r in both["runs"]]
    with pytest.raises(ValueError, match="^runs: the control differs"):
        comparable.certify(old, both, control_fingerprint="0" * 16)
    comparable.certify(old, both, {"runs": ["throughput"]}, control_fingerprint="0" * 16)
    with pytest.raises(ValueError, match="^added: \\['runs.throughput'\\] held by both files or by neither"):
        comparable.certify({**old, "runs": both["runs"]}, both, {"runs": ["throughput"]}, control_fingerprint="0" * 16)
    with pytest.raises(ValueError, match="^control_fingerprint: the control records no provenance"):
        comparable.certify(old, both, {"runs": ["throughput"]})
    newer = {**both, "config": {**both["config"], "a_new_flag": False}, "provenance": {**both["provenance"],
                                                                                       "fingerprint": "f" * 16}}
    with pytest.raises(ValueError, match="^config: the control differs"):
        comparable.certify(newer, both)
    comparable.certify(newer, both, {"config": ["a_new_flag"]})


def test_scale_points_choose_the_policies_a_scale_batch_trains_and_bad_labels_are_refused():
    from experiment.config import Config

    cfg = Config(study=["scale"], scale_points=["W=16", "W=32, 1/3 steps"])
    assert cfg.policy_names() == ["H=10 @W=16", "H=20 @W=16", "H=30 @W=16", "MoH{10,20,30} @W=16",
                                  "H=10 @W=32, 1/3 steps", "H=20 @W=32, 1/3 steps", "H=30 @W=32, 1/3 steps",
                                  "MoH{10,20,30} @W=32, 1/3 steps"]
    assert len(Config(study=["scale"]).policy_names()) == 26  # every point: 6 x 4, and mean fusion at 64 and 128
    for study, points in ((["scale"], ["W=17"]), (["scale"], ["W=16", "W=16"]), (["ate"], ["W=16"])):
        with pytest.raises(ValueError, match="^--scale-points: expected distinct labels"):
            Config(study=study, scale_points=points)


def test_joined_mazes_hold_a_policy_over_every_files_task_and_drop_one_missing_anywhere(runs):
    res = json.loads(runs["zero"].read_text())

    def run(name, task, outcomes, throughput=5.0):
        return {"name": name, "execution": "fixed", "r": None, "n_exec": 5, "seed": 0, "horizons": [10],
                "episodes_per_task": len(outcomes), "success": {task: sum(outcomes) / len(outcomes)},
                "outcomes": {task: outcomes}, "out_of_steps": {task: 0}, "throughput": throughput}

    a = {**res, "suite": "A", "tasks": ["A"], "runs": [run("H=10", "A", [1, 1]), run("H=30", "A", [0, 1])]}
    b = {**res, "suite": "B", "tasks": ["B"], "runs": [run("H=10", "B", [0, 0], throughput=7.0)]}
    joined, tasks = merge.merge_tasks([("a", a), ("b", b)])
    assert tasks == ["A", "B"] and [r["name"] for r in joined] == ["H=10"]
    (r,) = joined
    assert r["success"] == {"A": 1.0, "B": 0.0} and r["outcomes"] == {"A": [1, 1], "B": [0, 0]}
    assert r["avg_success"] == 0.5 and r["throughput"] == 6.0 and r["out_of_steps"] == {"A": 0, "B": 0}


def test_joining_mazes_refuses_the_toy_other_seeds_other_episodes_and_duplicate_tasks(runs, tmp_path):
    res = json.loads(runs["zero"].read_text())
    maze = lambda name, **cfg: {**res, "suite": name, "tasks": [name], "config": {**res["config"], **cfg},  # noqa: E731
                                "runs": [{**r, "success": {name: 0.5}, "outcomes": {name: [1, 0]},
                                          "out_of_steps": {name: 1}} for r in res["runs"]],
                                "expert_success": {name: 1.0}, "expert_out_of_steps": {name: 0}}
    a, b = maze("UMaze"), maze("Medium")
    assert "| H=10 |" in merge.tasks_markdown([("a", a), ("b", b)])
    for other, message in ((res, "^suite: "), (maze("Medium", seeds=[1]), "^config.seeds: "),
                           (maze("Medium", episodes_per_task=4), "^config.episodes_per_task: "),
                           (maze("UMaze"), "^tasks: expected files with distinct tasks")):
        with pytest.raises(ValueError, match=message):
            merge.merge_tasks([("a", a), ("b", other)])
    one_line_error(*cli("-m", "evidence.merge", "tasks", str(tmp_path / "missing.json"), str(runs["zero"]))[::2], "cannot read")


# -- pages.py ---------------------------------------------------------------------------------


@pytest.fixture()
def site(tmp_path):
    (tmp_path / "docs").mkdir()
    for page in ("README.md", "docs/a.md"):
        (tmp_path / page).write_text("intro\n<!-- t:start -->\n| old |\n| --- |\n<!-- t:end -->\noutro\n")
    return tmp_path


def test_pasting_replaces_the_section_on_every_page_that_holds_the_marker(site):
    src = site / "new.md"
    src.write_text("### heading\n\n| a | b |\n| --- | --- |\n| 1 | 2 |\n")
    assert pages.paste("t", src, site) == [site / "README.md", site / "docs/a.md"]
    assert (site / "docs/a.md").read_text() == ("intro\n<!-- t:start -->\n### heading\n\n| a | b |\n| --- | --- |\n"
                                                 "| 1 | 2 |\n<!-- t:end -->\noutro\n")


@pytest.mark.parametrize("content, message", [("", "is empty"), ('{"runs": []}', "looks like JSON"),
                                              ("| a |\n| --- |\n<!-- t:end -->", "marker comment"),
                                              ("just words", "no markdown table")])
def test_pasting_refuses_what_is_not_a_table_block(site, content, message):
    src = site / "src.md"
    src.write_text(content)
    with pytest.raises(ValueError, match=message):
        pages.paste("t", src, site)
    assert "| old |" in (site / "README.md").read_text()


def test_a_multi_page_paste_is_all_or_nothing(site):
    (site / "docs/a.md").write_text("<!-- t:end -->\n<!-- t:start -->\n")  # a misplaced marker on the second page
    src = site / "src.md"
    src.write_text("| a |\n| --- |\n")
    with pytest.raises(ValueError, match="exactly one"):
        pages.paste("t", src, site)
    assert "| old |" in (site / "README.md").read_text(), "the first page must not change either"


def test_pasting_refuses_a_read_only_or_symlinked_page(site):
    src = site / "src.md"
    src.write_text("| a |\n| --- |\n")
    os.chmod(site / "docs/a.md", 0o444)  # read-only by its mode, whoever runs the tests (root may write anyway)
    with pytest.raises(ValueError, match="read-only"):
        pages.paste("t", src, site)
    assert "| old |" in (site / "README.md").read_text()


def test_pasting_refuses_a_symlinked_page(site):
    src = site / "src.md"
    src.write_text("| a |\n| --- |\n")
    (site / "docs/real.md").write_text((site / "docs/a.md").read_text())
    (site / "docs/a.md").unlink()
    (site / "docs/a.md").symlink_to(site / "docs/real.md")
    with pytest.raises(ValueError, match="symlink"):
        pages.paste("t", src, site)
    assert "| old |" in (site / "README.md").read_text()


def test_a_figure_is_stale_when_the_numbers_it_plots_are_not_what_its_results_give_now(site, monkeypatch):
    from evidence import figures

    rows = [{"id": "C2", "a": "MoH", "b": "H=20", "task": "average", "diff": 0.033, "ci95": (-0.041, 0.107),
             "verdict": "undecided"},
            {"id": "C5", "verdict": "—"}]  # a row without a difference is not plotted
    assert figures.claims_points(rows) == [("C2  MoH − H=20", 3.3, -4.1, 10.7, "undecided")]
    now = {"rows": rows}

    def make(path=None):
        if path is not None:
            figures.claims_figure(now["rows"], [0, 1], 200, 0.02, path)
        return figures.claims_data(now["rows"], [0, 1], 200)

    monkeypatch.setattr(pages, "SOURCES", {})
    monkeypatch.setattr(pages, "FIGURES", {"docs/f.png": make})
    assert pages.stale(site) == ["docs/f.png: figure"]  # not drawn yet
    make(site / "docs/f.png")
    assert pages.stale(site) == []
    assert figures.plotted_data(site / "docs/f.png").startswith("training seeds 0–1 (2), 200 episodes per task\n")
    now["rows"] = [{**rows[0], "diff": 0.034}]  # the results moved; the figure did not
    assert pages.stale(site) == ["docs/f.png: figure"]


# -- a run owns its folder ------------------------------------------------------------------


def test_a_rerun_into_a_used_folder_leaves_no_file_of_the_earlier_run(runs, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(runs["one"].parent, out)
    assert (out / "claims.md").exists() and (out / "fig_dynamic.png").exists()
    tt.main([*QUICK, "--policies", "H=10", "H=20", "--seeds", "1", "--ckpt-dir", str(out / "checkpoints"),
             "--out", str(out)])
    assert not (out / "claims.md").exists() and not (out / "fig_dynamic.png").exists()
    assert not (out / "fig_gate_weights.png").exists() and (out / "results.md").exists()


def test_a_second_run_on_a_held_folder_is_refused_and_a_dead_holder_leaves_no_lock(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    lock = output_files.FolderLock(out)
    with pytest.raises(SystemExit) as stop:
        tt.main([*QUICK, "--out", str(out)])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "is in use by another run" in err and err.count("\n") == 1
    lock.release()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from experiment import output_files; output_files.FolderLock(sys.argv[1]); "
                               "print('held', flush=True); time.sleep(60)", str(out)], cwd=ROOT, stdout=subprocess.PIPE)
    assert holder.stdout.readline().strip() == b"held"
    holder.kill()
    holder.wait()
    output_files.FolderLock(out).release()  # the killed holder's lock went with it


def test_a_run_refused_on_a_held_checkpoint_folder_leaves_no_output_folder_of_its_own(tmp_path, capsys):
    """Its new --out was made and locked before the held --ckpt-dir refused it; it used to stay, holding a .lock."""
    held = tmp_path / "ckpt"
    held.mkdir()
    lock = output_files.FolderLock(held)
    with pytest.raises(SystemExit) as stop:
        tt.main([*QUICK, "--out", str(tmp_path / "new" / "run"), "--ckpt-dir", str(held)])
    assert stop.value.code == 2 and "is in use by another run" in capsys.readouterr().err
    assert not (tmp_path / "new" / "run").exists() and (held / ".lock").exists()
    lock.release()


def test_a_training_seed_a_worker_could_not_seed_is_refused_before_the_run():
    with pytest.raises(ValueError, match=r"^--seeds: expected distinct integers from 0 to 2\*\*31 - 1"):
        tt.parse_config(["--quick", "--seeds", str(2**31)])
    assert tt.parse_config(["--quick", "--seeds", str(2**31 - 1)]).seeds == [2**31 - 1]


def test_a_worker_refuses_a_job_once_the_code_on_disk_differs_from_the_runs():
    trainer = training.Trainer(tt.Config(out="o", ckpt_dir="c"), registry.SPECS, fingerprint="0" * 16)
    with pytest.raises(provenance.CodeChangedError, match="changed on disk after this run started"):
        training._in_worker((len, trainer, ()))
    assert training._in_worker((lambda t: "ran", training.Trainer(
        tt.Config(out="o", ckpt_dir="c"), registry.SPECS, fingerprint=provenance.fingerprint()), ())) == "ran"


def test_checkpoint_keys_hold_the_world_size_and_the_balance_statistics_mode():
    cfg = tt.Config(out="o", ckpt_dir="c")
    pcfg = PolicyConfig(obs_dim=1, act_dim=1)
    one = training.train_key(pcfg, cfg, 0)
    two_global = training.train_key(pcfg, cfg, 0, world_size=2)
    two_local = training.train_key(pcfg, tt.Config(out="o", ckpt_dir="c", balance_stats="local"), 0, world_size=2)
    assert one != two_global != two_local and two_local["balance_stats"] == "local"
    assert training.train_key(pcfg, tt.Config(out="o", ckpt_dir="c", balance_stats="local"), 0) == one


@pytest.mark.parametrize("args, message", [(["--episodes-per-task", "1"], "--episodes-per-task: expected an integer >= 2"),
                                           (["--study", "ate", "--policies", "H=10"], "--policies would be ignored")])
def test_a_run_refuses_settings_it_cannot_report_or_would_ignore(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        tt.main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and err.count("\n") == 1, err


def test_a_sized_row_whose_seed_variance_is_estimated_at_zero_says_its_plan_can_only_grow():
    """Three seeds of the same coin against a policy that always fails: the seeds' mean square is
    below the residual's, the seed variance's estimate is 0, and the plan's low end is the plan
    itself; the page says so instead of printing one plan twice as a range."""
    coin = (np.random.default_rng(0).random((3, 400)) < 0.5).astype(int)
    runs = [{"name": name, "seed": s, "outcomes": {"reach": (coin[s] if name == "A" else 0 * coin[s]).tolist()}}
            for name in ("A", "B") for s in range(3)]
    said = claims.evidence_needed(runs, ["reach"], {"a": "A", "b": "B", "task": "reach", "verdict": "undecided"},
                                  half_width=0.05)
    assert "no fewer, up to" in said and said.count("seeds") >= 2, said
    spread = np.stack([coin[0], coin[1] * 0, coin[2]])  # seeds that disagree: an estimate above 0, a two-sided range
    runs = [{**r, "outcomes": {"reach": spread[r["seed"]].tolist()}} if r["name"] == "A" else r for r in runs]
    said = claims.evidence_needed(runs, ["reach"], {"a": "A", "b": "B", "task": "reach", "verdict": "undecided"},
                                  half_width=0.05)
    assert "no fewer" not in said and " to " in said, said


def test_claims_read_studies_run_apart_each_on_its_own_seeds_and_never_one_claim_twice():
    """C6 from an `ate` batch of seeds 2-3 and C8 from a `regression` batch of seeds 4-6: the
    table decides both and its note names each claim's own seeds; two results deciding C6 are refused."""
    res = comparable.load(ROOT / "results/decisive/s0-1.json", "runs")
    rng = np.random.default_rng(0)

    def runs_of(names, seeds):
        return [{"name": n, "seed": s, "outcomes": {t: (rng.random(20) < 0.7).astype(int).tolist() for t in res["tasks"]}}
                for n in names for s in seeds]
    ate = {"config": {"seeds": [2, 3]}, "studies": {"ate": {"runs": runs_of(["baseline H=30 + ATE", "baseline H=30"], [2, 3])}}}
    reg = {"config": {"seeds": [4, 5, 6]},
           "studies": {"regression": {"runs": runs_of(["pi_reg MoH{3..30}", "pi_reg H=10", "pi_reg H=30"], [4, 5, 6])}}}
    md = claims.claims_markdown(res, [ate, reg])
    assert "C6: 2 training seeds (2–3)" in md and "C8: 3 training seeds (4–6)" in md, md[-400:]
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| C")}
    assert "pi_reg MoH{3..30} − pi_reg H=10" in rows["C8"] and "H=30 + ATE − H=30" in rows["C6"]
    assert "not decided by this run" in rows["C5"]
    for cid in ("C6", "C8"):  # random outcomes: undecided, and the last column sizes each undecided part
        assert "**undecided**" in rows[cid] and rows[cid].rstrip(" |").endswith(")"), rows[cid]
    assert rows["C8"].count("95 % range of the seed variance") == 2 and "− pi_reg H=30: " in rows["C8"].split("**")[-1]
    with pytest.raises(ValueError, match=r"studies_results: \['C6'\] decided by two"):
        claims.claims_markdown(res, [ate, ate])
    # on the decisive episodes a row waits for its planned seeds (2-6): C8 on 4-6 is interim, no verdict
    decisive = {**reg, "config": {**reg["config"], "eval_seed": claims.DECISIVE_EVAL_SEED}}
    rows = {line.split(" | ")[0].strip("| "): line for line in claims.claims_markdown(res, [ate, decisive]).splitlines()
            if line.startswith("| C")}
    assert "| interim: training seeds 4–6 of the planned 2–6; so far: pi_reg MoH{3..30} − pi_reg H=10: " in rows["C8"]
    assert "**interim** | secondary | — |" in rows["C8"] and "(undecided)" not in rows["C8"] and "**undecided**" in rows["C6"]
    full = {**decisive, "config": {**decisive["config"], "seeds": [2, 3, 4, 5, 6]},
            "studies": {"regression": {"runs": runs_of(["pi_reg MoH{3..30}", "pi_reg H=10", "pi_reg H=30"], range(2, 7))}}}
    assert "**interim**" not in claims.claims_markdown(res, [ate, full])


def _as_maze(res: dict, maze: str, task: str) -> dict:
    """A toy result recast as one maze's: the outcomes of the toy's `task` become the maze's own."""
    runs = [{**r, "success": {maze: r["success"][task]}, "avg_success": r["success"][task],
             "outcomes": {maze: r["outcomes"][task]}, "out_of_steps": {maze: r["out_of_steps"][task]}}
            for r in res["runs"]]
    return {**res, "suite": maze, "tasks": [maze], "runs": runs,
            "comparisons": claims.default_comparisons(runs, [maze], res["config"]["n_exec"]),
            "expert_success": {maze: 1.0}, "expert_out_of_steps": {maze: 0}}


def test_maze_claims_read_c1a_on_the_shorter_maze_c1b_on_the_longer_and_the_rest_on_their_average(runs):
    res = json.loads(runs["both"].read_text())
    medium, large = _as_maze(res, "Medium", "reach"), _as_maze(res, "Large", "push-park")
    joined, tasks = merge.merge_tasks([("medium", medium), ("large", large)])
    rows = {r["id"]: r for r in claims.default_claims({"runs": joined, "tasks": tasks, "config": res["config"]},
                                                      claims.MAZE_TASKS)}
    assert rows["C1a"]["task"] == "Medium" and rows["C1b"]["task"] == "Large"
    for cid, toy_task in (("C1a", "reach"), ("C1b", "push-park")):  # the maze's outcomes are that toy task's
        (toy,) = claims.paired.compare(res["runs"], rows[cid]["a"], rows[cid]["b"], res["tasks"], only=[toy_task])
        assert rows[cid]["diff"] == pytest.approx(toy["diff"]) and rows[cid]["ci95"] == pytest.approx(toy["ci95"])
    assert {rows[c]["task"] for c in ("C2", "C3", "C4", "C4b")} == {"average"}
    dense = [r for r in joined if r["name"] == "MoH{3..30}" and r["execution"] == "fixed"]
    assert all(r["avg_success"] == pytest.approx((r["success"]["Medium"] + r["success"]["Large"]) / 2) for r in dense)
    table = claims.maze_claims_markdown({"runs": joined, "tasks": tasks, "config": res["config"]})
    assert "on Medium:" in table and "on Large:" in table and "C5" not in table
    with pytest.raises(ValueError, match="^result: expected the mazes"):
        claims.maze_claims_markdown({"runs": medium["runs"], "tasks": ["Medium"], "config": res["config"]})
    waiting = claims.maze_claims_markdown(None, ["results/decisive/mazes/Large/"])
    assert waiting.count("not read yet") == 1 and "results/decisive/mazes/Large/" in waiting


def test_maze_pages_wait_for_both_mazes_then_paste_their_claims_tables_and_costs(runs, tmp_path, monkeypatch):
    """Each maze folder of results/decisive/mazes/ merges on its own; the Claims table reads once
    Medium and Large are both in, and each maze batch has a row in the costs table."""
    res = json.loads(runs["both"].read_text())
    monkeypatch.setattr(page_sources, "ROOT", tmp_path)
    assert "none yet" in page_sources.maze_tables() and "not read yet" in page_sources.maze_claims()
    for maze, task in (("Medium", "reach"), ("Large", "push-park")):
        (tmp_path / page_sources.MAZES / maze).mkdir(parents=True)
        if maze == "Large":  # while Large's batches land, each maze keeps its own tables (joined ones would refuse)
            first = json.loads(json.dumps(_as_maze(res, maze, task)))  # its own config, not res's
            first["config"]["seeds"], first["runs"] = [0], [r for r in first["runs"] if r["seed"] == 0]
            (tmp_path / page_sources.MAZES / maze / "s0.json").write_text(json.dumps(first))
            tables = page_sources.maze_tables()
            assert "(now Medium 0, 1, Large 0)" in tables and "| Medium | Large |" not in tables
            assert "| policy | Medium | average |" in tables and "| policy | Large | average |" in tables
            assert tables.index("**PointMaze Medium**") < tables.index("| policy | Medium |") \
                   < tables.index("**PointMaze Large**") < tables.index("| policy | Large |")
            (tmp_path / page_sources.MAZES / maze / "s0.json").unlink()
        (tmp_path / page_sources.MAZES / maze / "s0-1.json").write_text(json.dumps(_as_maze(res, maze, task)))
        if maze == "Medium":
            assert "not yet: results/decisive/mazes/Large/ (no batch)" in page_sources.maze_claims()
            assert "| policy | Medium | average |" in page_sources.maze_tables()  # one maze: its own run's tables
    table = page_sources.maze_claims()
    assert "not read yet" not in table and "H=10 − H=30 on Medium:" in table and "H=30 − H=10 on Large:" in table
    for maze, task in (("Medium", "reach"), ("Large", "push-park")):  # on the decisive episodes: wait for 0-4
        decisive = _as_maze(res, maze, task)
        decisive["config"]["eval_seed"] = claims.DECISIVE_EVAL_SEED
        (tmp_path / page_sources.MAZES / maze / "s0-1.json").write_text(json.dumps(decisive))
    assert "not yet: results/decisive/mazes/Medium/ (training seeds 0, 1 of 0–4), results/decisive/mazes/Large/ " \
           "(training seeds 0, 1 of 0–4)." in page_sources.maze_claims()
    assert "| Medium | Large | average |" in page_sources.maze_tables()
    costs = page_sources.decisive_costs()
    assert "`results/decisive/mazes/Medium/s0-1.json` | PointMaze Medium" in costs
    assert "`results/decisive/mazes/Large/s0-1.json` | PointMaze Large" in costs


def test_scale_batches_from_their_own_commit_give_the_claims_row_the_figure_and_cost_rows(runs, tmp_path, monkeypatch):
    """results/decisive/studies-scale/ merges its batches of points and seeds (`merge.merge_scale`),
    is read beside the default runs though its code differs (`comparable.OWN_COMMIT`), and gives
    C9's row, the scale figure's numbers and one cost row per batch naming its points."""
    both = json.loads(runs["both"].read_text())
    monkeypatch.setattr(page_sources, "ROOT", tmp_path)
    assert page_sources.scale_figure() == ""  # no batch: no figure, and none is stale
    (tmp_path / "results/decisive/studies-scale").mkdir(parents=True)
    (tmp_path / "results/decisive/s0-1.json").write_text(json.dumps(both))
    own, own_fp = comparable.OWN_COMMIT["scale"][0]
    moved = {"commit": own + "12345", "fingerprint": own_fp}
    for name, cells in (("s0-1-W32.json", {"W=32": [0, 1]}), ("s0-W16.json", {"W=16": [0]}),
                        ("s1-W16.json", {"W=16": [1]})):
        res = _scale_result(both, cells)
        (tmp_path / "results/decisive/studies-scale" / name).write_text(
            json.dumps({**res, "provenance": {**res["provenance"], **moved}}))
    claims_table = page_sources.decisive("claims")()
    assert "| C9 |" in claims_table and "not decided by this run: `--study scale`" not in claims_table
    data = page_sources.scale_figure()
    assert data.splitlines()[0].startswith("W=16 | H=10 | reach |") and "(2)" in data
    costs = page_sources.decisive_costs()
    assert costs.count("studies `scale` (points W=16)") == 2 and "(points W=32) | 0, 1 |" in costs
    assert "resumed" not in costs  # a batch without a log beside it ran in one go
    (tmp_path / "results/decisive/studies-scale/s1-W16.log").write_text("config {}\nphase=resume\nconfig {}\n")
    row = [line for line in page_sources.decisive_costs().splitlines() if "s1-W16.json`" in line]
    assert "in the last of the 2 runs it resumed across (their output: `s1-W16.log`) | its own 4 policies a seed, " \
           "across those runs" in row[0]
    default = both["config"]["policies"]
    assert page_sources.study_trains({"study": ["scale"], "scale_points": ["W=16"], "policies": default}) == (4, 0)
    assert page_sources.study_trains({"study": ["scale"], "scale_points": ["W=32"], "policies": default}) == (0, 4)


def test_the_rollout_gif_shows_every_task_side_by_side_and_a_finished_episode_holds_its_last_frame(tmp_path):
    from evidence import figures
    from PIL import Image

    def frames(*colors):  # solid 20x20 frames, one per color
        return [np.full((20, 20, 3), c, np.uint8) for c in colors]

    films = {"short": (frames(10, 200), True), "long": (frames(50, 100, 150, 250), False)}
    figures.rollout_gif(films, "title", tmp_path / "r.gif", height=40)
    with Image.open(tmp_path / "r.gif") as im:
        assert im.n_frames == 4 and im.size == (4 + 2 * (40 + 4), 2 * 14 + 40 + 4)
        middle = []  # each panel's centre pixel in every frame: left "short", right "long"
        for i in range(im.n_frames):
            im.seek(i)
            rgb = im.convert("RGB")
            middle.append([rgb.getpixel((4 + 20, 2 * 14 + 20))[0], rgb.getpixel((4 + 44 + 20, 2 * 14 + 20))[0]])
    assert middle == [[10, 50], [200, 100], [200, 150], [200, 250]]
    assert not list(tmp_path.glob("*.tmp")), "no temporary file may be left behind"


# -- a results file must hold what it says ----------------------------------------------------


@pytest.mark.parametrize("tamper, message", [
    (lambda r: r["config"].update(seeds=[4, 5]), "config.seeds says \\[4, 5\\], its runs hold training seeds \\[0, 1\\]"),
    (lambda r: r["config"].update(seeds=[0, 0]), "config.seeds: expected distinct"),
    (lambda r: r["runs"][0]["outcomes"][r["tasks"][0]].__setitem__(0, 2), "expected a list of 0 and 1"),
    (lambda r: r["runs"][0]["outcomes"][r["tasks"][0]].append(1), "episodes, the run says"),
    (lambda r: r["runs"][0]["success"].update({r["tasks"][0]: 0.5}), "its outcomes give"),
    (lambda r: r["runs"][0].update(avg_success=0.123), "avg_success is 0.123"),
    (lambda r: r["runs"].append(copy.deepcopy(r["runs"][0])), "a second run of the same policy"),
    (lambda r: r["runs"][0].pop("outcomes"), "lacks \\['outcomes'\\]"),
    (lambda r: r["config"].pop("eval_seed"), "config.eval_seed: expected the run's setting, an integer, got None"),
    (lambda r: r["config"].update(episodes_per_task=150), "runs of \\[.*\\] episodes per task, config.episodes_per_task says 150"),
])
def test_a_file_whose_runs_contradict_what_it_says_is_refused_in_one_line(runs, tmp_path, tamper, message):
    res = json.loads(runs["both"].read_text())
    tamper(res)
    path = tmp_path / "t.json"
    path.write_text(json.dumps(res))
    with pytest.raises(ValueError, match=message):
        comparable.load(path)
    code, _, err = cli("-m", "evidence.merge", "seeds", str(tmp_path / "m.json"), str(path), str(runs["zero"]))
    one_line_error(code, err)


def test_a_merge_refuses_the_same_input_twice_a_copy_of_one_and_an_output_that_is_an_input(runs, tmp_path):
    copy_of_zero = tmp_path / "copy.json"
    shutil.copy(runs["zero"], copy_of_zero)
    for args, needle in (((runs["zero"], runs["zero"]), "given twice"), ((runs["zero"], copy_of_zero), "given twice"),
                         ((runs["one"], runs["zero"]), "is one of the files")):
        out = runs["zero"] if needle == "is one of the files" else tmp_path / "m.json"
        code, _, err = cli("-m", "evidence.merge", "seeds", str(out), *map(str, args))
        one_line_error(code, err, needle)
    assert json.loads(runs["zero"].read_text())["config"]["seeds"] == [0]  # the input was not overwritten
    one_line_error(*cli("-m", "evidence.merge", "seeds", str(tmp_path), str(runs["zero"]), str(runs["one"]))[::2],
                   "OUT: cannot write")  # a folder


def test_check_fails_on_a_lost_or_doubled_marker_a_section_on_no_page_and_an_unreadable_figure(site, monkeypatch):
    monkeypatch.setattr(pages, "SOURCES", {"t": lambda: "| old |\n| --- |"})
    monkeypatch.setattr(pages, "FIGURES", {})
    assert pages.stale(site) == []
    text = (site / "docs/a.md").read_text()
    (site / "docs/a.md").write_text(text.replace("<!-- t:start -->\n", ""))  # its start marker deleted
    assert pages.stale(site) == ["docs/a.md: marker t is end, expected one start then one end"]
    (site / "docs/a.md").write_text(text + text.replace("| old |", "| 99 |"))  # a second copy, another number
    assert pages.stale(site) == ["docs/a.md: marker t is start then end then start then end, expected one start "
                                 "then one end"]
    (site / "docs/a.md").write_text(text)
    monkeypatch.setattr(pages, "SOURCES", {"t": lambda: "| old |\n| --- |", "u": lambda: "| u |\n| --- |"})
    assert pages.stale(site) == ["u: on no page"]
    monkeypatch.setattr(pages, "SOURCES", {"t": lambda: "| old |\n| --- |"})
    (site / "docs/f.png").write_text("not a picture")
    monkeypatch.setattr(pages, "FIGURES", {"docs/f.png": lambda path=None: ""})
    assert pages.stale(site) == ["docs/f.png: not a readable figure (UnidentifiedImageError)"]


def test_a_mismatch_of_two_long_values_is_shown_where_they_differ_not_cut_before_it():
    layout = [[1] * 12] + [[1] + [0] * 10 + [1] for _ in range(4)] + [[1] * 12]
    other = json.loads(json.dumps(layout))
    other[4][9] = "g"
    with pytest.raises(ValueError) as e:
        comparable.require_comparable([("a.json", {"suite": {"maze_map": layout}}),
                                       ("b.json", {"suite": {"maze_map": other}})], ("benchmark",))
    message = str(e.value)
    assert message.startswith("suite: a.json has ...") and '"g"' in message and len(message) < 300


def test_the_c2_ledger_reads_interim_until_the_planned_seeds_are_in_then_off_the_strictest_interval(runs, tmp_path):
    """C2 at 96,000 steps (decision 4's ledger): no verdict before every planned seed is in, then
    the verdict of the 98.3 % interval (Holm's first step for a family of three), not the 95 %."""
    both = json.loads(runs["both"].read_text())
    assert "**not yet read** |" in page_sources.c2_ledger(str(tmp_path), planned=[0, 1])
    rng = np.random.default_rng(0)  # 200 episodes a task that vary, so that the two intervals differ
    for r in both["runs"]:
        outcomes = {t: rng.binomial(1, 0.7 if r["name"] == "MoH{10,20,30}" else 0.5, 200).tolist() for t in both["tasks"]}
        r.update(outcomes=outcomes, success={t: float(np.mean(o)) for t, o in outcomes.items()}, episodes_per_task=200,
                 out_of_steps={t: 0 for t in both["tasks"]})
        r["avg_success"] = float(np.mean(list(r["success"].values())))
    both["config"]["episodes_per_task"] = 200
    (tmp_path / "s0-1.json").write_text(json.dumps({**both, "config": {**both["config"], "train_steps": 96000}}))
    with pytest.raises(ValueError, match="ran 96000 steps on 200 episodes a task from 100000, expected 96000 on 200 "
                                         "from 400000"):
        page_sources.c2_ledger(str(tmp_path), planned=[0, 1])
    interim = page_sources.c2_ledger(str(tmp_path), planned=[0, 1, 2], eval_seed=100000)
    assert "**interim**" in interim and "2 of the 3 planned training seeds (0–2) are in;" in interim
    assert "every policy at ≥ 95 %" not in interim
    capped, first = json.loads(json.dumps(both)), both["tasks"][0]  # every policy succeeds on the first task
    for r in capped["runs"]:
        r["outcomes"][first], r["success"][first] = [1] * 200, 1.0
        r["avg_success"] = float(np.mean(list(r["success"].values())))
    (tmp_path / "s0-1.json").write_text(json.dumps({**capped, "config": {**capped["config"], "train_steps": 96000}}))
    rest = ", ".join(capped["tasks"][1:])
    assert (f"are in; every policy at ≥ 95 % (or every one ≤ 5 %) on {first}, so the average moves with {rest};"
            in page_sources.c2_ledger(str(tmp_path), planned=[0, 1, 2], eval_seed=100000))
    (tmp_path / "s0-1.json").write_text(json.dumps({**both, "config": {**both["config"], "train_steps": 96000}}))
    final = page_sources.c2_ledger(str(tmp_path), planned=[0, 1], eval_seed=100000)
    best = page_sources.claims._best_single(both["runs"], both["config"]["n_exec"])
    a, b = (page_sources.paired.outcomes(both["runs"], n, both["tasks"])[1] for n in ("MoH{10,20,30}", best))
    _, strict = page_sources.paired.paired_difference(a, b, 1 - 0.05 / 3)
    _, wide = page_sources.paired.paired_difference(a, b, 0.95)
    assert strict[0] <= wide[0] and strict[1] >= wide[1] and strict != wide  # it holds the 95 % one
    assert f"[{100 * strict[0]:+.1f}, {100 * strict[1]:+.1f}] | **{page_sources.paired.verdict(strict)}** |" in final
    with pytest.raises(ValueError, match="holds training seeds \\[0\\] that the plan \\(1, 2\\) does not name"):
        page_sources.c2_ledger(str(tmp_path), planned=[1, 2], eval_seed=100000)


def test_the_readme_reads_what_longer_training_did_to_c2_only_once_every_planned_seed_is_in(runs, tmp_path):
    """The README's regime line counts the ledger's seeds while it is interim, and only with all of
    them says what the verdict means for MoH's edge, the tasks at a ceiling named."""
    both = json.loads(runs["both"].read_text())
    first = both["tasks"][0]
    for r in both["runs"]:  # every policy succeeds on the first task; MoH{10,20,30} loses on the others
        outcomes = {t: [1] * 200 if t == first else ([0] * 200 if r["name"] == "MoH{10,20,30}" else [1] * 200)
                    for t in both["tasks"]}
        r.update(outcomes=outcomes, success={t: float(np.mean(o)) for t, o in outcomes.items()}, episodes_per_task=200,
                 out_of_steps={t: 0 for t in both["tasks"]})
        r["avg_success"] = float(np.mean(list(r["success"].values())))
    both["config"].update(episodes_per_task=200, train_steps=96000, eval_seed=400000)
    assert page_sources._c2_status(str(tmp_path), planned=[0, 1]).startswith("C2 there trains across sittings, 0 of its 2 ")
    (tmp_path / "s0-1.json").write_text(json.dumps(both))
    assert page_sources._c2_status(str(tmp_path), planned=[0, 1, 2]).startswith("C2 there trains across sittings, 2 of its 3 ")
    final = page_sources._c2_status(str(tmp_path), planned=[0, 1])
    assert "trained to 96,000 steps (seeds 0, 1, fresh episodes)" in final and "**not held** family-wise" in final
    assert page_sources.C2_EDGE["not held"] in final
    *rest, last = both["tasks"][1:]
    assert f"only {', '.join(rest)} and {last} can move it there ({first} at the ceiling)" in final
    assert page_sources.C2_EDGE.keys() == {"held", "not held", "level", "undecided"}  # every verdict has its words
