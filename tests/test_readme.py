"""The documentation as a spec: every Python code block of README.md runs (the tutorial's
examples cannot rot), and every relative link of README.md and docs/ points at a file that
exists (and, with a #fragment, at a heading of that page)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]


def test_readme_has_python_examples():
    assert BLOCKS, "README.md should carry at least one runnable example"


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs(index):
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), {"__name__": "readme"})


def anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    heads = re.findall(r"(?m)^#+ (.*)$", re.sub(r"```.*?```", "", page.read_text(), flags=re.S))
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    links = re.findall(r"\]\(([^)\s]+)\)", page.read_text())
    assert links or page.name != "README.md", "README.md links into docs/"
    for link in links:
        if re.match(r"[a-z]+://", link):
            continue
        target, _, fragment = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        assert path.exists(), f"{page.name}: link {link!r} points at a missing file"
        if fragment and path.suffix == ".md":
            assert fragment in anchors(path), f"{page.name}: link {link!r} has no heading #{fragment}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_paste_markers_come_in_pairs_and_never_nest(page):
    tags = re.findall(r"<!-- ([\w.-]+):(start|end) -->", page.read_text())
    open_marker = None
    for name, kind in tags:
        if kind == "start":
            assert open_marker is None, f"{page.name}: {name!r} starts inside {open_marker!r}"
            open_marker = name
        else:
            assert open_marker == name, f"{page.name}: {name!r} ends without its start"
            open_marker = None
    assert open_marker is None, f"{page.name}: {open_marker!r} never ends"
    names = [n for n, k in tags if k == "start"]
    assert len(names) == len(set(names)), f"{page.name}: a marker appears twice"


def test_every_section_made_from_committed_results_matches_them():
    """A table on a page whose results are in results/ is what those results make now
    (`python -m evidence.pages --update` remakes them); a page its results no longer give fails here."""
    from evidence import pages

    assert pages.stale(ROOT) == []


def test_the_costs_table_names_every_committed_decisive_batch_with_its_own_wall_time():
    """Each batch file of results/decisive/ (and of its studies*/ folders) has one row, whose wall time is
    the file's own `wall_seconds`: a cost on the pages is read, not typed."""
    from evidence import page_sources
    from evidence import comparable

    table = page_sources.decisive_costs()
    folders = [("results/decisive", "runs")] + [(f"results/decisive/{p.name}", "studies")
                                                for p in (ROOT / "results/decisive").glob("studies*")]
    assert ("results/decisive/studies", "studies") in folders
    for folder, kind in folders:
        for f in (ROOT / folder).glob("s*.json"):
            row = [line for line in table.splitlines() if f"`{f.relative_to(ROOT)}`" in line]
            assert len(row) == 1, f
            assert f"{comparable.load(f, kind)['wall_seconds']:,.0f} s" in row[0], f


def test_a_cost_row_says_which_policies_its_batch_did_not_train_in_its_own_time():
    """A study batch that trains policies of its own (π_reg for C8, the ablations for C5) is not
    labelled as one that only loaded the default batch's checkpoints, nor is one that needs only
    default policies (its file does not say whether they were on disk: W=32 of the scale study
    trained its four); a default batch that loaded checkpoints trained elsewhere says how many,
    since its wall time leaves them out."""
    from evidence import page_sources

    default = ["H=10", "H=20", "H=30", "MoH{10,20,30}", "MoH{3..30}"]
    assert page_sources.study_trains({"study": ["ate", "l1-error"], "policies": default}) == (0, 4)
    assert page_sources.study_trains({"study": ["regression"], "policies": default}) == (3, 0)
    assert page_sources.study_trains({"study": ["ablations"], "policies": default}) == (4, 2)  # and the default MoH{3..30}, H=30
    row = [line for line in page_sources.decisive_costs().splitlines() if "`results/decisive/s8-9.json`" in line]
    assert "8 of 10 policies trained before it and loaded" in row[0]
    row = [line for line in page_sources.decisive_costs().splitlines() if "studies-scale/s0-W32.json`" in line]
    assert "none of its own; 4 default ones from checkpoints where on disk, else trained inside it too" in row[0]


def test_the_gate_table_gives_each_task_a_distribution_over_the_policys_horizons():
    """Over the first steps of a chunk every horizon is valid, so a row of the pasted gate table is
    a softmax's mean: its weights sum to 100 % (to the table's rounding), one per horizon."""
    from evidence import page_sources

    tables = page_sources.decisive_gate().split("### Gate weights of ")[1:]
    assert [t.split(" ", 1)[0] for t in tables] == ["MoH{10,20,30}", "MoH{3..30}"]
    for table, n in zip(tables, (3, 10)):
        rows = [line.strip("|").split("|") for line in table.splitlines() if line.startswith("| ") and "h=" not in line
                and "---" not in line]
        assert len(rows) == 5 and all(len(r) == n + 1 for r in rows)
        assert all(abs(sum(float(c) for c in r[1:]) - 100) <= 0.05 * n for r in rows)


def test_the_short_claims_table_gives_each_claim_the_verdict_of_the_full_one_in_short_cells():
    """README's one line per claim (`claims.verdict_lines`) reads the same comparisons as the full
    Claims table of docs/results.md: the same claims, the same verdict each, no cell past ~80 characters."""
    from evidence import claims, page_sources

    merged = page_sources._decisive_merged()
    studies = page_sources._decisive_studies_merged(merged)

    def verdicts(table):
        rows = [line.split(" | ") for line in table.splitlines() if line.startswith("| C")]
        return {r[0].strip("| "): next(c for c in r if c.startswith("**")) for r in rows}, rows

    short, rows = verdicts(claims.verdict_lines(merged, studies))
    full, _ = verdicts(claims.claims_markdown(merged, studies))
    assert short == full and len(short) == 11
    assert max(len(c) for r in rows for c in r) <= 80
