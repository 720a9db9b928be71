"""Spec of `toy_env.py` and `experts.py`, the stand-in for the paper's LIBERO suites (section "Simulation
Experiments"): tasks from short to long, scripted experts, gymnasium conventions, robustness."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import experts
import toy_env as te

edge_or_random = st.one_of(st.floats(-1e6, 1e6, allow_nan=False), st.sampled_from([-1.0, 1.0]))


def test_tasks_run_from_shortest_to_longest_and_the_longest_is_three_times_the_shortest():
    lengths = [np.mean([len(e.actions) for e in experts.collect_demos(t, 20)]) for t in te.TASKS]
    assert len(te.TASKS) >= 4 and lengths == sorted(lengths), lengths
    assert lengths[-1] >= 3 * lengths[0], lengths


@pytest.mark.parametrize("task", te.TASKS)
def test_scripted_expert_succeeds_on_at_least_95_percent_of_seeds(task):
    assert experts.expert_success_rate(task, 100, seed=1000) >= 0.95


@pytest.mark.parametrize("task", te.TASKS)
def test_same_seed_gives_bit_identical_demonstrations(task):
    a, b = experts.collect_demos(task, 3, seed=5), experts.collect_demos(task, 3, seed=5)
    for x, y in zip(a, b):
        assert x.seed == y.seed
        assert np.array_equal(x.observations, y.observations) and np.array_equal(x.actions, y.actions)
    assert not np.array_equal(a[0].actions[:5], a[1].actions[:5])


def test_detour_demonstrations_pass_the_obstacle_on_both_sides():
    sides = []
    for ep in experts.collect_demos("detour", 40):
        offset = ep.observations[:, 8:10]  # the obstacle relative to the agent
        at_obstacle = np.argmin(np.abs(offset[:, 1]))
        sides.append(offset[at_obstacle, 0] < 0)
    assert 0.25 < np.mean(sides) < 0.75, "the expert should choose left and right about equally"


def test_fork_routes_coincide_up_to_the_junction_then_split_to_both_sides():
    sides = []
    for ep in experts.collect_demos("fork", 40):
        x = (ep.observations[:, 0] + 1) * te.SIZE / 2
        assert np.abs(x[:15] - x[0]).max() < 3.0, "the first 15 steps should not depend on the side"
        assert abs(x[-1] - x[0]) > te.FORK_ARM / 2
        sides.append(x[-1] > x[0])
    assert 0.25 < np.mean(sides) < 0.75


def test_fork_side_is_shown_only_by_the_small_cue():
    env = te.make("fork")
    by_side = {}
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        by_side[env.side] = obs
        cue = (obs[6:8] - obs[8:10]) * te.SIZE  # the goal slot minus the aux (junction) slot, cm
        assert cue.tolist() == pytest.approx([env.side * te.CUE_SHIFT, 0.0], abs=1e-4)
    assert set(by_side) == {-1.0, 1.0}


def test_fork_entering_the_wrong_branch_ends_the_episode_as_a_failure():
    env = te.make("fork")
    env.reset(seed=0)
    wrong = 2 * env.aux - env.goal
    for _ in range(te.MAX_STEPS["fork"]):
        target = np.array([env.aux[0], env.aux[1]]) if env.state()["agent"][1] < env.aux[1] - 5 else wrong
        _, reward, terminated, truncated, info = env.step(target / (te.SIZE / 2) - 1.0)
        if terminated or truncated:
            break
    assert terminated and not truncated and reward == 0.0 and not info["is_success"] and info["failed"]


@pytest.mark.parametrize("task", ["reach", "detour"])
@pytest.mark.parametrize("offset, success", [(0.5, True), (1.0, False)])
def test_reach_and_detour_count_only_a_stop_within_the_fine_tolerance(task, offset, success):
    env = te.make(task)
    env.reset(seed=0)
    env.agent.position = tuple(env.goal + np.array([offset, 0.0]))
    env.agent.velocity = (0.0, 0.0)
    assert te.FINE_TOL < 1.0 and env._info()["is_success"] is success


@pytest.mark.parametrize("task", te.TASKS)
def test_episode_pairs_each_observation_with_the_action_that_answered_it(task):
    ep = experts.collect_demos(task, 1, seed=3)[0]
    obs0, _ = te.make(task).reset(seed=ep.seed)
    assert np.array_equal(ep.observations[0], obs0)
    assert ep.observations.shape == (len(ep.actions), te.OBS_DIM) and ep.actions.shape[1] == te.ACT_DIM
    assert ep.observations.dtype == np.float32 and ep.actions.dtype == np.float32


@pytest.mark.parametrize("task", te.TASKS)
def test_environment_passes_gymnasiums_checker(task):
    env = te.make(task)
    check_env(env, skip_render_check=True)
    assert env.metadata["render_fps"] == 10 and "rgb_array" in env.metadata["render_modes"]


@pytest.mark.parametrize("task", te.TASKS)
def test_observations_stay_in_the_space_and_task_id_is_one_hot(task):
    env = te.make(task)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs[10:].tolist() == np.eye(len(te.TASKS))[te.TASKS.index(task)].tolist()


@pytest.mark.parametrize("bad", [[np.nan, 1.0], [1.0, np.inf], [1.0], [[1.0, 2.0]]])
def test_non_finite_or_misshapen_actions_raise_value_error(bad):
    env = te.make("push")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(bad))


def test_actions_outside_the_box_are_clipped():
    a, b = te.make("reach"), te.make("reach")
    a.reset(seed=0), b.reset(seed=0)
    assert np.array_equal(a.step([1e6, -5.0])[0], b.step([1.0, -1.0])[0])


@settings(max_examples=15)
@given(st.sampled_from(te.TASKS), st.lists(st.tuples(edge_or_random, edge_or_random), min_size=1, max_size=60))
def test_random_and_extreme_actions_keep_bodies_finite_and_inside_the_walls(task, actions):
    env = te.make(task)
    env.reset(seed=0)
    for action in actions:
        obs, *_ = env.step(np.array(action))
        assert np.isfinite(obs).all() and env.observation_space.contains(obs)
        s = env.state()
        for name, r in (("agent", te.AGENT_R), ("block", te.BLOCK_HALF)):
            assert (s[name] >= r).all() and (s[name] <= te.SIZE - r).all(), (name, s[name])


def test_render_draws_an_image():
    env = te.make("push-park", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8 and len(np.unique(img.reshape(-1, 3), axis=0)) >= 4


def test_bad_task_and_arguments_raise_value_error():
    with pytest.raises(ValueError, match="task"):
        te.make("fly")
    with pytest.raises(ValueError, match="render_mode"):
        te.make("reach", render_mode="human")
    with pytest.raises(ValueError, match="n_episodes"):
        experts.collect_demos("reach", 0)
