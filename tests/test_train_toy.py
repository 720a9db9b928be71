"""Spec of `train_toy.py`: the paper's evaluation protocol end to end (section "Experimental
Setup"), on the toy tasks: a quick run through every code path, its results schema,
reproducibility, and checkpoints that are never half-written nor silently reused."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from evidence import regime, study_tables
from experiment import config, data, output_files, registry
import experts
import toy_env
import train_toy as tt
from experiment import training
from hypothesis import given, settings, strategies as st

from experiment.checkpoints import CheckpointError, Partial, load_checkpoint, save_checkpoint
from conftest import QUICK_RUN
from experiment.data import build_dataset, data_stats
from policy import PolicyConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_run(quick_runs):
    return quick_runs["both"], (quick_runs["both"] / "stdout.txt").read_text()


def test_quick_run_writes_results_matching_the_schema(quick_run):
    out, stdout = quick_run
    res = json.loads((out / "results.json").read_text())
    assert {"config", "tasks", "expert_success", "wall_seconds", "runs"} <= set(res)
    assert res["tasks"] == list(toy_env.TASKS) and set(res["expert_success"]) == set(toy_env.TASKS)
    names = {r["name"] for r in res["runs"]}
    assert {"H=10", "H=20", "H=30", "MoH{10,20,30}", "MoH{3..30}"} <= names
    for r in res["runs"]:
        assert r["objective"] == "flow" and r["execution"] in ("fixed", "dynamic")
        assert set(r["success"]) == set(toy_env.TASKS) and all(0 <= v <= 1 for v in r["success"].values())
        assert r["avg_success"] == pytest.approx(np.mean(list(r["success"].values())))
        assert isinstance(r["seed"], int) and r["episodes_per_task"] == res["config"]["episodes_per_task"]
        if r["execution"] == "fixed":
            assert r["r"] is None and r["throughput"] == r["n_exec"]
        else:
            assert r["r"] > 0 and r["horizons"] == list(range(3, 31, 3)) and 5 <= r["throughput"] <= 30
    assert sum(r["execution"] == "dynamic" for r in res["runs"]) == len(res["config"]["dynamic_r"]) * 2  # two seeds
    for r in res["runs"]:  # per-episode outcomes, in episode-seed order, that give the rates back
        assert set(r["outcomes"]) == set(toy_env.TASKS)
        for task, outcomes in r["outcomes"].items():
            assert len(outcomes) == r["episodes_per_task"] and set(outcomes) <= {0, 1}
            assert np.mean(outcomes) == pytest.approx(r["success"][task])
    pairs = {(c["a"], c["b"]) for c in res["comparisons"]}
    for mixture in ("MoH{10,20,30}", "MoH{3..30}"):
        assert {(mixture, single) for single in ("H=10", "H=20", "H=30")} <= pairs
    assert {(f"MoH{{3..30}} dynamic r={r}", "MoH{3..30}") for r in res["config"]["dynamic_r"]} <= pairs
    assert {c["task"] for c in res["comparisons"]} == {*toy_env.TASKS, "average"}
    for c in res["comparisons"]:
        assert set(c) == {"a", "b", "task", "diff", "ci95", "seeds", "episodes_per_task"}
        assert -1 <= c["ci95"][0] <= c["diff"] <= c["ci95"][1] <= 1 and c["seeds"] == 2
    assert {"demonstrations", "training", "evaluation", "figures"} <= set(res["phase_seconds"])
    claims = (out / "claims.md").read_text()
    assert all(f"| {c} |" in claims for c in ("C1a", "C1b", "C2", "C3", "C4", "C5", "C6", "C7", "C8"))
    for name in ("results.md", "fig_horizons.png", "fig_dynamic.png", "fig_gate_weights.png", "fig_tasks.png",
                 "rollouts.gif"):
        assert (out / name).stat().st_size > 0, name
    assert len(list((out / "checkpoints").glob("*.pt"))) == 10
    assert not list(out.rglob("*.tmp")), "no temporary file may be left behind"
    assert "| policy |" in stdout and "scripted expert" in stdout
    lines = stdout.rstrip().splitlines()  # the regime first and last, then the config
    assert lines[0] == lines[-1] == regime.describe(res["config"]["train_steps"], quick=True)
    assert lines[1].startswith("config {") and lines[-2].startswith("phase=done ")
    assert claims.startswith("**Not the Claims table.** --quick") and "### Success rates, --quick: a smoke run" in stdout


def test_workers_and_one_process_give_identical_results(quick_runs):
    """"both" trained and evaluated seeds 0 and 1 in 2 worker processes; "one" trained seed 1 alone
    in one process: the same numbers, outcome for outcome (so a seed's results do not depend on
    the other seeds of its run either)."""
    both, one = (json.loads((quick_runs[k] / "results.json").read_text()) for k in ("both", "one"))
    assert one["policies_trained"] == 5 and one["runs"] == [r for r in both["runs"] if r["seed"] == 1]
    assert one["expert_success"] == both["expert_success"]


def test_a_rerun_that_loads_checkpoints_reproduces_their_numbers(quick_runs, tmp_path, capsys):
    both = json.loads((quick_runs["both"] / "results.json").read_text())
    again = tt.main([*QUICK_RUN, "--jobs", "1", "--policies", "H=10", "H=20", "--ckpt-dir",
                     str(quick_runs["both"] / "checkpoints"), "--out", str(tmp_path)])
    assert "phase=train " not in capsys.readouterr().out and again["checkpoints_reused"] == 2
    assert again["runs"] == [r for r in both["runs"] if r["seed"] == 0 and r["name"] in ("H=10", "H=20")]


def test_evaluate_only_loads_every_checkpoint_and_refuses_a_missing_or_stale_one_before_any_work(quick_runs, tmp_path):
    both = json.loads((quick_runs["both"] / "results.json").read_text())
    ckpt = str(quick_runs["both"] / "checkpoints")
    again = tt.main([*QUICK_RUN, "--jobs", "1", "--evaluate-only", "--policies", "H=10", "MoH{10,20,30}",
                     "--ckpt-dir", ckpt, "--out", str(tmp_path / "loaded")])
    assert again["policies_trained"] == 0 and again["runs"] == [
        r for r in both["runs"] if r["seed"] == 0 and r["name"] in ("H=10", "MoH{10,20,30}")]
    with pytest.raises(CheckpointError, match="^--evaluate-only: no checkpoint .*flow-H10-seed2.pt to load"):
        tt.main([*QUICK_RUN, "--jobs", "1", "--evaluate-only", "--policies", "H=10", "--seeds", "2",
                 "--ckpt-dir", ckpt, "--out", str(tmp_path / "missing")])
    with pytest.raises(CheckpointError, match="trained with another config \\(differs in: train_steps\\)"):
        tt.main([*QUICK_RUN, "--jobs", "1", "--evaluate-only", "--policies", "H=10", "--train-steps", "13",
                 "--ckpt-dir", ckpt, "--out", str(tmp_path / "stale")])
    assert not (tmp_path / "missing").exists() and not (tmp_path / "stale").exists()  # refused runs leave nothing


def test_shipped_checkpoints_are_only_read_and_a_file_that_changed_since_its_manifest_is_refused(quick_runs, tmp_path):
    import shutil
    from experiment.checkpoints import MANIFEST, write_manifest
    shipped = tmp_path / "shipped"
    shutil.copytree(quick_runs["both"] / "checkpoints", shipped, ignore=shutil.ignore_patterns(".*"))
    shutil.copy(quick_runs["both"] / "results.json", shipped / "trained.json")
    manifest = write_manifest(shipped, shipped / "trained.json", "quick checkpoints")
    assert set(manifest["files"]) == {p.name for p in shipped.glob("*.pt")} and manifest["seeds"] == [0, 1]
    run = [*QUICK_RUN, "--jobs", "1", "--evaluate-only", "--policies", "H=10", "--ckpt-dir", str(shipped)]
    before = sorted(p.name for p in shipped.iterdir())
    victim = shipped / "flow-MoH-3to30-seed1.pt"  # a policy this run does not even load
    victim.write_bytes(victim.read_bytes()[:-1] + b"x")
    with pytest.raises(CheckpointError, match="flow-MoH-3to30-seed1.pt is not the file .*changed since it was shipped"):
        tt.main([*run, "--out", str(tmp_path / "tampered")])
    assert sorted(p.name for p in shipped.iterdir()) == before  # no lock, no temporary: the folder is only read
    victim.unlink()
    with pytest.raises(CheckpointError, match=f"{MANIFEST} lists .* but the folder holds"):
        tt.main([*run, "--out", str(tmp_path / "missing")])
    assert not (tmp_path / "tampered").exists() and not (tmp_path / "missing").exists()


def test_the_shipped_checkpoints_are_their_manifests_files_and_hold_the_keys_of_the_24000_step_preset():
    from evidence.page_sources import SHIPPED
    from experiment.checkpoints import check_manifest
    shipped = ROOT / SHIPPED
    manifest = check_manifest(shipped)  # every file present, listed, and of its sha256
    cfg = config.parse_config(["--preset", "24000-steps", "--evaluate-only", "--ckpt-dir", str(shipped), "--out", "x"])
    assert manifest is not None and manifest["seeds"] == cfg.seeds == [0] and manifest["policies"] == cfg.policies
    trainer = training.Trainer(cfg, registry.SPECS)
    for name in cfg.policies:
        _, _, key, path = trainer.key(name, 0)
        policy, _ = load_checkpoint(path, key)  # the key the preset's config gives, or CheckpointError
        assert policy.horizons == tuple(registry.SPECS[name]["horizons"]) and key["train_steps"] == 24_000
    demo = training.Trainer(config.parse_config(["--ckpt-dir", str(shipped), "--out", "x"]), registry.SPECS)
    _, _, key, path = demo.key("H=10", 0)
    with pytest.raises(CheckpointError, match="differs in: train_steps"):  # the 2,000-step demo's key is not theirs
        load_checkpoint(path, key)


def test_the_regime_line_reads_the_committed_learning_curve_and_says_a_short_run_is_a_demo():
    levels = regime.curve_levels()
    lo, hi = levels[2000]
    line = regime.describe(2000)
    assert line.startswith("regime: 2,000 steps a policy, a demo below the claims' 24,000")
    assert f"reach {lo:.0f}–{hi:.0f} % here" in line and "docs/results.md" in line
    assert regime.describe(24000).startswith("regime: 24,000 steps a policy, the recipe the claims are read at")
    assert regime.short(2000).startswith("a demo: 2,000 steps")


def test_a_damaged_learning_curve_file_is_named_on_the_regime_line_not_raised(tmp_path):
    import shutil
    for f in regime.CURVE.glob("lc-*.json"):
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "lc-2000.json").write_text('{"config": ')  # truncated
    line = regime.describe(2000, folder=tmp_path)
    assert line.startswith("regime: 2,000 steps a policy, a demo") and "learning curve cannot be read" in line
    assert "lc-2000.json" in line and regime.sentence(2000, folder=tmp_path) == line[len("regime: "):]


def test_the_pipeline_hands_each_evaluation_over_as_it_comes_in(monkeypatch):
    """So that a run prints each policy's line when it is evaluated, not all of them at the end."""
    trainer = training.Trainer(tt.Config(out="o", ckpt_dir="c", jobs=1), registry.SPECS)
    monkeypatch.setattr(training.Trainer, "_untrained", lambda self, jobs: [])
    seen = []
    _, results, _ = trainer.pipeline([], {("H=10", 0): [(lambda t, x: x * 2, (1,)), (lambda t, x: x * 2, (2,))]},
                                     lambda args, value: seen.append((args, value)))
    assert seen == [((1,), 2), ((2,), 4)] and results == {(1,): 2, (2,): 4}


