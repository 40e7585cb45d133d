"""Atomic writes: write to a temporary name beside the target, then rename.

A killed run therefore never leaves a file (or a scene folder) that looks whole but is not:
either the old content, or nothing, or the complete new content is there.

Temporary names carry the writer's process id (``.NAME.PID.XXXX.tmp``, ``.NAME.PID.XXXX.partial``)
so that :func:`remove_stale_temporaries` can remove what a killed writer left behind without
touching the files of a writer that is still running. Files and folders get the permissions an
ordinary ``open()`` / ``mkdir()`` would give them (0666 / 0777 less the umask), not mkstemp's 0600.
A failed write (disk full, permission denied, a folder in the way) raises WorkbenchError naming
the file and what went wrong, and leaves no temporary behind.

Every write of a target first removes the temporaries of that same target that a killed writer
left beside it (:func:`remove_stale_temporaries`, its folder listed once per process), so the
next writer of a place clears what a kill -9 left there; readers never see them (they read the
target name only). A folder is replaced in one step where Linux can swap two names
(``renameat2`` with ``RENAME_EXCHANGE``): a reader sees the old folder or the new one, never
none. Tests set ``SFMWB_TEST_KILL_AT=<target name or fnmatch pattern>`` to have the process kill
itself (SIGKILL) just before the temporary of that target is renamed into place: a kill exactly
mid-write.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import re
import shutil
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from workbench.errors import WorkbenchError

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_save_torch",
    "atomic_save_npz",
    "atomic_directory",
    "load_torch_file",
    "write_error",
    "process_umask",
    "check_file_target",
    "remove_stale_temporaries",
    "removed_if_left_empty",
    "is_own_temporary",
]

# .NAME.PID.RANDOM.tmp / .partial (RANDOM: mkstemp's 8 characters, or "old" for a folder being
# replaced), and the pid-less names of earlier versions. A cleanup takes only those whose NAME is
# one its caller writes, so that a user's own `.notes.1.x.tmp` is never taken for debris.
_TEMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.)?(?:[a-z0-9_]{8}|old)\.(?P<kind>tmp|partial)$")


def process_umask() -> int:
    """The process umask, read without changing it where /proc allows."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _test_kill_point(target: Path) -> None:
    """SIGKILL this process here when SFMWB_TEST_KILL_AT (a name, or an fnmatch pattern) matches
    `target`'s name: the kill tests' hook, read by nothing else."""
    pattern = os.environ.get("SFMWB_TEST_KILL_AT")
    if pattern:
        import fnmatch
        import signal

        if fnmatch.fnmatchcase(target.name, pattern):
            os.kill(os.getpid(), signal.SIGKILL)


# folder -> {target name: its temporaries} as first listed in this process (bounded: a long-lived
# process such as the app writes into a few folders only, a command into some dozens)
_LISTED: dict[str, dict[str, list[str]]] = {}
_LISTED_LOCK = threading.Lock()


def _clear_stale(target: Path) -> None:
    """Before a write of `target`: remove the temporaries of `target` a killed writer left in its
    folder. The folder is listed once per process, so writing many files into one folder stays
    linear; the (rare) folder with debris of this name is listed again by the removal."""
    folder = str(target.parent)
    with _LISTED_LOCK:
        found = _LISTED.get(folder)
        if found is None:
            found = {}
            try:
                entries = os.listdir(folder)
            except OSError:
                entries = []
            for name in entries:
                m = _TEMP_RE.match(name)
                if m is not None:
                    found.setdefault(m.group("name"), []).append(name)
            if len(_LISTED) >= 256:
                _LISTED.clear()
            _LISTED[folder] = found
        stale = found.pop(target.name, None)
    if stale:
        remove_stale_temporaries(target.parent, {target.name})


def write_error(path: str | os.PathLike, e: OSError) -> WorkbenchError:
    """A one-line WorkbenchError for a failed write of `path` (disk full, permissions, ...)."""
    reason = e.strerror or str(e) or type(e).__name__
    if e.errno == errno.ENOSPC:
        reason = "no space left on device"
    elif e.errno == errno.EDQUOT:
        reason = "disk quota exceeded"
    elif isinstance(e, IsADirectoryError):
        reason = "is a folder, not a file"
    other = getattr(e, "filename", None)
    where = ""
    if other:
        inner = Path(str(other)).name
        if inner not in (Path(path).name, "") and not inner.startswith(f".{Path(path).name}."):
            where = f" (writing {inner})"
    return WorkbenchError(f"{path}: cannot write: {reason}{where}")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def check_file_target(path: str | os.PathLike) -> None:
    """WorkbenchError unless `path` can be written as a file: not a folder, in a folder (call it
    before a long computation whose result goes there)."""
    path = Path(path)
    if path.is_dir():
        raise WorkbenchError(f"{path}: is a folder; give a file name (e.g. {path / 'out.json'})")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise WorkbenchError(f"{path}: cannot write: {parent} is a file, not a folder")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary file in the same folder, fsync, rename)."""
    path = Path(path)
    check_file_target(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _clear_stale(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~process_umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        _test_kill_point(path)
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        if isinstance(e, OSError):
            raise write_error(path, e) from None
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def figure_png(fig: Any, dpi: int = 110) -> bytes:
    """A matplotlib figure as PNG bytes, the figure closed (the scripts' plots are written with
    atomic_write_bytes, so a killed script never leaves half a PNG)."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def atomic_save_torch(path: str | os.PathLike, obj: Any) -> Path:
    """`torch.save` to memory, then an atomic write, so a kill mid-save leaves the old file."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load_torch_file(path: str | os.PathLike, what: str = "torch file") -> Any:
    """`torch.load(path, weights_only=True)` on the CPU, as the counterpart of atomic_save_torch.

    Only weights are loaded: tensors, numbers, strings and containers of them. A file that holds
    other pickled Python objects is refused, since unpickling those could run code from the
    file: "<path>: refused: this file holds pickled Python objects ...". The message does not
    repeat torch's advice to load it with weights_only=False. A missing or unreadable file
    (truncated, text, not a torch file) raises WorkbenchError "<path>: <what> missing" /
    "<path>: not a readable <what> ..."."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise WorkbenchError(f"{path}: is a folder, not a {what}")
    if not path.is_file():
        raise WorkbenchError(f"{path}: {what} missing")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except MemoryError:
        raise WorkbenchError(f"{path}: not a readable {what} (too large to load)") from None
    except Exception as e:  # pickle, zip, KeyError (a text file), ValueError, OSError, ...
        if "Unsupported global" in str(e):  # pickled objects beyond tensors and containers
            raise WorkbenchError(
                f"{path}: refused: this file holds pickled Python objects that could run code when "
                f"loaded; only weights are loaded from a {what} (tensors, numbers, strings and "
                "containers of them)"
            ) from None
        detail = str(e).splitlines()[0][:200] if str(e) else ""
        raise WorkbenchError(f"{path}: not a readable {what} ({type(e).__name__}: {detail})") from None


