"""Spec of benchmarks/pointmaze.py: the toy's run on gymnasium-robotics' PointMaze (the optional
extra of requirements-maze.txt, which .ci/run installs)."""

import json
import pickle
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics", reason="the optional extra: pip install -r requirements-maze.txt")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import pointmaze as pm  # noqa: E402

UMAZE = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]


@pytest.mark.parametrize("env_id", pm.MAZES)
def test_waypoint_expert_succeeds_on_at_least_95_percent_of_every_maze(env_id):
    suite = pm.MazeSuite(env_id)
    assert suite.expert_success_rate(suite.name, 20, seed=1000) >= 0.95


def test_breadth_first_distances_follow_the_corridor_of_the_u():
    dist = pm._distances(UMAZE, (3, 1))  # from the end of the U's lower arm
    assert dist == {(3, 1): 0, (3, 2): 1, (3, 3): 2, (2, 3): 3, (1, 3): 4, (1, 2): 5, (1, 1): 6}


def test_expert_waypoint_is_the_next_cell_centre_on_the_route_then_the_goal():
    suite = pm.MazeSuite()
    env = suite.make(suite.name)
    env.reset(seed=0)
    expert = pm.WaypointExpert(np.random.default_rng(0))
    expert.route_to(env)
    for cell, d in expert.dist.items():
        xy = env.maze.cell_rowcol_to_xy(np.array(cell))
        wp = expert.waypoint(env, xy)
        if d == 0:
            assert np.allclose(wp, env.last["desired_goal"])
        else:
            centre = env.maze.cell_rowcol_to_xy(np.array(env.cell(wp)))
            assert expert.dist[env.cell(wp)] == d - 1 and np.allclose(wp, centre)


def test_observation_is_position_velocity_and_goal_flattened():
    env = pm.MazeSuite().make("UMaze")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (pm.OBS_DIM,) and obs.dtype == np.float32
    assert np.allclose(obs[:4], env.last["observation"]) and np.allclose(obs[4:], env.last["desired_goal"])
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0.0]))


def test_episode_ends_on_success_and_reports_it():
    suite = pm.MazeSuite()
    episode, success = suite.run_expert(5)
    env = suite.make(suite.name)
    env.reset(seed=5)
    for action in episode.actions:
        _, reward, terminated, truncated, info = env.step(action)
    assert success and terminated and not truncated and info["is_success"] and reward == 1.0


