"""Decision 5 (docs/benchmark.md): candidate recipes for the first run, each measured as decision 4
measured the learning curve, and read by the rule fixed before any of them ran.

Not part of the reading order: a plain script. Each candidate trains the single horizons H = 10, 20,
30 on training seeds 0-2 and evaluates them on the validation episodes 50,000-50,199, paired with
the learning curve's runs on the same seeds and episodes (results/learning-curve/): the default
recipe (2,000 steps) and the claims' (24,000 steps). The rule: a candidate's best single horizon
within 5 points of that horizon at 24,000 steps (the paired difference's point estimate) *and* the
five default policies trained and evaluated in at most 10 minutes on 2 cores; of those that pass,
the fastest becomes the default. The time half is measured by a run of the five default policies
(`time NAME`), only for a candidate that passes the other half.

    python benchmarks/first_run_levers.py train NAME   # -> results/perf/first-run/NAME.json
    python benchmarks/first_run_levers.py time NAME    # the five default policies -> results/perf/first-run/NAME-five.json
    python benchmarks/first_run_levers.py screen NAME  # one cell, H=10 seed 0 -> results/perf/first-run/screen/NAME.json
    python benchmarks/first_run_levers.py table        # -> results/perf/first_run_levers.md

NAME is a key of CANDIDATES (or, for `screen`, of SCREEN) (its flags are train_toy.py's); `train` and `time` run train_toy.py from
this checkout into runs/first-run/, so run them from a clean worktree of one commit.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evidence import comparable, paired  # noqa: E402
from experiment.registry import SINGLES  # noqa: E402

# Fixed 2026-12-23, before any of them ran: the lever the review found (more updates) at about
# twice the default's samples, spent as more steps of the same batch or as smaller batches.
CANDIDATES = {
    "4000-steps": ["--train-steps", "4000"],
    "batch32-8000-steps": ["--batch-size", "32", "--train-steps", "8000"],
    "batch16-16000-steps": ["--batch-size", "16", "--train-steps", "16000"],
}
# Fixed 2026-12-24, before any of them ran (docs/benchmark.md, decision 5, "The other levers"):
# each screened on one cell, H=10 on training seed 0, and taken on to the full protocol only within
# SCREEN_WITHIN points of that cell at 24,000 steps. Steps set to about the 4,000-step candidate's
# training time; "4000-steps" is retrained here as the timing reference.
SCREEN = {
    "4000-steps": ["--train-steps", "4000"],
    "lr-6e-3": ["--train-steps", "4000", "--lr", "0.006"],
    "lr-1.5e-3": ["--train-steps", "4000", "--lr", "0.0015"],
    "warmup-400": ["--train-steps", "4000", "--warmup-steps", "400"],
    "min-lr-3e-4": ["--train-steps", "4000", "--min-lr", "0.0003"],
    "batch32-lr-2.1e-3": ["--batch-size", "32", "--lr", "0.0021", "--train-steps", "8000"],
    "batch16-lr-1.5e-3": ["--batch-size", "16", "--lr", "0.0015", "--train-steps", "16000"],
    "depth1-6000": ["--depth", "1", "--train-steps", "6000"],
    "depth1-batch32-12000": ["--depth", "1", "--batch-size", "32", "--train-steps", "12000"],
    "width64-2500": ["--width", "64", "--train-steps", "2500"],
    "width16-6000": ["--width", "16", "--train-steps", "6000"],
    "demos-100": ["--demos-per-task", "100", "--train-steps", "4000"],
    "demos-400": ["--demos-per-task", "400", "--train-steps", "4000"],
    "ema-0.999": ["--ema", "0.999", "--train-steps", "4000"],
    "tau-uniform": ["--tau-dist", "uniform", "--train-steps", "4000"],
}
SCREEN_WITHIN = 8.0  # points below H=10 seed 0 at 24,000 steps that let a candidate go on
VALIDATION = ["--seeds", "0", "1", "2", "--eval-seed", "50000", "--episodes-per-task", "200"]
OUT = ROOT / "results" / "perf" / "first-run"
CURVE = ROOT / "results" / "learning-curve"
# A candidate whose command is a learning-curve point's (decision 4: the same flags, seeds and
# episodes) is read from that point, not trained again.
ON_THE_CURVE = {"4000-steps": CURVE / "lc-4000.json"}
WITHIN = 5.0  # points below the 24,000-step level that the rule allows
BUDGET_S = 600.0  # the default run's budget on 2 cores


def results_file(name: str) -> Path:
    return ON_THE_CURVE.get(name, OUT / f"{name}.json")


def train(name: str) -> Path:
    """Candidate `name`'s single horizons on the validation episodes, its results.json committed to OUT."""
    if name in ON_THE_CURVE:
        raise ValueError(f"name: {name!r} is the learning curve's point {ON_THE_CURVE[name].name}, not trained again")
    run = ROOT / "runs" / "first-run" / name
    subprocess.run([sys.executable, "train_toy.py", "--policies", *SINGLES, *VALIDATION, *CANDIDATES[name],
                    "--out", str(run)], cwd=ROOT, check=True)
    OUT.mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "results.json", OUT / f"{name}.json")
    return OUT / f"{name}.json"


