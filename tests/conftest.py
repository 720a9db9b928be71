"""Shared test settings: the hypothesis profiles, torch on one thread (as train_toy.py), and the
quick runs that several test modules read (each trained once per test session), the all-studies
quick run started in the background when its test is collected."""

import os
import shutil
import subprocess
import sys
import tempfile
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


# 2 episodes a task, not --quick's 3: evaluation is most of a quick run's time, and no test needs a third
QUICK_RUN = ["--quick", "--episodes-per-task", "2"]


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
    proc = subprocess.Popen([sys.executable, "train_toy.py", *QUICK_RUN, "--seeds", "0", "1", "--out", str(both)],
                            cwd=Path(__file__).parents[1], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tt.main([*QUICK_RUN, "--jobs", "1", "--seeds", "1", "--out", str(root / "one")])
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr[-2000:]
    (both / "stdout.txt").write_text(stdout)
    return {name: root / name for name in ("both", "one")}


# The all-studies quick run (tests/test_train_toy.py) trains 27 tiny policies: it starts in a
# subprocess as soon as its test is collected, so that it runs beside the serial tests before it.
ALL_STUDIES = "tests/test_train_toy.py::test_every_study_runs_in_quick_mode_and_writes_its_table"
SCALE_POINTS = [("W=32", {}), ("W=128", {"width": 128}), ("W=128, 2x steps", {"width": 128, "steps_factor": 2})]
_background: dict = {}


def _start_all_studies() -> None:
    out = Path(tempfile.mkdtemp(prefix="moh-all-studies-"))
    code = f"import sys; from experiment import registry; registry.SCALE_POINTS = {SCALE_POINTS!r}; import train_toy; train_toy.main(sys.argv[1:])"
    args = ["--quick", "--study", "all", "scale", "--episodes-per-task", "2", "--out", str(out / "run"),
            "--scale-points", "W=128", "W=128, 2x steps"]  # a batch of points: W=32 left out
    with open(out / "stdout.txt", "w") as so, open(out / "stderr.txt", "w") as se:  # files: a pipe would fill
        _background["all-studies"] = (subprocess.Popen([sys.executable, "-c", code, *args], cwd=Path(__file__).parents[1],
                                                       stdout=so, stderr=se), out)


def pytest_collection_finish(session):
    if any(item.nodeid == ALL_STUDIES for item in session.items):
        _start_all_studies()


def pytest_sessionfinish(session):
    for proc, out in _background.values():
        proc.kill()
        proc.wait()
        shutil.rmtree(out, ignore_errors=True)


@pytest.fixture(scope="session")
def all_studies_run():
    """The output folder of `train_toy.py --quick --study all scale` with SCALE_POINTS as above."""
    if "all-studies" not in _background:
        _start_all_studies()
    proc, out = _background["all-studies"]
    assert proc.wait(timeout=300) == 0, (out / "stderr.txt").read_text()[-2000:]
    return out / "run"
