"""``NAME=PATH`` option values (a model's name and its file or folder, as ``sfmwb app --model`` and
``--eval`` take them): one split and one error for every reader of such a value.

The split is at the first ``=``: a name holds no ``=``, a path may (``ours=runs/lr=1e-4/best.pt``).
"""

from __future__ import annotations

from pathlib import Path

from workbench.errors import WorkbenchError

__all__ = ["split_named_path"]


def split_named_path(text: str, option: str | None = None) -> tuple[str, Path]:
    """``NAME=PATH`` -> (NAME, Path(PATH)), split at the first ``=``.

    WorkbenchError where there is no ``=``, NAME is blank or PATH is empty; its one line names
    `option` (e.g. ``--model``; left out where None) and the value as given, and says what is
    missing."""
    name, sep, path = text.partition("=")
    if not sep:
        why = "no '='"
    elif not name.strip():
        why = "the name before '=' is empty"
    elif not path:
        why = "the path after '=' is empty"
    else:
        return name, Path(path)
    where = f"{option} {text!r}" if option else repr(text)
    raise WorkbenchError(f"{where}: expected NAME=PATH ({why})")
