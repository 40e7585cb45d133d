"""The frame of the scripts that draw one PNG from ``sfmwb eval ... --json`` reports
(``scripts/atde_baseline.py``, ``scripts/moving_roc.py``): reading ``NAME=REPORT.json`` arguments
and the command line around a script's own check and plot.

A script gives :func:`figure_main` its loader (a spec to ``(name, what it plots)``, ValueError
with one line naming the file where the report lacks what it needs) and its plotter (the loaded
reports to PNG bytes). Every error is one line ``error: <msg>`` on stderr, exit 2, and then
nothing is written; the PNG is written atomically.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from workbench.atomic import atomic_write_bytes
from workbench.errors import WorkbenchError

__all__ = ["read_named_report", "figure_main"]


def read_named_report(spec: str) -> tuple[str, Path, Any]:
    """'NAME=PATH' or 'PATH' (named by the file's stem) -> (name, path, the parsed JSON).

    ValueError with one line naming the file where it is missing or not JSON."""
    name, sep, path = spec.partition("=")
    if not sep:
        name, path = Path(spec).stem, spec
    p = Path(path)
    try:
        report = json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{p}: not a JSON report ({type(e).__name__})") from None
    return name, p, report


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def figure_main(
    argv: Sequence[str],
    *,
    description: str,
    script: str,
    default_out: Path,
    max_reports: int,
    load: Callable[[str], tuple[str, Any]],
    plot: Callable[[list[tuple[str, Any]]], bytes],
) -> int:
    """Parse ``REPORT... [--out PNG]``, echo the command (``$ <script> <argv>``), load each report
    with `load`, write ``plot(reports)`` to ``--out`` (default `default_out`) and print
    ``wrote <out>``. At most `max_reports` reports. Returns the exit code: 0, or 2 after one
    ``error:`` line."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("reports", nargs="+", help="NAME=REPORT.json (or REPORT.json: named by its stem)")
    p.add_argument("--out", type=Path, default=default_out)
    args = p.parse_args(list(argv))
    print("$ " + shlex.join([script, *argv]), flush=True)
    if len(args.reports) > max_reports:
        return _error(f"at most {max_reports} reports, got {len(args.reports)}")
    try:
        reports = [load(spec) for spec in args.reports]
    except ValueError as e:
        return _error(str(e))
    try:
        atomic_write_bytes(args.out, plot(reports))
    except WorkbenchError as e:
        return _error(str(e))
    print(f"wrote {args.out}")
    return 0
