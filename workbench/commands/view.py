"""`sfmwb view FILE.rrd`: look at a recording in Rerun's viewer.

By default serves Rerun's web viewer on 127.0.0.1 and prints the URL to open; Ctrl-C stops it.
``--native`` opens the native viewer instead (needs a display). Live training can be watched
too: start ``rerun`` (native) or ``rerun --serve-web`` and train with
``--record grpc://127.0.0.1:9876``.
"""

from __future__ import annotations

import argparse

from workbench.net_options import check_bindable_host, port_number

NAME = "view"
HELP = "Open a recording (.rrd) in Rerun's web viewer on 127.0.0.1 (or --native)."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.rrd", help="the recording to show")
    p.add_argument("--native", action="store_true", help="open the native viewer (needs a display)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--port", type=port_number, default=0, help="HTTP port of the web viewer (default: a free one)"
    )
    p.add_argument(
        "--grpc-port", type=port_number, default=0, help="gRPC port of the data server (default: a free one)"
    )
    p.add_argument(
        "--renderer",
        choices=["webgpu", "webgl"],
        default=None,
        help="renderer asked for in the URL (webgl for software rendering, e.g. headless browsers)",
    )


def _stop_on_sigterm() -> None:
    """SIGTERM (kill, systemd, a CI runner) ends the command like Ctrl-C: the `finally` below
    stops the viewer server instead of leaving it listening."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def run(args: argparse.Namespace) -> int:
    import time

    if not getattr(args, "native", False):
        check_bindable_host(args.host)

    from workbench.recording.viewer import (
        native_viewer_command,
        start_server_process,
        start_web_viewer,
        stop_process_group,
    )

    _stop_on_sigterm()
    if args.native:
        proc = start_server_process(native_viewer_command(args.file))
        try:
            return proc.wait()
        except KeyboardInterrupt:
            return 0
        finally:
            stop_process_group(proc)
    viewer = start_web_viewer(
        args.file, host=args.host, web_port=args.port or None, grpc_port=args.grpc_port or None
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
