"""Serving a recording in Rerun's own web viewer, or opening the native viewer.

Rerun's viewer binary (shipped in rerun-sdk, run as ``python -m rerun``) does the work:
``--web-viewer FILE --bind 127.0.0.1`` hosts the web viewer over HTTP and the recording over
gRPC. The page to open is :func:`viewer_url`. No Rerun Python import here: it is a subprocess.
"""

from __future__ import annotations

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

__all__ = ["WebViewer", "free_port", "viewer_url", "start_web_viewer", "native_viewer_command"]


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


def _check_recording(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: no such recording file")
    with open(path, "rb") as f:
        head = f.read(4)
    if not head.startswith(b"RRF"):
        raise WorkbenchError(f"{path}: not a Rerun recording (.rrd)")
    return path


@dataclass
class WebViewer:
    """A running ``rerun --web-viewer`` process. Use as a context manager or call stop()."""

    process: subprocess.Popen
    host: str
    web_port: int
    grpc_port: int

    def url(self, renderer: str | None = None) -> str:
        return viewer_url(self.host, self.web_port, self.grpc_port, renderer)

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Block until the HTTP server answers; WorkbenchError if the process died or timed out."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise WorkbenchError(f"the Rerun viewer exited with status {self.process.returncode}")
            try:
                with urllib.request.urlopen(f"http://{self.host}:{self.web_port}/", timeout=1) as r:
                    if r.status == 200:
                        return
            except OSError:
                time.sleep(0.2)
        raise WorkbenchError(
            f"the Rerun web viewer did not answer on port {self.web_port} within {timeout:.0f} s"
        )

    def stop(self, timeout: float = 5.0) -> int:
        """Stop the viewer (SIGINT, then SIGTERM, then SIGKILL) and return its exit status."""
        p = self.process
        if p.poll() is None:
            for sig in (signal.SIGINT, signal.SIGTERM):
                p.send_signal(sig)
                try:
                    return p.wait(timeout)
                except subprocess.TimeoutExpired:
                    continue
            p.kill()
        return p.wait()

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
    web_port = web_port or free_port(host)
    grpc_port = grpc_port or free_port(host)
    if web_port == grpc_port:
        raise WorkbenchError(f"web and gRPC ports must differ (both {web_port})")
    cmd = [
        sys.executable, "-m", "rerun", str(path), "--web-viewer", "--bind", host,
        "--port", str(grpc_port), "--web-viewer-port", str(web_port), "--hide-welcome-screen",
    ]  # fmt: skip
    env = dict(os.environ, BROWSER="true")  # the viewer would try to open a browser: a no-op
    out = subprocess.DEVNULL if quiet else None
    # its own process group: a Ctrl-C in the terminal reaches us, and we stop it cleanly
    proc = subprocess.Popen(cmd, stdout=out, stderr=out, env=env, start_new_session=True)
    return WebViewer(proc, host, web_port, grpc_port)


def native_viewer_command(path: str | os.PathLike) -> list[str]:
    """The command that opens `path` in the native viewer (needs a display)."""
    return [sys.executable, "-m", "rerun", str(_check_recording(path))]
