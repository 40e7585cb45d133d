"""The `sfmwb` command: one entry point, a subcommand per module in workbench.commands."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys

from workbench import __version__, commands
from workbench.cli_types import DomainHelpFormatter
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
    "study",
]


def _command_modules():
    # a module named _NAME holds what several commands share: not a subcommand
    present = {m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")}
    names = [n for n in COMMAND_ORDER if n in present] + sorted(present - set(COMMAND_ORDER))
    return [importlib.import_module(f"workbench.commands.{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sfmwb",
        description="SfM Workbench: train, record and inspect SfMLearner++ and SfMLearner.",
        formatter_class=DomainHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"sfmwb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in _command_modules():
        # each option's help ends with what its type accepts (workbench.cli_types)
        p = sub.add_parser(
            module.NAME, help=module.HELP, description=module.HELP, formatter_class=DomainHelpFormatter
        )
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
    """Run one `sfmwb` command -> its exit status: 0, 2 with one `error: ...` line for a
    WorkbenchError, 128 + the signal for Ctrl-C or SIGTERM (130, 143; workbench.interrupts: both
    raise Interrupted, so a training saves last.pt, a server stops and a write removes its
    temporary whichever of the two ended it)."""
    from workbench.interrupts import exit_status, handle_signals
    from workbench.output_paths import check_command_outputs

    parser = build_parser()
    args = parser.parse_args(argv)
    with handle_signals():
        try:
            # no command writes onto its own inputs (workbench.output_paths)
            check_command_outputs(parser, args)
            return int(args._run(args) or 0)
        except WorkbenchError as e:
            print(f"error: {one_line(e)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt as e:
            print("interrupted", file=sys.stderr)
            return exit_status(e)


if __name__ == "__main__":
    sys.exit(main())
