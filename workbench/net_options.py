"""`--host` / `--port` of the commands that serve (view, app): checked before any server starts,
so that a bad value is one line at once instead of a thread traceback or a server waiting forever."""

from __future__ import annotations

import argparse
import socket

from workbench.errors import WorkbenchError

__all__ = ["port_number", "check_bindable_host"]


def port_number(text: str) -> int:
    """argparse type: a TCP port 0..65535 (0: any free one)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0..65535 (0: a free one), got {port}")
    return port


def check_bindable_host(host: str, option: str = "--host") -> None:
    """Raise WorkbenchError unless `host` resolves (no lookup beyond the resolver's own) and this
    machine can bind a socket to it (an address of another machine cannot be bound)."""
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise WorkbenchError(f"{option} {host}: cannot resolve it ({e})") from None
    last = None
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            try:
                s.bind(addr[:2] if family == socket.AF_INET else addr)
                return
            except OSError as e:
                last = e
    reason = last.strerror if last else "no address"
    raise WorkbenchError(f"{option} {host}: cannot bind to it on this machine ({reason})")