def screen(name: str) -> Path:
    """Candidate `name`'s screening cell (H=10, training seed 0, the validation episodes), committed
    to OUT/screen/NAME.json."""
    run = ROOT / "runs" / "first-run" / "screen" / name
    subprocess.run([sys.executable, "train_toy.py", "--policies", "H=10", "--seeds", "0", *VALIDATION[2:],
                    *SCREEN[name], "--out", str(run)], cwd=ROOT, check=True)
    (OUT / "screen").mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "results.json", OUT / "screen" / f"{name}.json")
    return OUT / "screen" / f"{name}.json"


def time_five(name: str) -> float:
    """The five default policies under candidate `name`, trained from scratch: the run's wall seconds,
    written to OUT/NAME-five.json."""
    run = ROOT / "runs" / "first-run" / f"{name}-five"
    shutil.rmtree(run, ignore_errors=True)
    subprocess.run([sys.executable, "train_toy.py", *CANDIDATES[name], "--out", str(run)], cwd=ROOT, check=True)
    wall = json.loads((run / "results.json").read_text())["wall_seconds"]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}-five.json").write_text(json.dumps({"candidate": name, "wall_seconds": wall}) + "\n")
    return wall


def _relabeled(res: dict, tag: str) -> list[dict]:
    return [{**r, "name": f"{r['name']} @{tag}"} for r in res["runs"] if r["execution"] == "fixed"]


def _pts(c: dict) -> str:
    return f"{100 * c['diff']:+.1f} [{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"