def tiny_setup(seed=0):
    cfg = tt.Config(out="unused", ckpt_dir="unused", **{**config.QUICK, "train_steps": 5})
    demos = experts.collect_demos("reach", 2) + experts.collect_demos("push", 2)
    obs, chunks = build_dataset(demos, 6)
    pcfg = PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=toy_env.ACT_DIM, horizons=(3, 6), width=16,
                        depth=1, heads=2)
    return cfg, pcfg, obs, chunks, data_stats(obs, chunks)


def test_training_the_same_config_twice_gives_identical_weights():
    cfg, pcfg, obs, chunks, _ = tiny_setup()
    a = training.train_policy(pcfg, obs, chunks, cfg, seed=3, name="a").state_dict()
    b = training.train_policy(pcfg, obs, chunks, cfg, seed=3, name="b").state_dict()
    c = training.train_policy(pcfg, obs, chunks, cfg, seed=4, name="c").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_the_weights_average_is_a_fold_of_every_steps_weights_from_the_start():
    """--ema d returns e_n, e_0 = the initial weights, e_k = d e_(k-1) + (1 - d) w_k; at a constant
    learning rate a run of k steps is the first k steps of a longer one, so w_k comes from runs of k."""
    cfg, pcfg, obs, chunks, _ = tiny_setup()
    cfg.warmup_steps, cfg.min_lr = 0, cfg.lr  # constant: each shorter run is a prefix of the longer
    torch.manual_seed(0)
    e = {k: v.double() for k, v in training.MoHPolicy(pcfg).state_dict().items()}
    for k in range(1, 5):
        cfg.train_steps = k
        w = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="w").state_dict()
        e = {n: 0.9 * e[n] + 0.1 * w[n].double() for n in e}
    cfg.ema = 0.9
    averaged = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="ema").state_dict()
    assert all(torch.allclose(averaged[n].double(), e[n], atol=1e-6) for n in e)
    assert not all(torch.allclose(averaged[n], w[n]) for n in e)  # not the last weights


