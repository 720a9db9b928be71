"""Does the best single horizon move with scale? The scale study's second question,
read as docs/results.md's prediction fixed it: per scale point, the best single horizon on a task
against the worst on it, and whether the winner on `push-park` moves from one point to another.

Reading order: after `claims.py`, whose C9 row reads the study's first question (MoH against each
point's best single horizon); `page_sources.py` pastes this module's table into docs/results.md.
Reads results only; nothing here trains or evaluates, so it is not part of the code fingerprint.
"""

from __future__ import annotations

from evidence import paired
from evidence.claims import C9_POINTS, _pts


def scale_winners(runs: list[dict], tasks=("reach", "push-park")) -> list[dict]:
    """Per scale point and task, the best single horizon on that task against the worst on it
    (paired, on the point's seeds), read with the Claims table's rules: "held" (the best is
    decidedly best), "level" (inside +-delta) or "undecided". The prediction's reading of "does
    the winner move?" (docs/results.md, the scale study). One record per (point, task), at the
    points of C9 only: twice the steps is the plateau check, read in its twice - W=128 rows alone
    (docs/decisions.md, "The twice-the-steps point resumes")."""
    every = list(runs[0]["outcomes"])
    if not set(tasks) <= {*every, "average"}:
        raise ValueError(f"tasks: expected some of {every} or 'average', got {list(tasks)}")
    out = []
    for point in (p for p in dict.fromkeys(r["point"] for r in runs) if p in C9_POINTS):
        singles = sorted({r["name"] for r in runs if r["point"] == point and len(r["horizons"]) == 1})
        by_task = {c["task"]: c for c in paired.best_against_worst(runs, singles, every)}
        out += [{**by_task[t], "point": point, "verdict": paired.verdict(by_task[t]["ci95"], +1, "superior")}
                for t in tasks]
    return out


def winner_moves(rows: list[dict], task: str = "push-park") -> str:
    """The pre-registered reading: the winner on `task` moves only if two points have different
    winners whose best-against-worst intervals both exclude zero (verdict "held")."""
    rows = [r for r in rows if r["task"] == task]
    if not rows:
        raise ValueError(f"rows: expected best-against-worst records on {task!r}, got none")
    held = {r["point"]: r["a"].split(" at ")[0] for r in rows if r["verdict"] == "held"}
    at = lambda p: f"`{p}`"  # noqa: E731  (a point's label may hold a comma)
    if len(set(held.values())) > 1:
        return f"it moves: {', '.join(f'{h} at {at(p)}' for p, h in held.items())}, each decidedly best"
    if len(held) == len(rows):
        return f"it does not move: {next(iter(held.values()))} is decidedly best at every point"
    if not held:
        return "not shown to move: no point has a decided winner"
    open_ = ", ".join(at(r["point"]) for r in rows if r["point"] not in held)
    return (f"not shown to move: decidedly best only {', '.join(f'{h} at {at(p)}' for p, h in held.items())}; "
            f"no decided winner at {open_}")


def scale_winners_markdown(runs: list[dict]) -> str:
    """The table of `scale_winners` and the reading of `winner_moves` on `push-park`."""
    rows = scale_winners(runs)
    lines = ["| scale point | task | best − worst single horizon, points [95% interval] | verdict | training seeds |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['point']} | {r['task']} | {r['a'].split(' at ')[0]} − {r['b'].split(' at ')[0]}: {_pts(r)} | "
              f"{r['verdict']} | {r['seeds']} |" for r in rows]
    return "\n".join(lines) + f"\n\nDoes the winner on `push-park` move? **{winner_moves(rows)}**.\n"
