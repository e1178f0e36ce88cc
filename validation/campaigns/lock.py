"""One campaign per output folder: :func:`output_folder_lock` holds ``<out>/.campaign.lock``
(``fcntl.flock``, exclusive, non-blocking) for the whole of :func:`~.run.run_campaign`, with the
holder's pid, host, start time and command line written into it; a second campaign on the same
folder is refused at once with :class:`OutputFolderInUse` naming that pid.

The kernel drops a ``flock`` when the process holding it dies, however it dies (SIGKILL
included): a stale lock file never blocks anyone, so it is never deleted (deleting it would let two
processes lock two different files of the same name). Worker processes do not inherit it (Python
opens files non-inheritable, and the spawn start method passes no other descriptors). Where there
is no ``fcntl`` (Windows) nothing is locked.
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from datetime import datetime
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: no flock; one campaign per output folder is then the user's care
    fcntl = None

LOCK_FILE = ".campaign.lock"


class OutputFolderInUse(RuntimeError):
    """Another campaign holds the output folder's lock. ``holder``: what it wrote into the lock
    file (pid, host, started, argv; empty if it could not be read)."""

    def __init__(self, folder: Path, holder: dict):
        self.folder = Path(folder)
        self.holder = holder
        pid = holder.get("pid", "unknown")
        where = holder.get("host")
        when = holder.get("started", "at an unknown time")
        on = f" on {where}" if where and where != socket.gethostname() else ""
        super().__init__(f"output folder {self.folder} is in use by campaign pid {pid}{on} "
                         f"(started {when}): wait for it or use another --out")


def _read_holder(fd: int) -> dict:
    """The holder's record; a holder that has just taken the lock may not have written it yet."""
    for _ in range(20):
        try:
            text = os.pread(fd, 4096, 0).decode("utf-8", errors="replace")
            holder = json.loads(text) if text.strip() else None
        except (OSError, ValueError):
            holder = None
        if isinstance(holder, dict):
            return holder
        time.sleep(0.01)
    return {}


@contextlib.contextmanager
def output_folder_lock(folder: str | Path):
    """Hold the lock of ``folder`` (which must exist) for the ``with`` block, or raise
    :class:`OutputFolderInUse` at once if another campaign (process, or another ``with`` in this
    one) holds it."""
    folder = Path(folder)
    if fcntl is None:
        yield folder
        return
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputFolderInUse(folder, _read_holder(fd)) from None
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": datetime.now().astimezone().isoformat(timespec="seconds"), "argv": sys.argv}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        try:
            yield folder
        finally:
            os.ftruncate(fd, 0)  # a later reader in the window before the next holder writes sees no stale pid
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
