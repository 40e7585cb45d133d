"""Serving a recording in Rerun's own web viewer, or opening the native viewer.

Rerun's viewer binary (shipped in rerun-sdk, run as ``python -m rerun``) does the work:
``--web-viewer FILE --bind 127.0.0.1`` hosts the web viewer over HTTP and the recording over
gRPC. The page to open is :func:`viewer_url`. No Rerun Python import here: it is a subprocess.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from workbench.errors import WorkbenchError

__all__ = [
    "WebViewer",
    "free_port",
    "viewer_url",
    "start_web_viewer",
    "native_viewer_command",
    "recording_problem",
    "check_port_free",
    "rerun_command",
    "start_server_process",
    "stop_process_group",
]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now on `host`."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def viewer_url(host: str, web_port: int, grpc_port: int, renderer: str | None = None) -> str:
    """The web viewer page that loads the served recording. renderer: None (the browser's
    default, WebGPU where it has it) or 'webgl' (software rendering, headless browsers)."""
    data = f"rerun+http://{host}:{grpc_port}/proxy"
    query = {"url": data}
    if renderer:
        query["renderer"] = renderer
    return f"http://{host}:{web_port}/?" + urllib.parse.urlencode(query)


RRD_HEADER = 12  # b"RRF2", 4 version bytes, 4 encoding-option bytes
_END = 0  # message kind that closes a stream (its payload is the stream's manifest)


def recording_problem(path: Path) -> str | None:
    """Why the recording at `path` looks incomplete (a message cut off, no end marker), or None.
    Reads only the 16-byte message headers of the .rrd stream (kind, length), never payloads."""
    import struct

    size = path.stat().st_size
    with open(path, "rb") as f:
        offset = RRD_HEADER
        messages = 0
        while offset + 16 <= size:
            f.seek(offset)
            kind, length = struct.unpack("<QQ", f.read(16))
            if offset + 16 + length > size:
                return (
                    f"truncated: message {messages + 1} at byte {offset} needs {length} bytes, "
                    f"the file ends {size - offset - 16} bytes later"
                )
            offset += 16 + length
            messages += 1
            if kind == _END:
                return None
        if messages == 0:
            return "holds no data (a header only)"
        return (
            f"not closed: {messages} messages and no end marker (still being written, or its "
            "writer was killed; the viewer shows what is there)"
        )


def _check_recording(path: str | os.PathLike, warn=None) -> Path:
    """The recording's path; WorkbenchError when it is not one, a warning (through `warn`,
    default stderr) when it looks truncated or unfinished."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: no such recording file")
    with open(path, "rb") as f:
        head = f.read(RRD_HEADER)
    if not head.startswith(b"RRF"):
        raise WorkbenchError(f"{path}: not a Rerun recording (.rrd)")
    if len(head) < RRD_HEADER:
        raise WorkbenchError(
            f"{path}: truncated Rerun recording ({len(head)} bytes, less than its {RRD_HEADER}-byte header)"
        )
    problem = recording_problem(path)
    if problem is not None:
        msg = f"warning: {path}: {problem}"
        if warn is None:
            print(msg, file=sys.stderr, flush=True)
        else:
            warn(msg)
    return path


def check_port_free(host: str, port: int, flag: str) -> None:
    """WorkbenchError naming `flag` when `port` on `host` is taken (by another server)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as e:
            raise WorkbenchError(
                f"{flag} {port}: {host}:{port} is already in use ({e.strerror}); "
                f"pick another {flag}, or leave it out for a free one"
            ) from None


def rerun_command() -> list[str]:
    """The Rerun viewer binary shipped in rerun-sdk (rerun_cli/rerun) run directly, so that the
    server is one process we can stop; `python -m rerun` (a wrapper that starts the binary as
    its child) where the binary is not found."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        for folder in spec.submodule_search_locations:
            exe = Path(folder) / "rerun"
            if exe.is_file() and os.access(exe, os.X_OK):
                return [str(exe)]
    return [sys.executable, "-m", "rerun"]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """preexec_fn: the child gets SIGTERM when its parent dies, even by SIGKILL (Linux
    prctl(PR_SET_PDEATHSIG); a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def start_server_process(cmd: list[str], **popen) -> subprocess.Popen:
    """Start a child server in its own process group (so that stopping it reaches every process
    it starts, and a Ctrl-C in the terminal reaches only us) that dies with this process."""
    return subprocess.Popen(cmd, start_new_session=True, preexec_fn=_die_with_parent, **popen)


def stop_process_group(p: subprocess.Popen, timeout: float = 5.0) -> int:
    """Stop `p` and its process group: SIGINT, then SIGTERM, then SIGKILL; its exit status."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if p.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, sig)
        try:
            p.wait(timeout)
            break
        except subprocess.TimeoutExpired:
            continue
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, signal.SIGKILL)  # anything the server started and left in its group
    return p.wait()


