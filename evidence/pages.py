"""Pasting a run's tables into README.md and docs/, between markers, so that no table is retyped.

Reading order: plumbing for the pages; nothing here is the method. `<!-- NAME:start -->` and
`<!-- NAME:end -->` enclose what a run printed. Pasting checks what it pastes (markdown with at
least one table and no marker of its own: never a JSON file, an empty file or a page's own
markers), changes every page that holds the marker or none of them, and refuses a page it could
not write back as it found it (a symlink, a read-only file).

    python -m evidence.pages MARKER FILE      # FILE: a run's results.md, claims.md or a table it printed
    python -m evidence.pages --update         # remake every section of SOURCES and every figure of FIGURES (page_sources.py)
    python -m evidence.pages --check          # which sections or figures differ from their results (the suite runs it)
"""

from __future__ import annotations

import os
import re
import stat
import sys
from pathlib import Path

from experiment.output_files import deferred_signals
from evidence.page_sources import FIGURES, SOURCES

ROOT = Path(__file__).resolve().parents[1]


def check_pasteable(text: str, source: str, table: bool = True) -> str:
    """`text` stripped, or ValueError with one line saying why it is not a markdown block (with
    `table`, one that holds a table)."""
    text = text.strip()
    if not text:
        raise ValueError(f"{source}: is empty; pasting it would wipe the section")
    if "<!--" in text or "-->" in text:
        raise ValueError(f"{source}: holds a marker comment itself; paste a run's results.md or claims.md")
    if text[0] in "{[":
        raise ValueError(f"{source}: looks like JSON; paste a run's results.md or claims.md, not its results.json")
    if table and (not re.search(r"^\|.*\|\s*$", text, re.M) or not re.search(r"^\|\s*-{3}", text, re.M)):
        raise ValueError(f"{source}: holds no markdown table (expected rows like '| a | b |' under '| --- | --- |')")
    return text


def replaced(doc: str, marker: str, text: str, page: str) -> str:
    """`doc` with what stands between the marker's start and end comments replaced by `text`."""
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    if doc.count(start) != 1 or doc.count(end) != 1 or doc.index(start) > doc.index(end):
        raise ValueError(f"marker: {page} needs exactly one {start} followed by one {end}")
    head, rest = doc.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{text}\n{end}{tail}"


def documents_with(marker: str, root: str | Path = ROOT) -> list[Path]:
    """README.md and the pages of docs/ that hold `<!-- marker:start -->`."""
    root = Path(root)
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    return [p for p in pages if p.exists() and f"<!-- {marker}:start -->" in p.read_text()]


def write_pages(new: dict[Path, str]) -> None:
    """Replace each page's text, all or none: every page is checked and staged first."""
    for page in new:
        if page.is_symlink():
            raise ValueError(f"page: {page} is a symlink; refusing to replace it with a file")
        if not page.stat().st_mode & stat.S_IWUSR or not os.access(page.parent, os.W_OK):
            raise ValueError(f"page: {page} is read-only; refusing to replace it")
    staged = {}
    try:
        for page, text in new.items():
            tmp = page.with_name(f".{page.name}.paste.tmp")
            tmp.write_text(text)
            os.chmod(tmp, page.stat().st_mode & 0o777)
            staged[page] = tmp
        with deferred_signals():
            for page, tmp in staged.items():
                os.replace(tmp, page)
    finally:
        for tmp in staged.values():
            tmp.unlink(missing_ok=True)


def paste(marker: str, source: Path, root: str | Path = ROOT) -> list[Path]:
    """Paste the file `source` between the marker on every page that holds it; returns those pages."""
    try:
        text = check_pasteable(source.read_text(), str(source))
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{source}: cannot read it ({getattr(e, 'strerror', None) or e})") from None
    pages = documents_with(marker, root)
    if not pages:
        raise ValueError(f"marker: no page of README.md or docs/ holds {marker!r}")
    write_pages({p: replaced(p.read_text(), marker, text, str(p)) for p in pages})
    return pages


# ---------------------------------------------------------------------------------------
# Every section made from the committed results (results/), so that a test can remake it
# ---------------------------------------------------------------------------------------


