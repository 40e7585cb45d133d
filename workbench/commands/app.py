"""`sfmwb app`: the viser workbench app (scrub sequences, compare models, find failure cases)."""

from __future__ import annotations

import argparse

from workbench.cli_types import existing_dir, existing_file, existing_path, int_range, named_path
from workbench.net_options import add_host_options, port_number, serving_host

NAME = "app"
HELP = "open the viser workbench app: scrub a dataset, compare models, find failure cases, open recordings"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data", required=True, type=existing_dir, help="dataset root (sequence folders) or one scene folder"
    )
    p.add_argument(
        "--model",
        action="append",
        type=named_path(existing_path),
        default=[],
        metavar="NAME=PATH",
        help="a model: a checkpoint (this project's or an imported SfmLearner-Pytorch one) or a predictions "
        "folder (depth.npy, frames.txt, poses/); repeat for several",
    )
    p.add_argument(
        "--recording",
        action="append",
        type=existing_file,
        default=[],
        metavar="FILE.rrd",
        help="a training or evaluation recording to scrub; repeat for several",
    )
    p.add_argument(
        "--eval",
        action="append",
        type=named_path(existing_file),
        default=[],
        metavar="NAME=REPORT.json",
        help="per-frame metrics of model NAME from its `sfmwb eval depth --json` report instead of the "
        "app's own; repeat for several",
    )
    add_host_options(p)
    p.add_argument("--port", type=port_number, default=8080, help="port (the next free one is used if taken)")
    p.add_argument(
        "--snippet-length", type=int_range(3), default=3, help="frames per snippet, odd (default 3)"
    )
    p.add_argument("--stride", type=int_range(1), default=1, help="frame stride within a snippet (default 1)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    host = serving_host(args)  # before loading anything: a bad or remote address is one line at once

    import cv2

    # the app's images are small: OpenCV's thread pool costs more than it gains, and on a busy
    # machine its threads wait for cores (measured: colour maps 13 ms -> 3 ms a call)
    cv2.setNumThreads(1)
    from workbench.app.server import AppConfig, WorkbenchApp, load_inputs, serve
    from workbench.named_paths import split_named_path

    config = AppConfig(
        data=Path(args.data),
        models=tuple(split_named_path(m, "--model") for m in args.model),
        recordings=tuple(Path(r) for r in args.recording),
        evals=tuple(split_named_path(e, "--eval") for e in args.eval),
        host=host,
        port=args.port,
        snippet_length=args.snippet_length,
        stride=args.stride,
    )
    inputs = load_inputs(config)
    app = WorkbenchApp(inputs, host=config.host, port=config.port).start()
    serve(app, ready=lambda url: print(f"sfmwb app: open {url}  (Ctrl-C stops)", flush=True))
    return 0
