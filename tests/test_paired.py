"""Spec of `paired.py`: paired differences of two policies on the same episodes and their 95%
intervals, against a slow loop reference, on cases with a known answer, and by simulation
(the interval covers a known true difference at least 95% of the time)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import paired


def slow_paired_difference(a, b):
    """The module's estimator written with loops over seeds and episodes."""
    S, E = len(a), len(a[0])
    d = [[sum(a[s][e][t] - b[s][e][t] for t in range(len(a[s][e]))) / len(a[s][e]) for e in range(E)]
         for s in range(S)]
    mean = sum(map(sum, d)) / (S * E)
    per_episode = [sum(d[s][e] for s in range(S)) / S for e in range(E)]
    parts = [(sum((x - mean) ** 2 for x in per_episode) / (E - 1) / E, E - 1)]
    if S > 1:
        per_seed = [sum(row) / E for row in d]
        parts.append((sum((x - mean) ** 2 for x in per_seed) / (S - 1) / S, S - 1))
    var = sum(v for v, _ in parts)
    if var > 0:
        df = var * var / sum(v * v / k for v, k in parts if v > 0)
        half = paired.t_quantile(0.975, df) * math.sqrt(var)
    else:
        half = 3 / (S * E * len(a[0][0]))
    return mean, (max(-1, mean - half), min(1, mean + half))


@st.composite
def outcome_pairs(draw):
    """Two policies' 0/1 outcomes on the same (seeds, episodes, tasks)."""
    S, E, T = draw(st.integers(1, 4)), draw(st.integers(2, 12)), draw(st.integers(1, 3))
    cells = st.lists(st.integers(0, 1), min_size=S * E * T, max_size=S * E * T)
    a, b = (np.array(draw(cells)).reshape(S, E, T) for _ in range(2))
    return a, b


@pytest.mark.parametrize("df, expected", [(1, 12.7062), (2, 4.3027), (3, 3.1824), (10, 2.2281),
                                          (30, 2.0423), (math.inf, 1.95996)])
def test_t_quantile_matches_the_tables(df, expected):
    assert paired.t_quantile(0.975, df) == pytest.approx(expected, abs=2e-4)


@given(outcome_pairs())
def test_the_estimator_equals_its_loop_reference(pair):
    a, b = pair
    mean, (lo, hi) = paired.paired_difference(a, b)
    ref_mean, (ref_lo, ref_hi) = slow_paired_difference(a.tolist(), b.tolist())
    assert mean == pytest.approx(ref_mean, abs=1e-12)
    assert (lo, hi) == pytest.approx((ref_lo, ref_hi), abs=1e-9)


@given(outcome_pairs())
def test_swapping_the_policies_negates_the_difference_and_its_interval(pair):
    a, b = pair
    mean, (lo, hi) = paired.paired_difference(a, b)
    back, (blo, bhi) = paired.paired_difference(b, a)
    assert back == pytest.approx(-mean) and (blo, bhi) == pytest.approx((-hi, -lo))
    assert -1 <= lo <= mean <= hi <= 1


def test_identical_policies_differ_by_zero_within_the_rule_of_three():
    a = np.random.default_rng(0).integers(0, 2, (3, 50, 4))
    assert paired.paired_difference(a, a) == (0.0, (-3 / 600, 3 / 600))


def test_a_policy_that_always_wins_differs_by_one_and_the_interval_stays_in_range():
    assert paired.paired_difference(np.ones((2, 10)), np.zeros((2, 10))) == (1.0, (1.0 - 3 / 20, 1.0))
    mean, (lo, hi) = paired.paired_difference([1, 0, 0], [0, 0, 1])
    assert mean == 0 and (lo, hi) == (-1.0, 1.0), "t * sd exceeds 1 here: clipped to the possible range"


def test_one_seed_gives_the_paired_t_interval_over_episodes():
    # d = 1, 0, 0, 1: mean 1/2, variance 1/3, so the half-width is t(0.975, 3) * sqrt(1/12)
    mean, (lo, hi) = paired.paired_difference([1, 1, 0, 1], [0, 1, 0, 0])
    assert mean == 0.5 and mean - lo == pytest.approx(3.18245 * math.sqrt(1 / 12), abs=1e-4) and hi == 1.0


def test_several_seeds_add_the_seed_spread_to_the_interval():
    # every episode's difference is the same within a seed, but the seeds disagree
    a = np.array([[1] * 20, [1] * 20, [0] * 20])
    b = np.zeros((3, 20))
    mean, (lo, hi) = paired.paired_difference(a, b)
    assert mean == pytest.approx(2 / 3) and lo < 0 < hi, "three seeds that disagree cannot decide"
    assert paired.paired_difference(a[:1], b[:1]) == (1.0, (1 - 3 / 20, 1.0))


