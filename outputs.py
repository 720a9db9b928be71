"""Writing a run's outputs: atomic files, a set of results replaced together, writable folders.

Reading order: plumbing for `train_toy.py`, `studies.py` and `checkpoints.py`; nothing here is the
method. A file is written to a temporary name beside its target, then renamed (never
half-written); a run's results are renamed into place together, with Ctrl-C held for that
moment, so a folder never mixes two runs' files.
"""

from __future__ import annotations

import contextlib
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


def write_json(path: str | Path, obj) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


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


class ResultSet:
    """The files of one run's results, replaced together: `path(name)` gives a temporary path to
    write `name` to; leaving the `with` block renames every one onto its name in one short step
    that Ctrl-C cannot split (so a folder holds the previous set or the new one, never a mix), and
    an exception inside the block removes them and leaves the previous set as it was."""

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
            with deferred_signals():
                for name, tmp in self.staged.items():
                    os.replace(tmp, self.folder / name)
            return
        for tmp in self.staged.values():
            tmp.unlink(missing_ok=True)


def prepare_output(*folders: str | Path) -> None:
    """Create each folder, prove it writable, and remove the temporary files a killed write left
    there (`.NAME.*.tmp`); raises ValueError naming the folder and the reason."""
    for folder in folders:
        folder = Path(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            write_text(folder / ".write-probe", "")
            (folder / ".write-probe").unlink()
        except OSError as e:
            raise ValueError(f"cannot write to {str(folder)[:200]!r}: {e.strerror or e}") from None
        for stray in folder.glob(".*.tmp"):
            if stray.is_file():
                stray.unlink()
