"""Shared test settings: the hypothesis profiles, torch on one thread (as train_toy.py), and the
quick runs that several test modules read (each trained once per test session)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, settings

# CI: derandomized (the same examples every run), no per-example deadline (2 shared cores),
# bounded examples so the whole suite stays within its 90 s budget.
settings.register_profile(
    "ci", derandomize=True, deadline=None, max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=200)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

torch.set_num_threads(1)  # as train_toy.py: one thread per process keeps a busy core from stalling the suite


@pytest.fixture(scope="session")
def quick_runs(tmp_path_factory):
    """Output folders of four quick runs: "cli", `python train_toy.py --quick` in a subprocess (two
    worker processes, into a folder that holds what killed writes leave behind); "both", seeds 0
    and 1 in this process with one job; "zero" and "one", each seed alone, loading both's
    checkpoints."""
    import train_toy as tt

    root = tmp_path_factory.mktemp("quick")
    cli = root / "cli"
    (cli / "checkpoints").mkdir(parents=True)
    for stray in (cli / ".results.json.abc123.tmp", cli / "checkpoints" / ".flow-H10-seed0.pt.xyz.tmp"):
        stray.write_bytes(b"")
    proc = subprocess.run([sys.executable, "train_toy.py", "--quick", "--out", str(cli)], cwd=Path(__file__).parents[1],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (cli / "stdout.txt").write_text(proc.stdout)
    for name, seeds in (("both", ["0", "1"]), ("zero", ["0"]), ("one", ["1"])):
        tt.main(["--quick", "--jobs", "1", "--seeds", *seeds, "--ckpt-dir", str(root / "ckpt"), "--out", str(root / name)])
    return {name: root / name for name in ("cli", "both", "zero", "one")}
