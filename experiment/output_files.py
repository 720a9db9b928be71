"""Writing a run's outputs: atomic files, a set of results replaced together, writable folders.

Reading order: plumbing for `train_toy.py`, `studies.py` and `checkpoints.py`; nothing here is the
method. A file is written to a temporary name beside its target, then renamed (never
half-written); a run's results are renamed into place together, with Ctrl-C held for that
moment, so a folder never mixes two runs' files.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import tempfile
import threading
from pathlib import Path

# ---------------------------------------------------------------------------------------
# Files: written to a temporary name beside the target, then renamed (never half-written)
# ---------------------------------------------------------------------------------------


def atomic_write(path: str | Path, write) -> None:
    """Call `write(tmp_path)` then rename tmp_path onto `path`; on any error remove tmp_path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; outputs are ordinary readable files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def to_json(obj, indent: int = 0) -> str:
    """JSON with objects indented and lists of plain values on one line (a run's per-episode
    outcomes stay compact, so committed results stay small)."""
    pad = "  " * (indent + 1)
    if isinstance(obj, dict) and obj:
        items = [f"{pad}{json.dumps(str(k))}: {to_json(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, (list, tuple)) and obj and any(isinstance(v, (dict, list, tuple)) for v in obj):
        return "[\n" + ",\n".join(pad + to_json(v, indent + 1) for v in obj) + "\n" + "  " * indent + "]"
    return json.dumps(obj, separators=(", ", ": "))


def write_json(path: str | Path, obj) -> None:
    write_text(path, to_json(obj) + "\n")


@contextlib.contextmanager
def deferred_signals(signals=(signal.SIGINT, signal.SIGTERM)):
    """Hold Ctrl-C and SIGTERM until the block ends, then deliver them (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in signals}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        for signum in received:
            os.kill(os.getpid(), signum)


MANIFEST = ".result-set"  # the names of the files the folder's current result set consists of
# What a run writes, for a folder whose set predates the manifest.
RESULT_FILES = ("results.md", "results.json", "claims.md", "rollouts.gif", "fig_*.png")


class ResultSet:
    """The files of one run's results, replaced together: `path(name)` gives a temporary path to
    write `name` to; leaving the `with` block renames every one onto its name in one short step
    that Ctrl-C cannot split (so a folder holds the previous set or the new one, never a mix) and
    removes the previous set's files that the new one does not have (a figure a run no longer
    draws, a claims table it can no longer decide); an exception inside the block removes the
    new files and leaves the previous set as it was."""

    def __init__(self, folder: str | Path):
        self.folder, self.staged = Path(folder), {}

    def path(self, name: str) -> Path:
        if name not in self.staged:
            self.staged[name] = self.folder / f".{name}.set-{os.getpid()}.tmp"
        return self.staged[name]

    def __enter__(self) -> "ResultSet":
        self.folder.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            manifest = self.folder / MANIFEST
            if manifest.exists():
                previous = set(manifest.read_text().split())
            else:
                previous = {p.name for pattern in RESULT_FILES for p in self.folder.glob(pattern)}
            with deferred_signals():
                for name, tmp in self.staged.items():
                    os.replace(tmp, self.folder / name)
                for name in previous - set(self.staged):
                    (self.folder / name).unlink(missing_ok=True)
                write_text(manifest, "\n".join(sorted(self.staged)) + "\n")
            return
        for tmp in self.staged.values():
            tmp.unlink(missing_ok=True)


def prepare_output(*folders: str | Path, locks: list | None = None, created: list | None = None) -> None:
    """Create each folder (those it made appended to `created`, when given), prove it writable, take
    its `FolderLock` (appended to `locks`), and then remove the temporary files a killed write left
    there (`.NAME.*.tmp`); raises ValueError naming the folder and the reason."""
    for folder in dict.fromkeys(Path(f) for f in folders):
        try:
            if created is not None and not folder.exists():
                created.append(folder)
            folder.mkdir(parents=True, exist_ok=True)
            write_text(folder / ".write-probe", "")
            (folder / ".write-probe").unlink()
        except OSError as e:
            raise ValueError(f"cannot write to {str(folder)[:200]!r}: {e.strerror or e}") from None
        if locks is not None:
            locks.append(FolderLock(folder))
        for stray in folder.glob(".*.tmp"):
            if stray.is_file():
                stray.unlink()


def discard_unused(folders: list[Path]) -> None:
    """Remove each of `folders` (made by a run that was then refused) that holds nothing but its
    `.lock`, the last made first, so that a refused run leaves no folder behind."""
    for folder in reversed(folders):
        lock = folder / ".lock"
        if folder.is_dir() and [p.name for p in folder.iterdir()] in ([], [".lock"]):
            lock.unlink(missing_ok=True)
            folder.rmdir()


class FolderLock:
    """An exclusive lock on a run's output folder (`.lock`, flock): a second run on the same folder
    is refused while the first holds it, and the lock goes with the process, so a crashed run
    never leaves it stuck."""

    def __init__(self, folder: str | Path):
        self.path = Path(folder) / ".lock"
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self.fd, 32, 0).decode(errors="replace").strip() or "another process"
            os.close(self.fd)
            raise ValueError(f"--out: {str(folder)[:200]!r} is in use by another run (pid {holder}); wait for it "
                             "or choose another --out") from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, str(os.getpid()).encode(), 0)

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = None