def test_the_recipes_levers_enter_a_checkpoints_key_only_when_set():
    cfg, pcfg, *_ = tiny_setup()
    assert not {"ema", "tau_dist"} & set(training.train_key(pcfg, cfg, 0))  # older keys stay valid
    cfg.ema, cfg.tau_dist = 0.99, "uniform"
    assert {"ema": 0.99, "tau_dist": "uniform"}.items() <= training.train_key(pcfg, cfg, 0).items()


class KilledAfter(Partial):
    """A partial state saved after every step, and the process 'killed' right after step `at`'s."""

    def __init__(self, path, key, at):
        super().__init__(path, key, every_s=0.0)
        self.at = at

    def save(self, step, *args):
        super().save(step, *args)
        if step == self.at:
            raise KeyboardInterrupt


@settings(max_examples=6)
@given(at=st.integers(1, 9), ema=st.sampled_from([0.0, 0.8]))
def test_a_run_killed_mid_training_goes_on_to_the_weights_of_an_uninterrupted_one(at, ema):
    import tempfile

    cfg, pcfg, obs, chunks, _ = tiny_setup()
    cfg.train_steps, cfg.ema = 10, ema  # kills in the warm-up (QUICK's 2 steps) and in the cosine decay
    key = training.train_key(pcfg, cfg, 0)
    whole = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="whole").state_dict()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.partial"
        with pytest.raises(KeyboardInterrupt):
            training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="killed", partial=KilledAfter(path, key, at))
        assert torch.load(path, weights_only=True)["step"] == at
        resumed = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="resumed",
                                        partial=Partial(path, key, every_s=1e9)).state_dict()
    assert all(torch.equal(whole[k], resumed[k]) for k in whole)


