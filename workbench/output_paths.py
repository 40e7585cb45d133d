"""Where a command may write: inside what it was told to write, never onto its own inputs.

The rule: a command writes only inside the roots it was given and never destroys what it did not
write. Two checks carry it, and every writer goes through them:

- :func:`resolve_under` joins a name read from data or from the user (a split-list entry, a
  ``--name``, a PNG name made from an image list) to the root it must stay in, and refuses one
  that would leave it: an absolute path, a ``..``, or a symbolic link that points outside.
- :func:`refuse_outputs_among_inputs` refuses an output path that is one of the command's inputs
  (the same path, a symbolic link to it, or a hard link of it: ``os.path.samefile``), or that
  lies among an input folder's own files (:func:`reserved_part`: a dataset's split lists and
  scene folders, a predictions folder's depth.npy, frames.txt, png/ and poses/).

``sfmwb`` applies the second to every command before it runs (:func:`check_command_outputs`,
called by ``workbench.cli.main``): the outputs are the options whose ``dest`` is in
:data:`OUTPUT_DESTS` (a new output option is declared there; tests/test_output_containment.py
walks every subcommand and fails on an undeclared one), the inputs every other path the argv
names. A command whose inputs include files the argv does not name (frames.txt beside
``--predictions``) calls :func:`refuse_outputs_among_inputs` again with those.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable, Mapping
from pathlib import Path, PurePath

from workbench.errors import WorkbenchError

__all__ = [
    "OUTPUT_DESTS",
    "DATASET_FILES",
    "PREDICTION_FILES",
    "PREDICTIONS_MARKER",
    "resolve_under",
    "check_entry",
    "reserved_part",
    "refuse_outputs_among_inputs",
    "command_actions",
    "option_name",
    "is_path_option",
    "check_command_outputs",
]

OUTPUT_DESTS = frozenset({"out", "json", "record", "ply", "recordings"})
"""The argparse ``dest`` of every option (or positional) that names a path a command writes:
``--out`` (synth's OUT too), ``--json``, ``--record``, ``--ply``, ``--recordings``."""

DATASET_FILES = frozenset({"train.txt", "val.txt", "test.txt"})
"""The split lists of a dataset root (workbench.data.folders)."""

PREDICTIONS_MARKER = ".sfmwb-predictions.json"
"""The file `sfmwb predict` marks its OUT with (workbench.commands.predict)."""

PREDICTION_FILES = frozenset({"depth.npy", "frames.txt", "png", "poses", PREDICTIONS_MARKER})
"""What `sfmwb predict` writes at the top of its OUT: the predictions a later command reads."""

_URL_MARK = "://"  # --record grpc://..., a live viewer, not a path


def check_entry(
    entry: str | os.PathLike, what: str, *, plain: bool = False, root: str | None = None
) -> PurePath:
    """`entry` as a relative path that stays below the folder it is joined to, checked on its text
    alone: not empty, not absolute, no ``..`` part; `plain`: one name, no ``/`` either (a scene
    name). `what` names where the entry comes from (``DATA/train.txt:3``, ``--name``); `root`, how
    the message names the folder. -> the entry as a PurePath. WorkbenchError otherwise."""
    text = os.fspath(entry)
    where = f" {root}" if root else ""
    form = (
        f"a plain folder name inside{where or ' its root'}"
        if plain
        else f"a relative path under{where or ' its root'}"
    )
    if not text.strip():
        raise WorkbenchError(f"{what}: an empty name; it must be {form}")
    path = PurePath(text)
    if path.is_absolute():
        raise WorkbenchError(f"{what}: {text} is an absolute path; it must be {form}")
    if ".." in path.parts:
        raise WorkbenchError(f"{what}: {text} climbs out with '..'; it must be {form}")
    if not path.parts or (plain and (len(path.parts) != 1 or "/" in text)):
        raise WorkbenchError(f"{what}: {text} is not one folder name; it must be {form}")
    return path


def resolve_under(
    root: str | os.PathLike, entry: str | os.PathLike, what: str, *, plain: bool = False
) -> Path:
    """``root / entry``, refused (WorkbenchError naming `what` and the entry) unless it stays
    inside `root`: :func:`check_entry` on the text, then the symbolic links on the way resolved
    (a link inside `root` that points outside it is refused too). The result keeps the spelling of
    `root` (not resolved), so that messages name what the user gave."""
    rel = check_entry(entry, what, plain=plain, root=str(root))
    joined = Path(root) / rel
    base = Path(root).resolve()
    target = joined.resolve()
    if target == base or not target.is_relative_to(base):  # strictly inside, never root itself
        link = next(
            (p for p in [joined, *joined.parents] if p.is_symlink() and p.is_relative_to(Path(root))), joined
        )
        raise WorkbenchError(
            f"{what}: {os.fspath(entry)} leads outside {root} (the symbolic link {link} points to "
            f"{target}); it must be {'a folder' if plain else 'a path'} inside {root}"
        )
    return joined


def reserved_part(folder: Path, path: Path) -> str | None:
    """Why `path` (resolved, inside the resolved input folder `folder`) is one of that input's own
    files, in words that read "is <why> of <the input>" ("the split list train.txt"), or None
    when a command may write there (a new report beside a dataset's scenes, a user's own file in
    a predictions folder)."""
    rel = path.relative_to(folder)
    if not rel.parts:
        return "the folder itself"
    if (folder / "cam.txt").is_file():
        return "inside the scene folder"
    first = rel.parts[0]
    if first in DATASET_FILES:
        return f"the split list {first}"
    if first.startswith(".sfmwb-"):
        return f"the record {first}"
    if (folder / first / "cam.txt").is_file():
        return f"inside the scene folder {first}"
    if (folder / PREDICTIONS_MARKER).is_file() and first in PREDICTION_FILES:
        return f"the predictions' {first} (written by sfmwb predict)"
    return None


def _paths(value) -> list[str]:
    if value is None:
        return []
    if isinstance(value, (str, os.PathLike)):
        return [os.fspath(value)]
    if isinstance(value, Iterable):
        return [v for item in value for v in _paths(item)]
    return []


def refuse_outputs_among_inputs(
    outputs: Mapping[str, str | os.PathLike | Iterable | None],
    inputs: Mapping[str, str | os.PathLike | Iterable | None],
) -> None:
    """WorkbenchError, one line naming both options, when an output path is an input: the same
    file or folder (resolved paths, so through symbolic links; ``os.path.samefile``, so a hard
    link too), or a path among an input folder's own files (:func:`reserved_part`).

    outputs, inputs: option name (``--json``, ``DATA``) -> a path, several, or None (not given).
    URLs (``grpc://...``) and inputs that do not exist are passed over (nothing to replace)."""
    named_inputs = [
        (name, Path(p)) for name, value in inputs.items() for p in _paths(value) if _URL_MARK not in p
    ]
    named_inputs = [(name, p) for name, p in named_inputs if p.exists()]
    for o_name, value in outputs.items():
        for o_text in _paths(value):
            if _URL_MARK in o_text:
                continue
            out = Path(o_text)
            out_resolved = out.resolve()
            for i_name, inp in named_inputs:
                kind = "folder" if inp.is_dir() else "file"
                same = out_resolved == inp.resolve()
                if not same and out.exists():
                    try:
                        same = os.path.samefile(out, inp)
                    except OSError:
                        same = False
                if same:
                    raise WorkbenchError(
                        f"{o_name} {out}: is the same {kind} as {i_name} {inp}; writing it would replace "
                        f"the command's own input: give {o_name} another path"
                    )
                if inp.is_dir():
                    base = inp.resolve()
                    if out_resolved.is_relative_to(base):
                        reason = reserved_part(base, out_resolved)
                        if reason is not None:
                            raise WorkbenchError(
                                f"{o_name} {out}: is {reason} of {i_name} {inp}; writing it would replace "
                                f"the input's own files: give {o_name} a path outside them"
                            )


def command_actions(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.Action]:
    """The actions of the subcommand `args` was parsed for (its parsers' chain, top to leaf)."""
    actions: list[argparse.Action] = []
    while parser is not None:
        sub = None
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                sub = a
            elif a.nargs != 0 and not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                actions.append(a)
        parser = sub.choices.get(getattr(args, sub.dest, None)) if sub is not None else None
    return actions


def option_name(action: argparse.Action) -> str:
    """How a message names an option: its long form (``--json``), or a positional's metavar (DATA)."""
    longs = [s for s in action.option_strings if s.startswith("--")]
    if longs or action.option_strings:
        return (longs or action.option_strings)[0]
    return action.metavar if isinstance(action.metavar, str) else action.dest.upper()


def is_path_option(action: argparse.Action) -> bool:
    """Whether an option's value may name a path: no ``choices``, and as its type either none
    (str), a path type, a NAME=PATH type or free text (workbench.cli_types: an image list or a
    split name may be a file), never a number or another parsed value."""
    from workbench.cli_types import NamedPath, PathType, Text

    if action.choices is not None:
        return False
    return action.type in (None, str) or isinstance(action.type, (PathType, NamedPath, Text))


def _value_paths(action: argparse.Action, value) -> list[str]:
    from workbench.cli_types import NamedPath
    from workbench.named_paths import split_named_path

    paths = _paths(value)
    if isinstance(action.type, NamedPath):  # NAME=PATH
        paths = [str(split_named_path(p)[1]) for p in paths]
    return paths


def check_command_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """:func:`refuse_outputs_among_inputs` for the command `args` was parsed for: its output
    options (dest in :data:`OUTPUT_DESTS`) against every other path its argv names."""
    outputs: dict[str, list[str]] = {}
    inputs: dict[str, list[str]] = {}
    for action in command_actions(parser, args):
        if not is_path_option(action):
            continue
        value = getattr(args, action.dest, None)
        side = outputs if action.dest in OUTPUT_DESTS else inputs
        side.setdefault(option_name(action), []).extend(_value_paths(action, value))
    refuse_outputs_among_inputs(outputs, inputs)
