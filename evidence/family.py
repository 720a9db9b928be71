"""The primary family of claims and Holm's step-down: which verdicts survive reading several at once.

Reading order: after `paired.py`, beside `claims.py`, whose Claims table shows this module's column.
A page that reads many 95 % intervals calls some of them decided by chance alone. One family of
claims, named before the runs that decide it (docs/decisions.md, "The primary family"), is read at
95 % family-wise: the chance that any of its verdicts is wrong stays at most 5 %. Every other row
is secondary and keeps its own 95 % verdict.

Each row has a decision p: the smallest gamma at which its (1 - gamma) interval, the t-interval of
`paired.py` at another confidence, gives a decided verdict (held, not held or level by its rule,
`paired.verdict`). Holm's step-down takes the m rows in order of p; the i-th (from 1) keeps the
verdict read off its (1 - alpha / (m - i + 1)) interval if its p < alpha / (m - i + 1), and the
first row that fails and every row after it are "undecided" for the family. Holm's adjusted p is
the running maximum of (m - i + 1) p_(i), capped at 1.
"""

from __future__ import annotations

import math

import numpy as np

from evidence import paired

FAMILY = ("C2", "C3", "C4")
"""The primary family: MoH's own claims (fixed 2026-12-22, before the 48,000-step runs)."""
ALPHA = 0.05
"""The family-wise error rate."""


def decision_p(a, b, claim_sign: int = 1, kind: str = "superior", margin: float = paired.MARGIN) -> float:
    """The smallest gamma at which the (1 - gamma) interval of mean(a - b) (`paired.paired_difference`)
    gives a decided verdict for a claim of `kind` with `claim_sign` (`paired.verdict`); 1 if none.

    With interval mean +- t * se, each decided verdict needs t below a distance: for "superior"
    |mean| (held or not held) or delta - |mean| (level); for "non-inferior" |mean + delta| on the
    claimed side; for "level" |delta - |mean||. So p = 2 (1 - F_t(distance / se)) for the largest
    distance. Every pair alike (no variance): the rule-of-three interval is the same at every
    confidence, so p is 0 if it decides and 1 if not."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"a, b: expected the same shape (seeds, episodes[, tasks]), got {a.shape} and {b.shape}")
    if kind not in ("superior", "non-inferior", "level"):
        raise ValueError(f"kind: expected 'superior', 'non-inferior' or 'level', got {kind!r}")
    mean, ci = paired.paired_difference(a, b)  # checks the outcomes' shape and values
    d = a - b if a.ndim < 3 else (a - b).mean(axis=2)
    _, var, df = paired.interval_parts(np.atleast_2d(d))
    if var <= 0:
        return 0.0 if paired.verdict(ci, claim_sign, kind, margin) != "undecided" else 1.0
    m = mean * claim_sign
    distance = {"superior": max(abs(m), margin - abs(m)), "non-inferior": abs(m + margin),
                "level": abs(margin - abs(m))}[kind]
    return min(1.0, 2.0 * (1.0 - paired.t_cdf(distance / math.sqrt(var), df)))


def holm(ps: list[float], alpha: float = ALPHA) -> list[tuple[float | None, float]]:
    """Holm's step-down on decision p values, in their given order: for each, (the gamma at which its
    verdict is read, or None where the step-down stopped before it, Holm's adjusted p)."""
    if not 0 < alpha < 1:
        raise ValueError(f"alpha: expected a probability in (0, 1), got {alpha}")
    if any(not 0 <= p <= 1 for p in ps):  # nan fails both comparisons
        raise ValueError(f"ps: expected probabilities in [0, 1], got {list(ps)}")
    m, out, stopped, running = len(ps), [None] * len(ps), False, 0.0
    for rank, i in enumerate(sorted(range(m), key=lambda j: ps[j])):  # ties keep their order
        level = alpha / (m - rank)
        running = max(running, min(1.0, (m - rank) * ps[i]))
        stopped = stopped or not ps[i] < level
        out[i] = (None if stopped else level, running)
    return out


def adjust(rows: list[dict], outcomes_of, names=FAMILY) -> dict[str, dict]:
    """The family's verdicts for the rows named in `names` (default `FAMILY`) among `rows` (claims'
    records: "id", "sign", "kind"): id -> {"verdict", "p", "p_holm", "confidence"}, where
    "confidence" is that of the interval the verdict was read off (None where the step-down
    stopped). `outcomes_of(row)` gives the row's outcomes (a, b), as `paired.paired_difference` takes them."""
    family = [r for r in rows if r["id"] in names]
    pairs = [outcomes_of(r) for r in family]
    ps = [decision_p(a, b, r["sign"], r["kind"]) for r, (a, b) in zip(family, pairs)]
    out = {}
    for r, (a, b), p, (level, p_holm) in zip(family, pairs, ps, holm(ps)):
        verdict = ("undecided" if level is None
                   else paired.verdict(paired.paired_difference(a, b, 1 - level)[1], r["sign"], r["kind"]))
        out[r["id"]] = {"verdict": verdict, "p": p, "p_holm": p_holm, "confidence": None if level is None else 1 - level}
    return out