@dataclass
class WebViewer:
    """A running ``rerun --web-viewer`` process. Use as a context manager or call stop()."""

    process: subprocess.Popen
    host: str
    web_port: int
    grpc_port: int
    log: object = None  # a temporary file with the server's stderr, or None

    def url(self, renderer: str | None = None) -> str:
        return viewer_url(self.host, self.web_port, self.grpc_port, renderer)

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Block until the HTTP server answers; WorkbenchError if the process died or timed out."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise WorkbenchError(
                    f"the Rerun viewer exited with status {self.process.returncode}{self._last_words()}"
                )
            try:
                with urllib.request.urlopen(f"http://{self.host}:{self.web_port}/", timeout=1) as r:
                    if r.status == 200:
                        return
            except OSError:
                time.sleep(0.2)
        raise WorkbenchError(
            f"the Rerun web viewer did not answer on port {self.web_port} within {timeout:.0f} s"
        )

    def _last_words(self) -> str:
        log = self.log
        if log is None:
            return ""
        with contextlib.suppress(OSError):
            log.seek(0)
            lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
            if lines:
                return f": {lines[-1][:300]}"
        return ""

    def stop(self, timeout: float = 5.0) -> int:
        """Stop the viewer and everything in its process group (SIGINT, then SIGTERM, then
        SIGKILL) and return its exit status."""
        code = stop_process_group(self.process, timeout)
        if self.log is not None:
            self.log.close()
        return code

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_web_viewer(
    path: str | os.PathLike,
    host: str = "127.0.0.1",
    web_port: int | None = None,
    grpc_port: int | None = None,
    quiet: bool = True,
) -> WebViewer:
    """Serve `path` in Rerun's web viewer on `host` (ports: free ones unless given)."""
    path = _check_recording(path)
    if web_port and grpc_port and web_port == grpc_port:
        raise WorkbenchError(f"web and gRPC ports must differ (both {web_port})")
    if web_port:
        check_port_free(host, web_port, "--port")
    if grpc_port:
        check_port_free(host, grpc_port, "--grpc-port")
    web_port = web_port or free_port(host)
    grpc_port = grpc_port or free_port(host)
    while grpc_port == web_port:
        grpc_port = free_port(host)
    cmd = [
        *rerun_command(), str(path), "--web-viewer", "--bind", host,
        "--port", str(grpc_port), "--web-viewer-port", str(web_port), "--hide-welcome-screen",
    ]  # fmt: skip
    env = dict(os.environ, BROWSER="true")  # the viewer would try to open a browser: a no-op
    import tempfile

    log = tempfile.TemporaryFile() if quiet else None  # its last line explains an early exit
    out = subprocess.DEVNULL if quiet else None
    proc = start_server_process(cmd, stdout=out, stderr=log, env=env)
    return WebViewer(proc, host, web_port, grpc_port, log)


def native_viewer_command(
    path: str | os.PathLike, host: str = "127.0.0.1", grpc_port: int | None = None
) -> list[str]:
    """The command that opens `path` in the native viewer (needs a display). The viewer also
    runs a gRPC server (Rerun's default: 0.0.0.0:9876, every interface); here it binds `host`
    on `grpc_port` (checked free) or a free port, so that it listens where the web viewer would."""
    path = _check_recording(path)
    if grpc_port:
        check_port_free(host, grpc_port, "--grpc-port")
    port = grpc_port or free_port(host)
    return [*rerun_command(), str(path), "--bind", host, "--port", str(port)]
