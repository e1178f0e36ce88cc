"""Atomic file creation: write under a temporary name in the same directory, then rename.

``os.replace`` within one directory is atomic on POSIX, so a reader (or a killed run) sees either no
file or the complete file under the final name, never a truncated one.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path


def temporary_sibling(path: str | Path) -> Path:
    """A hidden temporary path beside ``path`` that keeps its suffix (writers choose the format by
    suffix): ``dir/.name.tmp-<pid>.vti`` for ``dir/name.vti``."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Context manager yielding a temporary path to write; on success it is renamed to ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched (absent if it did
    not exist). Parent directories are created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # flush the data to disk before the rename makes it visible
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically. Returns the final path."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
    return Path(path)
