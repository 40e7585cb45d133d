"""`sfmwb view FILE.rrd`: look at a recording in Rerun's viewer.

By default serves Rerun's web viewer on 127.0.0.1 and prints the URL to open; Ctrl-C stops it.
``--native`` opens the native viewer instead (needs a display); its data server binds ``--host``
as well. A host other machines can reach needs ``--allow-remote`` too (workbench.net_options).
Live training can be watched too: start ``rerun`` (native) or ``rerun --serve-web`` and train
with ``--record grpc://127.0.0.1:9876``.
"""

from __future__ import annotations

import argparse

from workbench.cli_types import existing_file
from workbench.net_options import add_host_options, port_number, serving_host

NAME = "view"
HELP = "Open a recording (.rrd) in Rerun's web viewer on 127.0.0.1 (or --native)."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.rrd", type=existing_file, help="the recording to show")
    p.add_argument(
        "--native",
        action="store_true",
        help="open the native viewer (needs a display); its data server binds --host too",
    )
    add_host_options(p)
    p.add_argument(
        "--port", type=port_number, default=0, help="HTTP port of the web viewer (default: a free one)"
    )
    p.add_argument(
        "--grpc-port",
        type=port_number,
        default=0,
        help="gRPC port of the data server, the native viewer's too (default: a free one)",
    )
    p.add_argument(
        "--renderer",
        choices=["webgpu", "webgl"],
        default=None,
        help="renderer asked for in the URL (webgl for software rendering, e.g. headless browsers)",
    )


def run(args: argparse.Namespace) -> int:
    import time

    from workbench.errors import WorkbenchError

    if args.native and args.port:
        raise WorkbenchError(
            f"--port {args.port}: the web viewer's HTTP port; the native viewer has none (its data "
            "server's is --grpc-port)"
        )
    host = serving_host(args)  # before any server starts: one line, nothing listening

    from workbench.recording.viewer import (
        native_viewer_command,
        start_server_process,
        start_web_viewer,
        stop_process_group,
    )

    # SIGTERM ends the command as Ctrl-C does (workbench.cli.main): the `finally` blocks stop the server
    if args.native:
        proc = start_server_process(
            native_viewer_command(args.file, host=host, grpc_port=args.grpc_port or None)
        )
        try:
            return proc.wait()
        except KeyboardInterrupt:
            return 0
        finally:
            stop_process_group(proc)
    viewer = start_web_viewer(
        args.file, host=host, web_port=args.port or None, grpc_port=args.grpc_port or None
    )
    try:
        viewer.wait_ready()
        print(f"Rerun web viewer for {args.file}:", flush=True)
        print(f"  {viewer.url(args.renderer)}", flush=True)
        print("Ctrl-C to stop.", flush=True)
        while viewer.process.poll() is None:
            time.sleep(0.5)
        return int(viewer.process.returncode or 0)
    except KeyboardInterrupt:
        print("stopping the viewer", flush=True)
        return 0
    finally:
        viewer.stop()