def test_a_partial_state_of_another_config_or_unreadable_is_refused(tmp_path):
    cfg, pcfg, obs, chunks, _ = tiny_setup()
    path = tmp_path / "x.partial"
    with pytest.raises(KeyboardInterrupt):
        training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x",
                              partial=KilledAfter(path, training.train_key(pcfg, cfg, 0), 2))
    with pytest.raises(CheckpointError, match="another config.*seed"):
        training.train_policy(pcfg, obs, chunks, cfg, seed=1, name="x", partial=Partial(path, training.train_key(pcfg, cfg, 1)))
    path.write_bytes(b"half a file")
    with pytest.raises(CheckpointError, match="cannot read partial"):
        Partial(path, training.train_key(pcfg, cfg, 0)).load()
    with pytest.raises(ValueError, match="^partial: .* one process only"):
        training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x", world=training.distributed.World(0, 2),
                              partial=Partial(path, training.train_key(pcfg, cfg, 0)))


def test_the_trainer_goes_on_from_a_killed_policy_and_removes_its_partial_state(tmp_path, monkeypatch, capsys):
    def trainer(folder):
        cfg = tt.Config(out="unused", ckpt_dir=str(folder), **{**config.QUICK, "demos_per_task": 2, "train_steps": 8})
        return training.Trainer(cfg, registry.SPECS)

    whole = trainer(tmp_path / "whole").get("H=10", 0)[0].state_dict()
    with monkeypatch.context() as m:
        m.setattr(training, "Partial", lambda path, key: KilledAfter(path, key, 5))
        with pytest.raises(KeyboardInterrupt):
            trainer(tmp_path / "killed").get("H=10", 0)
    assert [p.name for p in (tmp_path / "killed").iterdir()] == ["flow-H10-seed0.partial"]
    capsys.readouterr()
    policy, cached = trainer(tmp_path / "killed").get("H=10", 0)
    assert "phase=resume run=H=10 seed=0 step=5/8" in capsys.readouterr().out and not cached
    assert [p.name for p in (tmp_path / "killed").iterdir()] == ["flow-H10-seed0.pt"]
    assert all(torch.equal(v, whole[k]) for k, v in policy.state_dict().items())


def test_a_mismatched_checkpoint_is_refused_naming_what_differs(tmp_path):
    cfg, pcfg, obs, chunks, stats = tiny_setup()
    policy = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x")
    path = tmp_path / "x.pt"
    save_checkpoint(path, training.train_key(pcfg, cfg, 0), policy, stats)
    loaded, _ = load_checkpoint(path, training.train_key(pcfg, cfg, 0))
    assert all(torch.equal(v, policy.state_dict()[k]) for k, v in loaded.state_dict().items())
    cfg.train_steps = 7
    with pytest.raises(CheckpointError, match="train_steps"):
        load_checkpoint(path, training.train_key(pcfg, cfg, 0))


def test_a_checkpoint_written_before_a_policy_field_existed_loads_as_its_default(tmp_path):
    cfg, pcfg, obs, chunks, stats = tiny_setup()
    policy = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x")
    old_key = training.train_key(pcfg, cfg, 0)
    del old_key["policy"]["reweight_as"]  # as written before the field was added
    path = tmp_path / "old.pt"
    save_checkpoint(path, old_key, policy, stats)
    loaded, _ = load_checkpoint(path, training.train_key(pcfg, cfg, 0))
    assert all(torch.equal(v, policy.state_dict()[k]) for k, v in loaded.state_dict().items())
    other = PolicyConfig(**{**pcfg.to_dict(), "horizons": (3, 6), "reweight_as": (3, 6)})
    with pytest.raises(CheckpointError, match="policy"):
        load_checkpoint(path, training.train_key(other, cfg, 0))


