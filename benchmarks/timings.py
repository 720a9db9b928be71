"""How long the README's commands take: each run once from a fresh clone of the current commit.

Not part of the reading order: a plain script that clones the repository's HEAD into a temporary
folder, runs there the commands a newcomer runs (with this checkout's virtual environment), and
prints one table of their wall times, the one place the pages quote them from. Run it on a quiet
machine; it takes about as long as the commands (the default run dominates).

    python benchmarks/timings.py                  # --quick, the test suite, the default run
    python benchmarks/timings.py --skip-default   # without the default run

The default run's results.json and results.md, and what it printed, are kept in
results/default/ (the README quotes its output from there).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd: list[str], cwd: Path) -> tuple[float, str, str]:
    """(wall seconds, the last line of its output, the whole output) of a command that must succeed."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"error: {' '.join(cmd)} failed ({proc.returncode}): {(proc.stderr or proc.stdout)[-500:]}")
    lines = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()]
    return seconds, lines[-1] if lines else "", proc.stdout


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--skip-default", action="store_true", help="do not time the default run")
    args = parser.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.strip()
    python = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        rows = [("python train_toy.py --quick", *timed([python, "train_toy.py", "--quick", "--out", "runs/q"], clone)[:2]),
                ("python -m pytest", *timed([python, "-m", "pytest"], clone)[:2])]
        if not args.skip_default:
            seconds, _, printed = timed([python, "train_toy.py", "--out", "runs/default"], clone)
            rows.append(("python train_toy.py", seconds, "(five policies trained from scratch)"))
            keep = ROOT / "results/default"
            keep.mkdir(parents=True, exist_ok=True)
            for name in ("results.json", "results.md"):
                shutil.copy(clone / "runs/default" / name, keep / name)
            (keep / "stdout.txt").write_text(printed.replace(str(clone), "."))
    print(f"| command (fresh clone of {commit}, 2 cores, nothing else running) | wall time | its last line |\n"
          "| --- | --- | --- |")
    for cmd, seconds, last in rows:
        print(f"| `{cmd}` | {seconds:.0f} s | {last[:80]} |")


if __name__ == "__main__":
    main()
