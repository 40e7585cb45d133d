"""Running `sfmwb` in-process as a fault test does: the exit code and the one error line.

The line is `error: ...` (a WorkbenchError) or argparse's `sfmwb CMD: error: ...` (a bad option
value); anything else on stderr may be progress output, but never a traceback or a second error.
"""

from __future__ import annotations

import re

from workbench.cli import main

_ERROR = re.compile(r"^(?:sfmwb(?: [\w-]+)*: )?error:")


def cli(capsys, *argv) -> tuple[int, str, str]:
    """`sfmwb argv` in this process -> (exit code, stdout, stderr). argparse's refusal of an
    option value (and --help) ends in SystemExit: its code is returned, as the shell sees it."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def error_line(err: str) -> str:
    """The one error line of stderr (progress bars aside); no traceback, no second error."""
    assert "Traceback" not in err, err
    lines = [ln.strip() for ln in re.split(r"[\r\n]", err) if _ERROR.match(ln.strip())]
    assert len(lines) == 1, err
    return lines[0]


def fails(capsys, *argv, needles=()) -> str:
    """Run `sfmwb argv`: exit status 2 (a WorkbenchError, or argparse refusing an option value)
    and one error line holding every needle -> that line."""
    code, out, err = cli(capsys, *argv)
    assert code == 2, (code, out, err)
    line = error_line(err)
    for n in needles:
        assert str(n) in line, line
    return line