def test_the_interval_covers_the_true_difference_at_least_95_percent_of_the_time():
    rng = np.random.default_rng(1)
    S, E, delta, covered, reps = 3, 60, 0.05, 0, 300
    for _ in range(reps):
        base = rng.uniform(0.2, 0.8, E)  # each episode's difficulty, shared by both policies
        seed_effect = rng.normal(0.0, 0.04, (S, 1))  # how good this training seed of a turned out
        u = rng.random((S, E))  # common random numbers: the same episode is hard for both
        a = (u < base + delta + seed_effect).astype(float)
        b = (u < base).astype(float)
        _, (lo, hi) = paired.paired_difference(a, b)
        covered += lo <= delta <= hi
    assert covered / reps >= 0.93, covered / reps


@pytest.mark.parametrize("ci, sign, expected", [((0.01, 0.05), 1, "held"), ((-0.05, -0.01), 1, "not held"),
                                                ((-0.01, 0.05), 1, "undecided"), ((-0.05, -0.01), -1, "held")])
def test_verdict_reads_the_interval_against_the_claimed_sign(ci, sign, expected):
    assert paired.verdict(ci, sign) == expected


@pytest.mark.parametrize("a, b, message", [(np.ones((2, 3)), np.ones((2, 4)), "same shape"),
                                           (np.ones((2, 1)), np.ones((2, 1)), "episodes >= 2"),
                                           (np.full((1, 3), np.nan), np.ones((1, 3)), "finite")])
def test_bad_outcomes_are_refused_naming_the_argument(a, b, message):
    with pytest.raises(ValueError, match=message):
        paired.paired_difference(a, b)


def test_a_plan_for_a_narrower_interval_adds_seeds_where_the_seeds_disagree():
    rng = np.random.default_rng(2)
    u = rng.random((3, 400))
    # the seeds disagree (wins of 10, 20, 30 %) and the episodes are many: seeds, not episodes
    a = np.stack([(u[s] < p).astype(float) for s, p in enumerate((0.1, 0.2, 0.3))])
    b = np.zeros_like(a)
    seeds, episodes = paired.plan_for_half_width(a, b, target=0.05)
    assert episodes == 400 and seeds > 3
    half = lambda S: paired.t_quantile(0.975, S - 1) * a.mean(axis=1).std(ddof=1) / math.sqrt(S)  # noqa: E731
    assert half(seeds) <= 0.05 + 0.01 and half(seeds - 1) > 0.05 - 0.01  # about what the seed term alone asks


def test_a_plan_adds_episodes_where_the_episodes_are_the_noise():
    rng = np.random.default_rng(3)
    # every seed wins and loses on the same episodes: the spread is the episodes', more seeds cannot help
    v = rng.choice([1.0, 0.0, -1.0], size=50, p=[0.3, 0.5, 0.2])
    a, b = np.tile(v > 0, (3, 1)).astype(float), np.tile(v < 0, (3, 1)).astype(float)
    seeds, episodes = paired.plan_for_half_width(a, b, target=0.1)
    assert seeds == 2 and episodes > 50
    # independent coin flips: seeds and episodes are interchangeable, so the fewest episodes are kept
    a, b = (rng.random((3, 50)) < 0.5).astype(float), (rng.random((3, 50)) < 0.5).astype(float)
    seeds, episodes = paired.plan_for_half_width(a, b, target=0.1)
    assert episodes == 50 and seeds > 3
    assert paired.plan_for_half_width(a, b, target=0.001) is None
    with pytest.raises(ValueError, match="at least 2 training seeds"):
        paired.plan_for_half_width(a[:1], b[:1])


def test_runs_are_read_from_the_top_level_or_from_a_named_study():
    run = {"name": "H=10", "execution": "fixed", "seed": 0, "outcomes": {"reach": [1, 0]}}
    dynamic = {**run, "execution": "dynamic"}
    top, study = {"runs": [run, dynamic]}, {"studies": {"regression": {"runs": [run, {**run, "name": "other"}]}}}
    assert paired.fixed_runs(top, "H=10") == [run]
    assert paired.fixed_runs(study, "H=10", "regression") == [run]
    for results, name, which, message in ((study, "H=10", None, "study"), (study, "H=10", "nope", "study"),
                                          (top, "H=20", None, "name")):
        with pytest.raises(ValueError, match=message):
            paired.fixed_runs(results, name, which)