def test_a_corrupted_checkpoint_is_refused_with_a_clear_message(tmp_path):
    cfg, pcfg, *_ = tiny_setup()
    path = tmp_path / "bad.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        load_checkpoint(path, training.train_key(pcfg, cfg, 0))


def test_an_interrupted_write_leaves_no_file(tmp_path):
    def interrupted(tmp):
        Path(tmp).write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        output_files.atomic_write(tmp_path / "results.json", interrupted)
    assert list(tmp_path.iterdir()) == []


def test_each_training_seed_learns_from_its_own_demonstrations_and_seed_0_from_episodes_0_on():
    cfg = tt.Config(out="unused", ckpt_dir="unused", **{**config.QUICK, "demos_per_task": 2})
    trainer = training.Trainer(cfg, registry.SPECS)
    zero, one = trainer.data(0), trainer.data(1)
    for task in toy_env.TASKS:
        assert [ep.seed for ep in zero.demos[task]] == [ep.seed for ep in experts.collect_demos(task, 2, seed=0)]
        assert all(ep.seed >= data.DEMO_SEED_STRIDE for ep in one.demos[task])
    assert not torch.equal(zero.stats["obs_mean"], one.stats["obs_mean"])
    key0, key1 = (training.train_key(PolicyConfig(obs_dim=1, act_dim=1), cfg, s) for s in (0, 1))
    assert (key0["demo_seed"], key1["demo_seed"]) == (0, data.DEMO_SEED_STRIDE)


def test_chunks_past_the_episode_end_repeat_the_last_action_relative_to_the_start():
    ep = experts.collect_demos("reach", 1)[0]
    obs, chunks = build_dataset([ep], 30)
    T = len(ep.actions)
    assert obs.shape == (T, toy_env.OBS_DIM) and chunks.shape == (T, 30, toy_env.ACT_DIM)
    last = torch.from_numpy(ep.actions[-1] - ep.observations[-1, :2])
    torch.testing.assert_close(chunks[-1], last.expand(30, -1))
    torch.testing.assert_close(chunks[0, 1], torch.from_numpy(ep.actions[1] - ep.observations[0, :2]))
    torch.testing.assert_close(build_dataset([ep], 50)[1][:, :30], chunks)  # longer chunks extend, never shift


def test_every_study_policy_has_a_distinct_checkpoint_name():
    names = [n for n, _ in registry.POLICIES] + list(registry.STUDY_POLICIES)
    cfg = tt.Config(out="o", ckpt_dir="c")
    assert len({training.checkpoint_path(n, cfg, 0) for n in names}) == len(names)
    for study in registry.STUDY_NAMES:
        assert all(registry.SPECS[n]["horizons"] for n, _ in registry.needs(study)), study


def test_a_scale_point_of_another_width_trains_at_full_settings_without_tripping_the_runs_width_guard():
    """The run of `--study scale` keeps width 32 (a --width would be ignored); each point's policy
    config (`training.for_objective`) is that policy's own, with the point's width, not the run's."""
    cfg = tt.Config(study=["scale"], scale_points=["W=16"], train_steps=24_000)  # not quick
    trainer = training.Trainer(cfg, registry.SPECS)
    derived = training.for_objective(cfg, None, registry.SPECS["MoH{10,20,30} @W=16"])
    assert (derived.width, derived.train_steps, derived.study) == (16, 24_000, [])
    assert trainer.cost("MoH{10,20,30} @W=16") == trainer.cost("MoH{10,20,30}") / 2  # half the width
    with pytest.raises(ValueError, match="^--width: the scale study sets the width"):
        tt.Config(study=["scale"], width=16)


def test_an_unknown_flag_is_an_error():
    with pytest.raises(SystemExit):
        tt.parse_config(["--trian-steps", "5"])


def test_quick_overrides_defaults_but_not_explicit_flags():
    cfg = tt.parse_config(["--quick", "--train-steps", "3"])
    assert cfg.train_steps == 3 and cfg.width == config.QUICK["width"]
    assert tt.parse_config([]).width == tt.Config.width


def test_quick_with_a_preset_is_an_error_not_a_full_size_run():
    """The 24,000-step preset used to win over --quick's steps, so a "smoke run" trained for an hour."""
    with pytest.raises(ValueError, match="^--preset: '24000-steps' sets full-size settings .* use one of --quick and --preset"):
        tt.parse_config(["--quick", "--preset", "24000-steps"])
    assert tt.parse_config(["--preset", "24000-steps"]).train_steps == config.PRESETS["24000-steps"]["train_steps"]