def atomic_save_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_npz_arrays(path: str | os.PathLike, keys: tuple[str, ...], what: str, hint: str = "") -> dict:
    """The arrays `keys` of an existing .npz (no pickles), the counterpart of atomic_save_npz.
    WorkbenchError "<path>: not a <what> (arrays [...] missing)<hint>" or "<path>: unreadable
    <what> (<error type>)<hint>" for a file without them or a damaged one."""
    import numpy as np

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise WorkbenchError(f"{path}: not a {what} (arrays {missing} missing){hint}")
            return {k: z[k] for k in keys}
    except WorkbenchError:
        raise
    except Exception as e:  # zipfile / format / OS errors of a damaged file
        raise WorkbenchError(f"{path}: unreadable {what} ({type(e).__name__}){hint}") from None


@contextlib.contextmanager
def atomic_directory(final: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside `final`; on success it is renamed to `final`.

    On an exception the temporary folder is removed and `final` is untouched (an OSError, e.g.
    a full disk, becomes a WorkbenchError naming `final`). With `overwrite=True` an existing
    `final` is replaced only once the new one is complete.
    """
    final = Path(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        _clear_stale(final)
        tmp = Path(
            tempfile.mkdtemp(prefix=f".{final.name}.{os.getpid()}.", suffix=".partial", dir=final.parent)
        )
        os.chmod(tmp, 0o777 & ~process_umask())
    except OSError as e:
        raise write_error(final, e) from None
    try:
        yield tmp
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise write_error(final, e) from None
        if isinstance(e, WorkbenchError) and str(tmp) in str(e):  # name the folder the user sees
            raise WorkbenchError(str(e).replace(str(tmp), str(final))) from None
        raise
    from workbench.interrupts import deferred

    old = None
    try:
        _test_kill_point(final)
        if final.exists():
            if not overwrite:
                raise FileExistsError(f"{final} exists")
            if not (final.is_dir() and not final.is_symlink() and _exchange(tmp, final)):
                # two renames; a Ctrl-C or SIGTERM waits for both
                old = final.with_name(f".{final.name}.{os.getpid()}.old.partial")
                with deferred():
                    shutil.rmtree(old, ignore_errors=True)
                    os.replace(final, old)
                    os.replace(tmp, final)
        else:
            os.replace(tmp, final)
    except BaseException as e:  # an error or an interrupt: the old folder (or none) stays
        if old is not None and old.exists() and not final.exists():
            with contextlib.suppress(OSError):
                os.replace(old, final)
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        if isinstance(e, OSError) and not isinstance(e, FileExistsError):
            raise write_error(final, e) from None
        raise
    # after an exchange the temporary name holds the old folder; after two renames `old` does
    shutil.rmtree(tmp, ignore_errors=True)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(final.parent)


def _exchange(a: Path, b: Path) -> bool:
    """Swap the names `a` and `b` in one step (Linux renameat2 RENAME_EXCHANGE) -> whether it was
    done; False where the system or the file system cannot (then nothing changed)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # glibc before 2.28
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def removed_if_left_empty(folder: str | os.PathLike) -> Iterator[Path]:
    """For a command that writes into `folder`: if the block fails (an error, Ctrl-C, SIGTERM)
    and `folder` did not exist before it and is empty after it, `folder` is removed, so that a
    failed command leaves no empty folder the user did not have. Anything in it is kept."""
    folder = Path(folder)
    existed = os.path.lexists(folder)
    try:
        yield folder
    except BaseException:
        if not existed:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty
        raise


def is_own_temporary(name: str) -> bool:
    """Whether a file name is one this module makes for an atomic write (``.NAME.PID.XXXXXXXX.tmp``)."""
    return _TEMP_RE.match(name) is not None


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike, names: Any) -> list[Path]:
    """Remove the temporary files and folders (``.NAME.PID.XXXXXXXX.tmp`` / ``.partial``) that a
    killed atomic write left in `folder` (not below it). Those of a writer that is still
    running (its pid is alive) are kept. `names`: the target names the caller itself writes (a
    collection, e.g. a run's last.pt, or a predicate on the name): nothing else is touched.
    Returns what was removed."""
    ours = names if callable(names) else (lambda name, names=frozenset(names): name in names)
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        m = _TEMP_RE.match(p.name)
        if m is None or not ours(m.group("name")):
            continue
        pid = m.group("pid")
        if pid is not None and _pid_alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p)
    return removed
