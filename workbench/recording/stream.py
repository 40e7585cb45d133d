"""Opening a RecordingStream on a file or a live viewer, with the default blueprint stored.

Targets: a path ending in ``.rrd`` (streamed to disk as it is logged, so a killed run keeps the
steps it wrote; the reader copes with a truncated tail), or a live viewer's gRPC address:
``rerun+http://HOST:PORT/proxy`` (Rerun's own form) or the short ``grpc://HOST:PORT``.
Start a viewer with ``rerun`` (native) or ``rerun --serve-web`` and pass its address.
"""

from __future__ import annotations

import os
import tempfile
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.errors import WorkbenchError
from workbench.recording import paths

if TYPE_CHECKING:  # pragma: no cover
    import rerun as rr
    import rerun.blueprint as rrb

__all__ = [
    "is_live_target",
    "grpc_url",
    "check_reachable",
    "check_writable",
    "open_stream",
    "FILE_FLUSH_SECONDS",
    "LIVE_FLUSH_SECONDS",
]

# Rerun batches logged rows into chunks; each chunk costs about 1 KB of schema in the file. With
# Rerun's default (a chunk every 200 ms) a training step of ~1 s would write one chunk per entity
# per step: 28 KB a step for the scalars alone. Batching for 30 s brings that to ~1.2 KB a step;
# a run killed with SIGKILL loses at most that window (Ctrl-C and normal ends flush everything).
FILE_FLUSH_SECONDS = 30.0
LIVE_FLUSH_SECONDS = 1.0  # a live viewer should update promptly


def is_live_target(target: str | os.PathLike) -> bool:
    s = str(target)
    return s.startswith(("grpc://", "rerun+http://", "rerun+https://", "rerun://"))


def grpc_url(target: str) -> str:
    """``grpc://HOST:PORT`` -> ``rerun+http://HOST:PORT/proxy``; Rerun URLs pass through."""
    if target.startswith("grpc://"):
        rest = target[len("grpc://") :].rstrip("/")
        if not rest:
            raise WorkbenchError(f"{target}: expected grpc://HOST:PORT")
        return f"rerun+http://{rest}/proxy"
    return target


CONNECT_TIMEOUT_S = 3.0


def check_reachable(target: str) -> None:
    """Fail within seconds, with one line, when nothing listens at a live viewer's address.

    Rerun's gRPC sink keeps retrying an unreachable address in the background and then waits for
    it again at exit, so without this a mistyped port costs a stalled run and a delayed exit full
    of Rust log lines."""
    import socket
    from urllib.parse import urlsplit

    url = urlsplit(grpc_url(target).replace("rerun+", "", 1).replace("rerun://", "http://", 1))
    try:
        host, port = url.hostname, url.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise WorkbenchError(f"{target}: expected grpc://HOST:PORT or rerun+http://HOST:PORT/proxy")
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise WorkbenchError(
            f"{target}: no Rerun viewer answers at {host}:{port} ({why}); start one (`sfmwb view` or "
            "`rerun`) or record to a .rrd file"
        ) from None


def check_writable(path: str | os.PathLike) -> Path:
    """Fail now, before any training, if a recording cannot be written at `path`.

    Creates the parent folder if needed and writes (then removes) a probe file beside `path`.
    Raises WorkbenchError naming the path otherwise.
    """
    path = Path(path)
    if path.suffix != ".rrd":
        raise WorkbenchError(f"{path}: a recording file must end in .rrd")
    if path.is_dir():
        raise WorkbenchError(f"{path}: is a folder, not a recording file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise WorkbenchError(f"{path}: cannot write a recording there ({e.strerror or e})") from e
    if path.exists() and not os.access(path, os.W_OK):
        raise WorkbenchError(f"{path}: exists and is not writable")
    return path


def open_stream(
    target: str | os.PathLike,
    run_name: str,
    blueprint: rrb.Blueprint,
    recording_id: str | None = None,
    checked: bool = False,
) -> rr.RecordingStream:
    """A new RecordingStream (never the global one) writing to `target`, blueprint stored.

    target: ``.rrd`` path or live viewer address (module docstring); run_name: the recording's
    name shown in the viewer; checked: `target` is a temporary the caller made beside a path that
    check_writable already accepted (its name need not end in .rrd).
    """
    live = is_live_target(target)
    if live:
        check_reachable(str(target))
    elif not checked:
        target = check_writable(target)
    import rerun as rr

    batcher = rr.ChunkBatcherConfig(
        flush_tick=LIVE_FLUSH_SECONDS if live else FILE_FLUSH_SECONDS, flush_num_bytes=8 * 1024 * 1024
    )
    rec = rr.RecordingStream(
        paths.APP_ID, recording_id=recording_id or uuid.uuid4().hex, batcher_config=batcher
    )
    try:
        if live:
            rec.connect_grpc(grpc_url(str(target)), default_blueprint=blueprint)
        else:
            rec.save(target, default_blueprint=blueprint)
    except Exception as e:  # rerun raises plain exceptions for sink failures
        raise WorkbenchError(f"{target}: cannot open the recording ({e})") from e
    rec.send_recording_name(run_name)
    return rec
