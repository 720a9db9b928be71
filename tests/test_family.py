"""The primary family's adjustment (evidence/family.py): Holm's step-down on hand-computed cases, and
the decision p as the boundary between an undecided and a decided interval."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from evidence import family, paired


def test_holm_stops_at_the_first_row_that_fails_and_keeps_the_rows_before_it():
    # sorted 0.01, 0.03, 0.04 against 0.05/3, 0.05/2, 0.05: 0.03 >= 0.025 stops the step-down
    out = family.holm([0.01, 0.04, 0.03])
    assert out[0][0] == pytest.approx(0.05 / 3) and out[1][0] is None and out[2][0] is None
    assert [p for _, p in out] == pytest.approx([0.03, 0.06, 0.06])  # 3 x 0.01; max(0.03, 2 x 0.03); the maximum


def test_holm_rejects_rows_bonferroni_would_not_and_reads_each_at_its_own_step():
    # Bonferroni (0.05/3 each) keeps only 0.012; Holm's step-down keeps all three
    out = family.holm([0.04, 0.012, 0.02])
    assert [level for level, _ in out] == pytest.approx([0.05, 0.05 / 3, 0.025])
    assert [p for _, p in out] == pytest.approx([0.04, 0.036, 0.04])


def test_holm_of_one_row_is_the_row_at_its_own_level_and_tied_rows_keep_their_order():
    assert family.holm([0.049]) == [(0.05, 0.049)] and family.holm([0.05]) == [(None, 0.05)]
    assert family.holm([0.02, 0.02]) == [(0.025, 0.04), (0.05, 0.04)]


def test_holm_refuses_what_is_not_a_probability():
    for ps in ([0.5, math.nan], [-0.1], [1.2]):
        with pytest.raises(ValueError, match="^ps: expected probabilities in"):
            family.holm(ps)
    with pytest.raises(ValueError, match="^alpha:"):
        family.holm([0.1], alpha=0)


def test_decision_p_is_the_t_tail_of_the_mean_over_its_standard_error():
    # one seed, four episodes: d = 1, 1, 1, 0, mean 0.75, se = sqrt(0.25 / 4) = 0.25, t = 3 on 3 df:
    # F(3; 3) = 1/2 + (sqrt(3)/4 + pi/3) / pi (the closed form for 3 df), two-sided p = 0.0576688
    p = family.decision_p([1, 1, 1, 0], [0, 0, 0, 0])
    assert p == pytest.approx(2 * (0.5 - (math.sqrt(3) / 4 + math.pi / 3) / math.pi), abs=1e-7)
    assert p == pytest.approx(0.0576688, abs=1e-6)
    assert paired.verdict(paired.paired_difference([1, 1, 1, 0], [0, 0, 0, 0])[1]) == "undecided"  # p > 0.05


def test_decision_p_with_no_variance_is_zero_where_the_rule_of_three_decides_and_one_where_not():
    same = np.ones((2, 300))
    assert family.decision_p(same, same) == 0.0  # +-3/600 inside +-delta: level
    assert family.decision_p(np.ones((2, 50)), np.ones((2, 50))) == 1.0  # +-3/100 is wider than delta


outcome_pairs = st.integers(1, 4).flatmap(lambda s: st.integers(4, 40).flatmap(lambda e: st.tuples(
    st.lists(st.lists(st.integers(0, 1), min_size=e, max_size=e), min_size=s, max_size=s),
    st.lists(st.lists(st.integers(0, 1), min_size=e, max_size=e), min_size=s, max_size=s))))
kinds = st.sampled_from(["superior", "non-inferior", "level"])


@settings(max_examples=60, deadline=None)
@given(outcome_pairs, kinds, st.sampled_from([1, -1]), st.sampled_from([0.02, 0.1, 0.3]))
def test_decision_p_separates_undecided_intervals_from_decided_ones(pair, kind, sign, margin):
    """At confidence 1 - p the verdict turns: a wider interval is undecided, a narrower one decided."""
    a, b = np.array(pair[0], float), np.array(pair[1], float)
    p = family.decision_p(a, b, sign, kind, margin)
    read = lambda conf: paired.verdict(paired.paired_difference(a, b, conf)[1], sign, kind, margin)  # noqa: E731
    if 1e-6 < p < 1 - 1e-6 and paired.interval_parts(a - b)[1] > 0:
        assert read(min(1 - 1e-9, 1 - p + 1e-6)) == "undecided"
        assert read(max(1e-9, 1 - p - 1e-6)) != "undecided"
    assert (p < 0.05) == (read(0.95) != "undecided") or abs(p - 0.05) < 1e-6


@settings(max_examples=40, deadline=None)
@given(st.lists(outcome_pairs, min_size=1, max_size=3), st.lists(kinds, min_size=3, max_size=3))
def test_the_family_decides_only_what_each_row_decides_alone_and_a_family_of_one_is_the_row(pairs, kind_of):
    rows = [{"id": cid, "sign": 1, "kind": kind_of[i], "pair": (np.array(a, float), np.array(b, float))}
            for i, (cid, (a, b)) in enumerate(zip(family.FAMILY, pairs))]
    adjusted = family.adjust(rows, lambda r: r["pair"])
    for r in rows:
        raw = paired.verdict(paired.paired_difference(*r["pair"])[1], 1, r["kind"])
        got = adjusted[r["id"]]
        if got["verdict"] != "undecided":
            assert raw != "undecided" and got["confidence"] >= 0.95 - 1e-12
        if len(rows) == 1:
            assert got["verdict"] == raw or abs(got["p"] - 0.05) < 1e-6


def test_a_row_outside_the_family_gets_no_family_verdict():
    a, b = np.ones((2, 300)), np.ones((2, 300))
    rows = [{"id": "C1a", "sign": 1, "kind": "superior"}, {"id": "C2", "sign": 1, "kind": "superior"}]
    assert list(family.adjust(rows, lambda r: (a, b))) == ["C2"]


def _run(name, rate_reach, rate_push, seed=0):
    return {"name": name, "seed": seed, "success": {"reach": rate_reach, "push": rate_push},
            "avg_success": (rate_reach + rate_push) / 2}


def test_a_task_is_at_its_ceiling_only_when_every_policy_of_the_comparison_is_past_95_or_below_5():
    runs = [_run("a", 0.97, 0.60), _run("b", 0.95, 0.02), _run("a", 0.99, 0.62, 1), _run("b", 0.96, 0.04, 1)]
    assert paired.at_ceiling(runs, ("a", "b"), "reach")  # 98 and 95.5 %
    assert not paired.at_ceiling(runs, ("a", "b"), "push")  # 61 % against 3 %: room on one side
    assert paired.at_ceiling(runs, ("b",), "push")  # a floor
    assert not paired.at_ceiling(runs, ("a", "b"), "average")
    with pytest.raises(ValueError, match="^names: no run called 'c'"):
        paired.at_ceiling(runs, ("a", "c"), "reach")


def test_the_claims_table_flags_its_ceiling_and_c1a_on_reach_reads_uninformative_not_level():
    """At 24,000 steps every single horizon is at >= 99 % on reach, so C1a's interval inside +-delta
    says nothing about the short horizon's precision."""
    import glob

    from evidence import claims, comparable, merge, tables

    files = sorted(glob.glob(str(__import__("pathlib").Path(__file__).parents[1] / "results/decisive/s*.json")))
    merged = merge.merge_seeds([(f, comparable.load(f, "runs")) for f in files])
    rows = {r["id"]: r for r in claims.default_claims(merged)}
    assert rows["C1a"]["ceiling"] and paired.verdict(rows["C1a"]["ci95"]) == "level"
    assert rows["C1a"]["verdict"] == claims.CEILING and rows["C1a"]["family"] is None
    assert not rows["C1b"]["ceiling"] and {cid for cid, r in rows.items() if r["family"]} == set(family.FAMILY)
    table = tables.comparison_table(merged["comparisons"], merged["tasks"], merged["runs"])
    reach = next(line for line in table.splitlines() if line.startswith("| H=10 − H=30 |")).split(" | ")[1]
    assert reach.endswith("‡") and table.splitlines()[-1].startswith("‡ both policies at ≥ 95 %")