def test_the_preset_once_called_plateau_is_refused_by_that_name_with_its_new_one():
    """24,000 steps is the largest compute the learning curve measured, not a plateau it showed."""
    with pytest.raises(ValueError, match="^--preset: 'plateau' is now '24000-steps'"):
        tt.parse_config(["--preset", "plateau"])


def test_every_study_runs_in_quick_mode_and_writes_its_table(all_studies_run):
    tmp_path = all_studies_run  # `--quick --study all scale`, scale points W=128 and W=128 at 2x steps
    res = json.loads((tmp_path / "results.json").read_text())
    md = (tmp_path / "results.md").read_text()
    assert set(res["studies"]) == set(registry.STUDY_NAMES)  # "all": the paper's nine, and scale named beside it
    for name in res["studies"]:
        assert f"### Study `{name}`" in md, name
    assert md == study_tables.markdown(res), "a study run's page is what its results.json makes"
    dynamic = res["studies"]["dynamic"]["runs"]
    assert {r["n_exec"] for r in dynamic if r["execution"] == "fixed"} == {5, 10, 15}
    assert all(r["throughput"] == r["n_exec"] for r in dynamic if r["execution"] == "fixed")
    steps = res["studies"]["thresholds"]["steps"]
    assert steps and all(5 <= s["k_exec"] <= 18 and s["threshold"] >= 0 for s in steps)
    assert len(res["studies"]["l1-error"]["rows"]) == 6
    ate = res["studies"]["ate"]["runs"]
    assert [r["name"] for r in ate] == ["baseline H=30", "baseline H=30 + ATE", "MoH{3..30}", "MoH{3..30} + ATE"]
    assert all(r["throughput"] == 1.0 for r in ate if r["execution"] == "ate")
    assert [r["name"] for r in res["studies"]["regression"]["runs"]] == ["pi_reg H=10", "pi_reg H=30", "pi_reg MoH{3..30}"]
    assert len(list(tmp_path.glob("checkpoints/regression-*.pt"))) == 3
    for study in ("ablations", "density", "max-horizon"):
        runs = res["studies"][study]["runs"]
        assert len(runs) == 6 and all(r["execution"] == "fixed" for r in runs), study
    assert res["studies"]["ablations"]["runs"][1]["horizons"] == [30] * 10
    assert [r["horizons"][-1] for r in res["studies"]["max-horizon"]["runs"]] == [10, 10, 30, 30, 50, 50]
    assert [len(r["horizons"]) for r in res["studies"]["density"]["runs"]] == [1, 3, 6, 10, 15, 30]
    gate = res["studies"]["gate-weights"]["rows"]
    assert len(gate) == 2 * len(toy_env.TASKS) and all(sum(r["weights_pct"]) == pytest.approx(100) for r in gate)
    for fig in ("dynamic", "thresholds", "gate_weights", "scale"):
        assert (tmp_path / f"fig_study_{fig}.png").exists(), fig
    scale = res["studies"]["scale"]
    assert {r["name"] for r in scale["runs"] if r["point"] == "W=128"} == {
        "H=10 at W=128", "H=20 at W=128", "H=30 at W=128", "MoH{10,20,30} at W=128",
        "MoH{10,20,30} mean fusion at W=128"}
    assert [g["point"] for g in scale["gate"]] == scale["points"] == ["W=128", "W=128, 2x steps"]
    assert {r["point"] for r in scale["runs"]} == set(scale["points"])
    assert all(sum(g["weights_pct"]) == pytest.approx(100, abs=0.1) for g in scale["gate"])
    pairs = {(c["a"], c["b"]) for c in scale["comparisons"]}
    assert {("H=10 at W=128, 2x steps", "H=10 at W=128"),
            ("MoH{10,20,30} at W=128", "MoH{10,20,30} mean fusion at W=128")} <= pairs
    assert registry.SPECS["H=10 @W=128, 2x steps"] == {"horizons": (10,), "width": 128, "steps_factor": 2}
    assert (tmp_path / "checkpoints" / "flow-H10-@W128--2x-steps-seed0.pt").exists()
    decided = tt.claims.study_claims(res["studies"])  # C5-C9 read off the studies' own results
    assert set(decided) == {"C5", "C6", "C7", "C8", "C9"}
    assert all(row["verdict"] in tt.claims.paired.VERDICTS for cid, row in decided.items() if cid != "C9")
    # one of C9's five points (quick; twice the steps is the plateau check beside them): no verdict yet
    assert decided["C9"]["verdict"] == "interim" and decided["C9"]["ours"].count(" [") == 1
    assert decided["C9"]["ours"].startswith("interim: 1 of 5 points have their planned seeds")


