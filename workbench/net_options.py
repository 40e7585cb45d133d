"""`--host` / `--port` / `--allow-remote` of the commands that serve (view, app).

Nothing listens beyond this machine unless asked twice: the default host is 127.0.0.1, and a
host that is not a loopback address (``0.0.0.0``, a LAN address, a name resolving to one) also
needs ``--allow-remote``; otherwise the command stops with one line before any server starts.
With the flag it says, in one line, that the server has no authentication. The servers
(viser's, Rerun's) have none: whoever reaches the port sees the data and what the app opens.

:func:`add_host_options` declares the options, :func:`serving_host` checks them; both commands
go through the pair. The checks run before any server starts, so that a bad value is one line
at once instead of a thread traceback or a server waiting forever.
"""

from __future__ import annotations

import argparse
import ipaddress
import socket
import sys

from workbench.cli_types import int_range, text
from workbench.errors import WorkbenchError

__all__ = [
    "port_number",
    "host_name",
    "add_host_options",
    "serving_host",
    "resolve_host",
    "is_loopback_host",
    "check_bindable_host",
]

port_number = int_range(0, 65535, note="0: a free one")
"""argparse type: a TCP port 0..65535 (0: any free one)."""

host_name = text("a host name or IP address")
"""argparse type of --host (resolved and checked by :func:`serving_host`)."""

DEFAULT_HOST = "127.0.0.1"


def add_host_options(p: argparse.ArgumentParser) -> None:
    """--host (default 127.0.0.1) and --allow-remote, checked together by :func:`serving_host`."""
    p.add_argument(
        "--host",
        type=host_name,
        default=DEFAULT_HOST,
        help=f"address to bind (default {DEFAULT_HOST}: this machine only; an address other machines "
        "can reach, e.g. 0.0.0.0, needs --allow-remote too)",
    )
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="let --host be an address other machines can reach; the server has no authentication, "
        "so anyone who can reach the port sees what it serves",
    )


def resolve_host(host: str, option: str = "--host") -> list[tuple]:
    """getaddrinfo's answers for `host` (no lookup beyond the resolver's own); WorkbenchError
    naming the option when it does not resolve."""
    try:
        return socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise WorkbenchError(f"{option} {host}: cannot resolve it ({e})") from None


def is_loopback_host(host: str, option: str = "--host") -> bool:
    """Whether every address `host` resolves to is a loopback one (127.0.0.0/8, ::1): a server
    bound there cannot be reached from another machine. 0.0.0.0 and :: (every interface) are not."""
    addresses = {info[4][0] for info in resolve_host(host, option)}
    return bool(addresses) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addresses)


def serving_host(args: argparse.Namespace, option: str = "--host", warn=None) -> str:
    """The checked --host of a serving command (its ``host`` and ``allow_remote``): it resolves,
    this machine can bind it, and it is a loopback address unless --allow-remote was given,
    in which case a one-line warning goes to `warn` (default: stderr). WorkbenchError otherwise."""
    host = args.host
    if not is_loopback_host(host, option):
        if not getattr(args, "allow_remote", False):
            raise WorkbenchError(
                f"{option} {host}: refused: it would serve beyond this machine, and the server has no "
                "authentication; pass --allow-remote as well to mean it"
            )
        check_bindable_host(host, option)
        message = (
            f"warning: {option} {host} with --allow-remote: other machines can connect, and the server "
            "has no authentication (anyone who reaches the port sees what it serves)"
        )
        if warn is None:
            print(message, file=sys.stderr, flush=True)
        else:
            warn(message)
        return host
    check_bindable_host(host, option)
    return host


def check_bindable_host(host: str, option: str = "--host") -> None:
    """Raise WorkbenchError unless `host` resolves (no lookup beyond the resolver's own) and this
    machine can bind a socket to it (an address of another machine cannot be bound). Binding
    sends nothing; the socket is closed at once."""
    last = None
    for family, kind, proto, _, addr in resolve_host(host, option):
        with socket.socket(family, kind, proto) as s:
            try:
                s.bind(addr[:2] if family == socket.AF_INET else addr)
                return
            except OSError as e:
                last = e
    reason = last.strerror if last else "no address"
    raise WorkbenchError(f"{option} {host}: cannot bind to it on this machine ({reason})")
