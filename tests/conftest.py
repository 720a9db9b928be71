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
    """Output folders of two quick runs: "both", `python train_toy.py --quick --seeds 0 1` in a
    subprocess (two worker processes, into a folder that holds what killed writes leave behind),
    and "one", seed 1 alone in this process with one job, trained from scratch."""
    import train_toy as tt

    root = tmp_path_factory.mktemp("quick")
    both = root / "both"
    (both / "checkpoints").mkdir(parents=True)
    for stray in (both / ".results.json.abc123.tmp", both / "checkpoints" / ".flow-H10-seed0.pt.xyz.tmp"):
        stray.write_bytes(b"")
    # the two runs overlap: the subprocess's serial phases leave a core to the in-process run
    proc = subprocess.Popen([sys.executable, "train_toy.py", "--quick", "--seeds", "0", "1", "--out", str(both)],
                            cwd=Path(__file__).parents[1], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tt.main(["--quick", "--jobs", "1", "--seeds", "1", "--out", str(root / "one")])
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr[-2000:]
    (both / "stdout.txt").write_text(stdout)
    return {name: root / name for name in ("both", "one")}
