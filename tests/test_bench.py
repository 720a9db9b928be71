"""The benchmark runs (tiny repeats) and its padded and pad-free paths agree; no timing is
asserted here (timings belong in the benchmark's own output, see README, Performance)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_moh  # noqa: E402


def test_benchmark_runs_and_padded_equals_pad_free(capsys):
    res = bench_moh.main(["--rounds", "1", "--env-seconds", "0.05", "--json"])
    assert res["token_ratio_moh3"] == 2.0 and res["token_ratio_moh10"] == 5.5
    assert res["max_abs_diff_padded_packed"] < 1e-5
    for key in ("train_ms_single", "train_ms_moh3_padded", "train_ms_moh3_packed", "train_ms_moh10_padded",
                "train_ms_moh10_packed", "infer_ms_b1_single", "infer_ms_b1_moh10", "env_steps_per_s"):
        assert res[key] > 0, key
    for key in ("train_cost_over_token_ratio_moh3", "train_cost_over_token_ratio_moh10", "latency_ratio_b1_moh10",
                "latency_ratio_b1_moh10_reg"):
        assert res[key] > 0 and res[f"{key}_iqr"] >= 0, key
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("{") and '"env_steps_per_s"' in last


def test_the_shared_first_block_lever_predicts_what_the_padded_path_does():
    import torch
    import latency_levers
    import toy_env

    gen = torch.Generator().manual_seed(5)
    obs, noise = torch.randn(3, toy_env.OBS_DIM, generator=gen), torch.randn(3, 30, toy_env.ACT_DIM, generator=gen)
    for objective, kw in (("flow", {"noise": noise}), ("regression", {})):
        padded = bench_moh.make_policy(bench_moh.MOH10, objective, execution="padded").eval()
        shared = latency_levers.shared_first_block(bench_moh.make_policy(bench_moh.MOH10, objective))
        assert latency_levers.max_diff(padded.predict(obs, **kw), shared.predict(obs, **kw)) < 1e-5, objective


def test_the_mutation_report_keeps_a_pipe_in_the_code_inside_its_table_cell():
    import mutate

    line = "keep = (n_act > 1)  # I: intervals with |H_i| > 1"
    m = mutate.Mutant("moh.py", 7, line, "drop '>'", "")
    md = mutate.report([m], ["survived"], 1.0, ["moh.py"])
    row = next(r for r in md.splitlines() if r.startswith("| `moh.py:7`"))
    cells = [c for c in row.replace("\\|", "").split("|")][1:-1]  # the escaped pipes stay in their cell
    assert len(cells) == 4 and "\\|H_i\\|" in row and "unexplained" in cells[3]
