"""Spec of `paired.py`: paired differences of two policies on the same episodes and their 95%
intervals, against a slow loop reference, on cases with a known answer, and by simulation
(the interval covers a known true difference at least 95% of the time)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from evidence import paired

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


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
        df = min(S - 1, E - 1) if S > 1 else E - 1  # the seed term's own df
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


def test_the_half_width_over_seeds_is_t_on_s_minus_1_df_times_the_standard_error():
    assert paired.half_width_over_seeds([0.0, 2.0]) == pytest.approx(12.7062, abs=1e-3)  # t(1) = 12.706, se = 1
    cols = paired.half_width_over_seeds([[1.0, 5.0], [3.0, 5.0], [5.0, 5.0]])  # per column, over the rows
    assert cols == pytest.approx([4.3027 * 2 / np.sqrt(3), 0.0], abs=1e-3) and paired.half_width_over_seeds([7.0]) is None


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


def test_the_variance_estimate_counts_the_seeds_the_episodes_and_twice_their_interaction():
    """E[var_s(d_s.) / S + var_e(d_.e) / E] = s_u^2 / S + s_v^2 / E + 2 s_w^2 / (S E) in a crossed
    design; dropping either term (or the interaction's double count) misses it."""
    rng = np.random.default_rng(4)
    S, E, (su, sv, sw) = 4, 30, (0.3, 0.2, 0.5)
    estimates = [paired.interval_parts(rng.normal(0, su, (S, 1)) + rng.normal(0, sv, (1, E))
                                       + rng.normal(0, sw, (S, E)))[1] for _ in range(4000)]
    expected = su**2 / S + sv**2 / E + 2 * sw**2 / (S * E)
    assert np.mean(estimates) == pytest.approx(expected, rel=0.04)


def test_the_degrees_of_freedom_are_the_seed_terms_own():
    d = np.random.default_rng(5).normal(size=(3, 40))
    assert paired.interval_parts(d)[2] == 2 and paired.interval_parts(d[:1])[2] == 39
    assert paired.interval_parts(np.zeros((20, 5)))[2] == 4  # never more than the episodes give


@pytest.mark.parametrize("outcome, regime", [("binary", "seed-dominated"), ("gaussian", "episode-dominated"),
                                             ("binary", "interaction-dominated")])
def test_the_interval_covers_the_true_difference_over_many_rng_seeds(outcome, regime):
    """Three seeds, the hardest case (benchmarks/coverage.py simulates every regime at 3, 5 and 20
    seeds). In the seed-dominated design a normal quantile covers about 83 %, a Welch-Satterthwaite
    df about 92 %; in the episode-dominated one an interval without the episode term collapses."""
    from coverage import coverage, module_interval

    cov = coverage(outcome, regime, S=3, E=60, reps=60, rng_seeds=range(25), methods={"m": module_interval})["m"]
    assert cov >= 0.94, f"{outcome} {regime}: {cov:.3f}"


@pytest.mark.parametrize("ci, sign, kind, expected", [
    ((0.01, 0.05), 1, "superior", "held"), ((-0.05, -0.01), 1, "superior", "not held"),
    ((-0.01, 0.05), 1, "superior", "undecided"), ((-0.05, -0.01), -1, "superior", "held"),
    ((-0.015, 0.019), 1, "superior", "level"), ((-0.015, 0.021), 1, "superior", "undecided"),
    ((-0.019, 0.3), 1, "non-inferior", "held"), ((-0.3, -0.021), 1, "non-inferior", "not held"),
    ((-0.3, -0.01), 1, "non-inferior", "undecided"), ((-0.3, 0.019), -1, "non-inferior", "held"),
    ((-0.01, 0.01), 1, "level", "held"), ((0.03, 0.05), 1, "level", "not held"),
    ((0.01, 0.05), 1, "level", "undecided")])
def test_verdict_reads_the_interval_against_the_claim_and_the_margin(ci, sign, kind, expected):
    assert paired.verdict(ci, sign, kind, margin=0.02) == expected


def test_chi2_quantile_matches_the_tables_and_a_plan_says_how_soft_it_is():
    for p, df, expected in ((0.025, 2, 0.0506), (0.975, 2, 7.3778), (0.975, 9, 19.0228), (0.025, 19, 8.9065)):
        assert paired.chi2_quantile(p, df) == pytest.approx(expected, abs=2e-4)
    rng = np.random.default_rng(2)
    u = rng.random((3, 400))
    a = np.stack([(u[s] < p).astype(float) for s, p in enumerate((0.1, 0.2, 0.3))])
    low, mid, high = paired.plan_range(a, np.zeros_like(a), target=0.05)
    assert low[0] <= mid[0] and (high is None or high[0] >= mid[0]), "the seed variance's 95 % range brackets the plan"


def test_a_seed_variance_estimated_at_zero_still_has_an_upper_end_to_its_plan():
    # three seeds of the same coin: the seeds' mean square falls below the residual one, so the
    # seed variance is estimated at 0; its 95 % range is that mean square's, which is not 0
    a = (np.random.default_rng(0).random((3, 400)) < 0.5).astype(float)
    assert paired.variance_components(a)[0] == 0.0
    low, mid, high = paired.plan_range(a, np.zeros_like(a), target=0.05)
    assert low == mid and (high is None or high[0] > mid[0])
    # two seeds whose mean differences agree exactly: the seeds' mean square is 0, its range still is not
    same = np.stack([a[0], np.roll(a[0], 1)])
    low, mid, high = paired.plan_range(same, np.zeros_like(same), target=0.05)
    assert high is None or high[0] > mid[0]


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
    assert episodes > 50
    # independent coin flips: seeds and episodes are interchangeable, so the fewest episodes are kept
    a, b = (rng.random((3, 50)) < 0.5).astype(float), (rng.random((3, 50)) < 0.5).astype(float)
    seeds, episodes = paired.plan_for_half_width(a, b, target=0.1)
    assert episodes == 50 and seeds > 3
    assert paired.plan_for_half_width(a, b, target=0.001) is None
    with pytest.raises(ValueError, match="at least 2 training seeds"):
        paired.plan_for_half_width(a[:1], b[:1])


def test_runs_are_read_by_name_from_the_top_level_or_a_named_study_whatever_their_execution():
    run = {"name": "H=10", "execution": "fixed", "seed": 0, "outcomes": {"reach": [1, 0]}}
    ate = {**run, "name": "baseline H=30 + ATE", "execution": "ate"}
    dynamic = {**run, "name": "MoH{3..30} dynamic r=1.4", "execution": "dynamic"}
    top, study = {"runs": [run, dynamic]}, {"studies": {"ate": {"runs": [run, ate, {**run, "name": "other"}]}}}
    assert paired.named_runs(top, "H=10") == [run] and paired.named_runs(top, dynamic["name"]) == [dynamic]
    assert paired.named_runs(study, "baseline H=30 + ATE", "ate") == [ate]
    twice = {"runs": [run, {**run, "execution": "dynamic"}]}  # one name, two runs of seed 0
    for results, name, which, message in ((study, "H=10", None, "study"), (study, "H=10", "nope", "study"),
                                          (top, "H=20", None, "quote each name"), (twice, "H=10", None, "more than one")):
        with pytest.raises(ValueError, match=message):
            paired.named_runs(results, name, which)


@given(st.integers(1, 5000), st.data())
def test_the_wilson_interval_holds_the_observed_proportion_even_at_zero_and_one(n, data):
    k = data.draw(st.sampled_from([0, n, data.draw(st.integers(0, n))]))
    lo, hi = paired.wilson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0  # 100 of 100 once gave hi = 1 - 1e-16, and a figure's error bar < 0


def test_a_one_seed_horizon_figure_at_full_success_draws(tmp_path):
    from evidence import figures
    runs = [{"name": f"H={h}", "horizons": [h], "execution": "fixed", "n_exec": 5, "seed": 0, "episodes_per_task": 100,
             "success": {"fork": 1.0}, "avg_success": 1.0} for h in (10, 20, 30)]
    figures.horizon_figure(runs, ["fork"], tmp_path / "fig.png")
    assert (tmp_path / "fig.png").stat().st_size > 0