def test_an_unknown_study_is_a_one_line_error_from_the_command_line_itself():
    """End to end, as a user meets it: the process exits 2 with one line and no traceback (the
    other flags' errors are checked in-process below, through the same path)."""
    proc = subprocess.run([sys.executable, "train_toy.py", "--study", "nope"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 2 and "--study" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, message", [
    (["--train-steps", "-1"], "--train-steps"),
    (["--objective", "ppo"], "--objective"),
    (["--seeds", "1", "1"], "--seeds"),
    (["--dynamic-n", "40"], "--dynamic-n: expected at most 30"),
    (["--dynamic-m", "11"], "--dynamic-m: expected at most 10"),
    (["--n-exec", "11"], "--n-exec: expected at most 10"),
    (["--eval-seed", "-1"], "--eval-seed: expected an integer >= 0"),
    (["--weight-decay", "-0.1"], "--weight-decay: expected a finite number >= 0"),
    (["--warmup-steps", "-1"], "--warmup-steps: expected an integer >= 0"),
    (["--lr", "0.1", "--min-lr", "0.2"], "--min-lr: expected at most --lr=0.1"),
    (["--lr", "inf"], "--lr: expected a finite number > 0"),
    (["--lr", "nan"], "--lr: expected a finite number > 0"),
    (["--dynamic-r", "1.1", "inf"], "--dynamic-r: expected finite numbers > 0"),
    (["--representation", "velocities"], "--representation: expected one of"),
    (["--ema", "1"], "--ema: expected a decay in [0, 1)"),
    (["--ema", "nan"], "--ema: expected a decay in [0, 1)"),
    (["--tau-dist", "normal"], "--tau-dist: expected one of ('beta', 'uniform')"),
    (["--policies", "H=10", "H=7"], "--policies: expected distinct names"),
    (["--eval-seed", "0"], "--eval-seed: episodes 0..99 overlap the demonstrations of training seed 0"),
    (["--seeds", "0", "2", "--eval-seed", "2000100"], "overlap the demonstrations of training seed 2"),
])
def test_every_flag_is_checked_before_any_work_with_one_line(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        tt.main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists(), "nothing may be written before the flags are checked"


@pytest.mark.parametrize("args, message", [
    (["--quick", "--jobs", "2"], "--jobs: under torchrun every rank trains and evaluates its share"),
    (["--quick", "--jobs=1"], "--jobs: under torchrun"),
    (["--quick", "--study", "ate"], "--study: a study runs in one process, not under torchrun"),
])
def test_under_torchrun_a_flag_the_ranks_would_ignore_is_refused_before_any_work(args, message, tmp_path, capsys,
                                                                                   monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")  # what torchrun sets; refused before the process group is joined
    with pytest.raises(SystemExit) as stop:
        tt.main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
    monkeypatch.setenv("WORLD_SIZE", "1")  # in one process the same flags are fine
    assert tt.parse_config(["--quick", "--jobs", "2"]).jobs == 2


def test_an_unwritable_output_folder_fails_at_once_with_one_line(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out in (a_file, tmp_path / ("x" * 300), Path("/proc/no-such-folder")):
        with pytest.raises(SystemExit) as stop:
            tt.main(["--quick", "--out", str(out)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and err.startswith("error: cannot write to ") and err.count("\n") == 1, err


def test_a_result_set_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    with output_files.ResultSet(tmp_path) as files:
        output_files.write_text(files.path("results.md"), "old")
        output_files.write_text(files.path("results.json"), "old")
    with pytest.raises(RuntimeError):  # a failure while the new set is written: the old set stays
        with output_files.ResultSet(tmp_path) as files:
            output_files.write_text(files.path("results.md"), "new")
            raise RuntimeError
    assert sorted(p.name for p in tmp_path.iterdir()) == [".result-set", "results.json", "results.md"]
    assert (tmp_path / "results.md").read_text() == "old"
    real_replace = os.replace

    def interrupted_replace(src, dst):  # Ctrl-C arrives while the set is being renamed into place
        os.kill(os.getpid(), signal.SIGINT)
        real_replace(src, dst)

    # Python's own Ctrl-C handler, whatever this process inherited (a background job ignores SIGINT)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with output_files.ResultSet(tmp_path) as files:
                output_files.write_text(files.path("results.md"), "new")
                output_files.write_text(files.path("results.json"), "new")
                monkeypatch.setattr(os, "replace", interrupted_replace)
    finally:
        monkeypatch.undo()
        signal.signal(signal.SIGINT, previous)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"results.md": "new", "results.json": "new",
                                                                   ".result-set": "results.json\nresults.md\n"}


@pytest.mark.parametrize("damage", ["extra tensor", "missing statistics", "wrong shape"])
def test_a_checkpoint_whose_key_matches_but_tensors_do_not_is_refused(tmp_path, damage):
    cfg, pcfg, obs, chunks, stats = tiny_setup()
    policy = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x")
    key = training.train_key(pcfg, cfg, 0)
    path = tmp_path / "x.pt"
    save_checkpoint(path, key, policy, stats)
    ckpt = torch.load(path, weights_only=True)
    if damage == "extra tensor":
        ckpt["state_dict"]["old.weight"] = torch.zeros(2)
    elif damage == "missing statistics":
        del ckpt["stats"]
    else:
        ckpt["state_dict"]["pos"] = torch.zeros(1, 1)
    torch.save(ckpt, path)
    with pytest.raises(CheckpointError, match="cannot read checkpoint .*delete it to retrain"):
        load_checkpoint(path, key)


def test_increments_decode_to_the_chunk_start_relative_positions():
    demos = experts.collect_demos("push-park", 2)
    _, positions = build_dataset(demos, 12, "positions")
    _, increments = build_dataset(demos, 12, "increments")
    torch.testing.assert_close(increments[:, 0], positions[:, 0])  # step 1 is relative to the agent
    torch.testing.assert_close(increments[:, 1:], positions[:, 1:] - positions[:, :-1])
    from experiment.data import decode
    torch.testing.assert_close(decode(increments, "increments"), positions, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="representation"):
        build_dataset(demos, 12, "velocities")


def test_per_index_statistics_normalize_each_chunk_step_on_its_own():
    obs, chunks = build_dataset(experts.collect_demos("reach", 3), 8, "positions")
    pooled, per_index = data_stats(obs, chunks), data_stats(obs, chunks, per_index=True)
    assert pooled["act_mean"].shape == (2,) and per_index["act_mean"].shape == (8, 2)
    normalized = (chunks - per_index["act_mean"]) / per_index["act_std"]
    torch.testing.assert_close(normalized.mean(0), torch.zeros(8, 2), atol=1e-5, rtol=0)


def test_a_checkpoint_written_before_the_representation_options_loads_as_positions(tmp_path):
    cfg, pcfg, obs, chunks, stats = tiny_setup()
    policy = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="x")
    key = training.train_key(pcfg, cfg, 0)
    old = {k: v for k, v in key.items() if k not in ("representation", "per_index_norm")}
    save_checkpoint(tmp_path / "old.pt", old, policy, stats)
    assert load_checkpoint(tmp_path / "old.pt", key) is not None
    cfg.representation = "increments"
    with pytest.raises(CheckpointError, match="representation"):
        load_checkpoint(tmp_path / "old.pt", training.train_key(pcfg, cfg, 0))


def _study_runs(rates: dict[str, float], task: str = "push-park", seeds=(0, 1, 2, 3), E: int = 200) -> list[dict]:
    """Fixed-execution runs whose outcomes on `task` succeed on the first rate * E episodes, every seed alike."""
    return [{"name": name, "execution": "fixed", "seed": s, "outcomes": {task: [int(e < rate * E) for e in range(E)]}}
            for name, rate in rates.items() for s in seeds]


def test_study_claims_read_each_interval_against_the_claim_and_the_margin():
    order = {"+MoH (full)": 1.0, "+MoH without L_bal": 0.75, "+MoH, average fusion": 0.5,
             "+loss reweighting, no MoH": 0.25, "+MoH, 10 identical horizons (all 30)": 0.1, "baseline H=30": 0.1}
    studies = {
        "ablations": {"runs": _study_runs(order)},
        "ate": {"runs": _study_runs({"baseline H=30 + ATE": 0.2, "baseline H=30": 0.6})},
        "l1-error": {"rows": [{"name": "H=10", "split": "held-out", "l1_cm": {"a": [2.0, 2.1, 2.2]}},
                              {"name": "H=30", "split": "held-out", "l1_cm": {"a": [3.0, 3.2, 3.1]}}]},
        "regression": {"runs": _study_runs({"pi_reg MoH{3..30}": 0.9, "pi_reg H=10": 0.9, "pi_reg H=30": 0.4})},
    }
    rows = tt.claims.study_claims(studies)
    assert rows["C5"]["verdict"] == "held"  # each adjacent pair in the paper's order, and identical ≈ baseline
    assert rows["C6"]["verdict"] == "held" and rows["C7"]["verdict"] == "held"
    assert rows["C8"]["verdict"] == "level"  # above H=30, level with H=10: at least level with both
    assert "+1.00 cm" in rows["C7"]["ours"]
    studies["ablations"]["runs"] = _study_runs({**order, "+MoH, average fusion": 0.8})  # above no L_bal
    studies["regression"]["runs"] = _study_runs({"pi_reg MoH{3..30}": 0.3, "pi_reg H=10": 0.9, "pi_reg H=30": 0.4})
    rows = tt.claims.study_claims(studies)
    assert rows["C5"]["verdict"] == "not held" and rows["C8"]["verdict"] == "not held"
    assert "(not held)" in rows["C5"]["ours"] and "(held)" in rows["C5"]["ours"]
