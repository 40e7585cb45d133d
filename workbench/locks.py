"""One writer per output: an exclusive lock on a folder while a command writes into it.

The lock is ``flock``, which the kernel releases when the holder exits, is killed or crashes, so
a dead writer never leaves a folder locked; a second writer is refused at once (no waiting) with
one line naming the folder. By default the folder itself is locked (its directory descriptor), so
nothing is added to it. Two kinds of writer that may share a folder (the five-point and the flow
caches of one dataset) lock a file of their own in it instead, ``lock_name``, which holds the
holder's pid and stays after it ends (deleting it could let two writers lock two files).
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

from workbench.errors import WorkbenchError

__all__ = ["output_lock"]


@contextlib.contextmanager
def output_lock(folder: str | os.PathLike, command: str, lock_name: str | None = None) -> Iterator[Path]:
    """Hold the exclusive lock of `folder` (created if missing) for the block; `command` names the
    writer in the refusal ("sfmwb train"). Raises WorkbenchError if another process holds it."""
    import fcntl

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if lock_name is None:
            fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        else:
            fd = os.open(folder / lock_name, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        from workbench.atomic import write_error

        raise write_error(folder, e) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            holder = ""
            if lock_name is not None:
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
                holder = f" (pid {pid})" if pid else ""
            raise WorkbenchError(
                f"{folder}: another {command}{holder} is writing here; wait for it to end, or use "
                "another folder"
            ) from None
        if lock_name is not None:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield folder
    finally:
        os.close(fd)  # releases the lock