def test_custom_maze_map_runs_and_bad_maps_raise_value_error(tmp_path):
    corridor = [[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 1]]
    suite = pm.MazeSuite(maze_map=corridor)
    assert suite.name.startswith("UMaze-custom-") and suite.expert_success_rate(suite.name, 5) == 1.0
    big = [[1] * 60] + [[1] + [0] * 58 + [1] for _ in range(58)] + [[1] * 60]
    for bad, why in [([[1, 1], [1, 1]], "rows"), ([[1, 1, 1], [1, 0, 0], [1, 1, 1]], "border"),
                     ([[1, 1, 1], [1, 2, 1], [1, 1, 1]], "cells"), ([[1, 1, 1], [1, 0, 1], [1, 1, 1]], "2 free"),
                     ([[1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [1, 1, 1, 1, 1]], "reachable"), (big, "at most")]:
        with pytest.raises(ValueError, match=f"maze_map: .*{why}"):
            pm.MazeSuite(maze_map=bad)
    with pytest.raises(ValueError, match="env"):
        pm.MazeSuite("CartPole-v1")
    path = tmp_path / "maze.json"
    path.write_text("[[1, 1], [1")
    with pytest.raises(SystemExit) as e:
        pm.main(["--maze-map", str(path), "--expert-only"])
    assert e.value.code == 2


def test_a_marked_maze_map_needs_a_goal_cell_and_a_reset_cell_as_gymnasium_robotics_draws_them():
    """With any 'g', 'r' or 'c' cell, gymnasium-robotics draws goals and resets from the marked cells
    only; a map of 'r' cells alone (or 'g' alone, even beside plain cells) used to end in its assert."""
    row = lambda *cells: [1, *cells, 1]  # noqa: E731
    wall = [1] * 5
    for cells, role in ((("r", "r", "r"), "goal"), (("g", 0, 0), "reset"), ((0, "r", 0), "goal")):
        with pytest.raises(ValueError, match=f"^maze_map: a map with .* cells needs a {role} cell too"):
            pm.check_maze_map([wall, row(*cells), wall])
    for cells in (("g", 0, "r"), ("c", 0, 0), (0, 0, 0)):
        assert pm.check_maze_map([wall, row(*cells), wall])


def test_studies_are_refused_on_a_maze_before_any_work(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        pm.main(["--study", "ablations", "--quick", "--out", str(tmp_path / "run")])
    assert e.value.code == 2 and "toy's tasks only" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_expert_only_prints_its_success_rate_as_the_last_line(capsys):
    rate = pm.main(["--env", "PointMaze_UMaze-v3", "--expert-only", "--episodes", "4"])
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"expert_success={rate:.2f} out_of_steps=0"
    assert rate >= 0.75


def test_expert_only_honours_the_episode_seeds_and_refuses_training_flags(capsys):
    pm.main(["--expert-only", "--episodes", "3", "--eval-seed", "7", "--max-steps", "5"])
    assert capsys.readouterr().out.strip().endswith("expert_success=0.00 out_of_steps=3")
    for args, message in ((["--expert-only", "--train-steps", "5"], "--expert-only: runs the expert alone"),
                          (["--episodes", "5", "--quick"], "--episodes: counts --expert-only's episodes")):
        with pytest.raises(SystemExit) as e:
            pm.main(args)
        err = capsys.readouterr().err
        assert e.value.code == 2 and message in err and err.count("\n") == 1, err


@pytest.mark.parametrize("env_id", ["PointMaze_Large_Diverse_G-v3", "PointMaze_Medium_Diverse_GR-v3"])
def test_the_diverse_mazes_goal_and_reset_cells_are_free_for_the_expert_and_the_picture(env_id):
    suite = pm.MazeSuite(env_id)
    assert suite.expert_success_rate(suite.name, 30, seed=100_000) >= 0.99
    env = suite.make(suite.name, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (len(env.maze.maze_map) * pm.PX, len(env.maze.maze_map[0]) * pm.PX, 3)


def test_a_custom_layouts_step_limit_follows_from_its_longest_route_and_names_it():
    snake = [[1] * 11] + [[1] + ([0] * 9 if r % 4 in (0, 2) else ([1] * 8 + [0] if r % 4 == 1 else [0] + [1] * 8))
                          + [1] for r in range(9)] + [[1] * 11]
    suite = pm.MazeSuite(maze_map=snake)
    longest = max(max(pm._distances(snake, c).values()) for c in pm._distances(snake, (1, 1)))
    assert suite.max_steps == max(300, 50 * longest) > 300
    assert suite.expert_success_rate(suite.name, 5, seed=100_000) == 1.0
    assert pm.MazeSuite(maze_map=UMAZE).max_steps == 300  # UMaze's own layout: its registered limit
    other = pm.MazeSuite(maze_map=[row[::-1] for row in UMAZE])
    assert other.name != pm.MazeSuite(maze_map=UMAZE).name, "two layouts are two tasks"


def test_a_step_limit_too_short_for_the_expert_is_one_line_saying_so(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        pm.main_cli(["--max-steps", "5", "--quick", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert e.value.code == 1 and "ran out of steps" in err and err.count("\n") == 1, err


def test_render_draws_walls_goal_and_agent():
    env = pm.MazeSuite().make("UMaze", render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded):
        env.render()
    env.reset(seed=0)
    colours = {tuple(c) for c in env.render().reshape(-1, 3)}
    assert {(90, 90, 90), (245, 245, 245), (150, 220, 150), (60, 90, 200)} <= colours


def test_quick_run_writes_the_toys_outputs_for_a_maze(tmp_path):
    out = tmp_path / "run"
    pm.main(["--env", "PointMaze_UMaze-v3", "--max-steps", "40", "--quick", "--jobs", "1", "--out", str(out)])
    res = json.loads((out / "results.json").read_text())
    assert res["suite"] == "UMaze" and res["tasks"] == ["UMaze"] and res["expert_success"]["UMaze"] >= 0
    assert res["suite_key"]["max_steps"] == 40 and set(res["expert_out_of_steps"]) == {"UMaze"}
    assert all(set(r["out_of_steps"]) == {"UMaze"} for r in res["runs"])
    assert res["actions"] == "the env's actions as they are" and "the env's actions" in (out / "results.md").read_text()
    names = {r["name"] for r in res["runs"]}
    assert {"H=10", "H=20", "H=30", "MoH{10,20,30}", "MoH{3..30}"} <= names
    assert any(r["execution"] == "dynamic" for r in res["runs"])
    assert all(len(r["outcomes"]["UMaze"]) == r["episodes_per_task"] for r in res["runs"])
    assert {c["task"] for c in res["comparisons"]} == {"UMaze", "average"}
    for name in ("results.md", "fig_horizons.png", "fig_tasks.png", "rollouts.gif"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "claims.md").exists()  # the paper's claims name the toy's tasks


def test_suite_survives_pickling_as_a_spawned_worker_receives_it():
    suite = pm.MazeSuite("PointMaze_Medium-v3", max_steps=50)
    copy = pickle.loads(pickle.dumps(suite))
    assert copy.key() == suite.key() and copy.tasks == suite.tasks
    assert np.array_equal(copy.run_expert(3)[0].actions, suite.run_expert(3)[0].actions)