def table() -> str:
    """Every committed candidate beside the default and the claims' recipe, by the rule."""
    default, recipe = (comparable.load(CURVE / f"lc-{s}.json", "runs") for s in (2000, 24000))
    rows = ["| candidate | H=10 | H=20 | H=30 | its best − itself at 24,000 steps | − the default (2,000 steps) | "
            "five policies, wall on 2 cores | verdict |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in CANDIDATES:
        path = results_file(name)
        if not path.exists():
            rows.append(f"| {name} | not run | | | | | | |")
            continue
        res = comparable.load(path, "runs")
        comparable.require_comparable([(str(CURVE / "lc-2000.json"), default), (str(path), res)],
                                      ("benchmark", "episodes", "protocol", "code", "seeds"))
        runs = [*_relabeled(res, "c"), *_relabeled(default, "2000"), *_relabeled(recipe, "24000")]
        means = {h: 100 * np.mean([r["avg_success"] for r in runs if r["name"] == f"{h} @c"]) for h in SINGLES}
        best = max(SINGLES, key=means.get)
        (up,) = paired.compare(runs, f"{best} @c", f"{best} @24000", res["tasks"], only=["average"])
        (gain,) = paired.compare(runs, f"{best} @c", f"{best} @2000", res["tasks"], only=["average"])
        cells = [f"{means[h]:.1f} ± {100 * np.std([r['avg_success'] for r in runs if r['name'] == f'{h} @c']):.1f}"
                 for h in SINGLES]
        close = 100 * up["diff"] >= -WITHIN
        five = OUT / f"{name}-five.json"
        wall = json.loads(five.read_text())["wall_seconds"] if five.exists() else None
        timed = f"{wall:.0f} s" if wall is not None else "not timed" + ("" if close else " (fails the other half)")
        verdict = ("passes" if wall is not None and wall <= BUDGET_S else "fails: too slow" if wall is not None
                   else "time to measure") if close else f"fails: more than {WITHIN:.0f} points below"
        rows.append(f"| {name} ({' '.join(CANDIDATES[name])}) | " + " | ".join(cells) +
                    f" | {best}: {_pts(up)} | {_pts(gain)} | {timed} | {verdict} |")
    return ("\n".join(rows) + "\n\nSingle horizons on training seeds 0–2, 200 validation episodes per task from "
            "50,000; mean ± std over seeds; paired differences in points with their 95 % intervals, against the "
            "learning curve's runs on the same seeds and episodes. Those ran on another host than the candidates trained "
            "from 2026-12-23 on; at 2,000 steps hosts move such a cell by up to about a point (H=10 seed 0: 67.3, "
            "67.1 and 66.5 % on three hosts, results/learning-curve/ and its certified/), less than the 5 points "
            "the rule reads.")


def _seed0(res: dict, tag: str) -> list[dict]:
    return [r for r in _relabeled(res, tag) if r["name"].startswith("H=10 ") and r["seed"] == 0]


def screen_table() -> str:
    """Every committed screening cell against H=10 seed 0 at 24,000 steps, with its training time
    beside the reference cell's (4,000 steps, retrained in the screen)."""
    recipe = comparable.load(CURVE / "lc-24000.json", "runs")
    cells = {n: comparable.load(OUT / "screen" / f"{n}.json", "runs") for n in SCREEN
             if (OUT / "screen" / f"{n}.json").exists()}
    ref = cells.get("4000-steps")
    ref_s = ref["phase_seconds"]["train H=10 seed 0"] if ref else None
    rows = ["| candidate | flags | H=10, seed 0 | − itself at 24,000 steps | training (s) | / the 4,000-step cell's "
            "| verdict |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name in SCREEN:
        if name not in cells:
            rows.append(f"| {name} | {' '.join(SCREEN[name])} | not run | | | | |")
            continue
        res = cells[name]
        comparable.require_comparable([(str(CURVE / "lc-24000.json"), recipe), (name, res)],
                                      ("benchmark", "episodes", "protocol", "code"))
        runs = [*_seed0(res, "c"), *_seed0(recipe, "24000")]
        (up,) = paired.compare(runs, "H=10 @c", "H=10 @24000", res["tasks"], only=["average"])
        train_s = res["phase_seconds"]["train H=10 seed 0"]
        ratio = f"{train_s / ref_s:.2f}" if ref_s else "—"
        verdict = ("on to the full protocol" if 100 * up["diff"] >= -SCREEN_WITHIN
                   else f"stops: more than {SCREEN_WITHIN:.0f} points below")
        rows.append(f"| {name} | {' '.join(SCREEN[name])} | {100 * runs[0]['avg_success']:.1f} | {_pts(up)} | "
                    f"{train_s:.0f} | {ratio} | {verdict} |")
    return ("\n".join(rows) + "\n\nOne cell a candidate: H=10 on training seed 0, 200 validation episodes per task "
            "from 50,000, paired against its learning-curve cell at 24,000 steps (another host; the 95 % interval is "
            "over episodes only). Training seconds of one core, beside the sitting's other work (one more process "
            "on the two cores), so read them as ratios to the 4,000-step cell of the same screen.")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=["train", "time", "screen", "table"])
    parser.add_argument("name", nargs="?", choices=list({**CANDIDATES, **SCREEN}))
    args = parser.parse_args(argv)
    if args.what != "table" and args.name is None:
        parser.error(f"{args.what}: name a candidate, one of {list(CANDIDATES)}")
    if args.what in ("train", "time") and args.name not in CANDIDATES:
        parser.error(f"{args.what}: {args.name!r} is a screening candidate; name one of {list(CANDIDATES)}")
    if args.what == "screen" and args.name not in SCREEN:
        parser.error(f"screen: name one of {list(SCREEN)}, got {args.name!r}")
    if args.what == "train":
        print(train(args.name))
    elif args.what == "screen":
        print(screen(args.name))
    elif args.what == "time":
        print(f"{args.name}: five policies in {time_five(args.name):.0f} s")
    else:
        md = table() + "\n\n" + screen_table()
        (ROOT / "results" / "perf" / "first_run_levers.md").write_text(md + "\n")
        print(md)


if __name__ == "__main__":
    main()
