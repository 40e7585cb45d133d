"""The `sfmwb` command: one entry point, a subcommand per module in workbench.commands."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import signal
import sys

from workbench import __version__, commands
from workbench.errors import WorkbenchError

# The order in `sfmwb --help`: the pipeline from data to inspection.
COMMAND_ORDER = [
    "synth",
    "prepare",
    "essential",
    "flow",
    "train",
    "predict",
    "eval",
    "import_checkpoint",
    "view",
    "app",
    "demo",
]


def _command_modules():
    present = {m.name for m in pkgutil.iter_modules(commands.__path__)}
    names = [n for n in COMMAND_ORDER if n in present] + sorted(present - set(COMMAND_ORDER))
    return [importlib.import_module(f"workbench.commands.{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sfmwb",
        description="SfM Workbench: train, record and inspect SfMLearner++ and SfMLearner.",
    )
    parser.add_argument("--version", action="version", version=f"sfmwb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


_WORKER_PREFIX = re.compile(r"^Caught \w+ in DataLoader worker process \d+\.")


def one_line(e: BaseException) -> str:
    """The user-facing message of a WorkbenchError, one line.

    A DataLoader worker re-raises an error in the main process as "Caught WorkbenchError in
    DataLoader worker process 0.\nOriginal Traceback ...\nworkbench.errors.WorkbenchError: MSG";
    that becomes MSG again."""
    text = str(e)
    if _WORKER_PREFIX.match(text):
        last = [ln for ln in text.splitlines() if ln.strip()][-1]
        for prefix in ("workbench.errors.WorkbenchError: ", "WorkbenchError: "):
            if last.startswith(prefix):
                return last[len(prefix) :]
        return last
    return " ".join(text.split("\n")) if "\n" in text else text


def main(argv: list[str] | None = None) -> int:
    # A shell starts background jobs with SIGINT ignored, and Python then never raises
    # KeyboardInterrupt: the servers (view, app) could not be stopped with Ctrl-C / SIGINT.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except WorkbenchError as e:
        print(f"error: {one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