PROSE = ("bottom-line",)
"""Sections of SOURCES that are sentences rather than a table."""


def update(markers: list[str], root: str | Path = ROOT) -> dict[str, list[Path]]:
    """Remake the sections of `markers` from the committed results, all or nothing: every section
    is made and checked, and every page's new text staged, before any page is written (in one
    `write_pages`). Returns marker -> the pages that hold it."""
    unknown = [m for m in markers if m not in SOURCES]
    if unknown:
        raise ValueError(f"marker: unknown {unknown}; expected some of {list(SOURCES)}")
    held, new = {}, {}
    for marker in markers:
        held[marker] = documents_with(marker, root)
        if held[marker]:
            text = check_pasteable(SOURCES[marker](), marker, table=marker not in PROSE)
            for page in held[marker]:
                new[page] = replaced(new.get(page, page.read_text()), marker, text, str(page))
    write_pages(new)
    return held


def section(doc: str, marker: str) -> str:
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    return doc.split(start, 1)[1].split(end, 1)[0].strip()


def marker_problems(root: str | Path = ROOT) -> list[str]:
    """'page: marker ...' for every marker that is not one start followed by one end on its page,
    and 'marker: on no page' for every section of SOURCES that no page holds."""
    root, out = Path(root), []
    for page in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        if not page.exists():
            continue
        tags = re.findall(r"<!-- ([\w.-]+):(start|end) -->", page.read_text())
        for name in dict.fromkeys(n for n, _ in tags):
            kinds = [k for n, k in tags if n == name]
            if kinds != ["start", "end"]:
                out.append(f"{page.relative_to(root)}: marker {name} is {' then '.join(kinds)}, expected one start "
                           "then one end")
    out += [f"{marker}: on no page" for marker in SOURCES if not documents_with(marker, root)]
    return out


def stale(root: str | Path = ROOT) -> list[str]:
    """'page: marker' for every section that differs from what its results make now, every marker
    problem (`marker_problems`), and every figure whose numbers differ or that is not a readable PNG."""
    from evidence import figures

    out = marker_problems(root)
    broken = {line.split(": marker ")[0] for line in out if ": marker " in line}
    for marker, make in SOURCES.items():
        holders = [p for p in documents_with(marker, root) if str(p.relative_to(root)) not in broken]
        text = make().strip() if holders else ""
        out += [f"{page.relative_to(root)}: {marker}" for page in holders if section(page.read_text(), marker) != text]
    for name, make in FIGURES.items():
        try:
            drawn = figures.plotted_data(Path(root) / name)
        except (OSError, ValueError) as e:  # PIL's UnidentifiedImageError is an OSError
            out.append(f"{name}: not a readable figure ({type(e).__name__})")
            continue
        if drawn != make():
            out.append(f"{name}: figure")
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    try:
        if args == ["--check"]:
            differ = stale()
            print("\n".join(differ) if differ else "every section matches its committed results")
            raise SystemExit(1 if differ else 0)
        if args and args[0] == "--update":
            for marker, pages in update(args[1:] or list(SOURCES)).items():
                print(f"{marker}: {', '.join(str(p.relative_to(ROOT)) for p in pages) or 'on no page'}")
            from evidence import figures

            for name, make in FIGURES.items():  # a figure whose numbers changed (or unreadable), redrawn
                try:
                    redraw = figures.plotted_data(ROOT / name) != make()
                except (OSError, ValueError):
                    redraw = True
                if redraw:
                    make(ROOT / name)
                print(f"{name}: {'redrawn' if redraw else 'unchanged'}")
            raise SystemExit(0)
        if len(args) != 2:
            raise SystemExit("usage: python -m evidence.pages MARKER FILE (pastes FILE between the markers on the pages that "
                             "hold them); python -m evidence.pages --update [MARKER ...]; python -m evidence.pages --check")
        for page in paste(args[0], Path(args[1])):
            print(f"pasted {args[1]} into {page} ({args[0]})")
    except (ValueError, KeyError) as e:
        raise SystemExit(f"error: {e}") from None
