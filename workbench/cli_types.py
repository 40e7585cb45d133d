"""argparse types that check an option where it is declared: one validator per option.

Every option of `sfmwb` that takes a value declares one of these as its ``type=`` (or argparse
``choices``). The validator both reads the text and refuses what the command cannot use, with
a short reason that argparse turns into one line naming the option::

    sfmwb prepare tum: error: argument --fx: must be a finite number > 0, got 'nan'

Each validator carries what it accepts as data, so that the help text says it (the help
formatter below appends ``.domain``) and a test can read it:

- numbers (:func:`finite_float`, :func:`int_range`): ``.kind`` (int or float), ``.bounds``
  ``(min, max)`` (None: unbounded), ``.inclusive`` ``(min, max)``, ``.multiple_of``; NaN and
  the infinities are never accepted. ``.problem(value)`` checks an already typed value, so a
  config's own check (``TrainConfig``, ``ObjectiveConfig``) is the same as its option's;
- paths (:data:`existing_file`, :data:`existing_dir`, :data:`existing_path`,
  :func:`output_file`, :data:`output_dir`): ``.kinds``, the subset of ``{"missing", "file",
  "folder"}`` a path may be now. They return the text as given (a str), so commands keep their
  own ``Path(args.x)``;
- :func:`text`: a non-empty string of a named form whose meaning the command checks
  (``KEY=VALUE``, a scene name, a host);
- :func:`parsed`: any other parse function, with the domain it documents.

No torch and no heavy import here: every subcommand's parser is built for `sfmwb --help`.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from workbench.errors import WorkbenchError
from workbench.named_paths import split_named_path

__all__ = [
    "OptionType",
    "Number",
    "PathType",
    "Text",
    "Parsed",
    "finite_float",
    "int_range",
    "existing_file",
    "existing_dir",
    "existing_path",
    "output_file",
    "output_dir",
    "recording_target",
    "text",
    "parsed",
    "NamedPath",
    "named_path",
    "DomainHelpFormatter",
]

PATH_KINDS = ("missing", "file", "folder")


class OptionType:
    """An argparse ``type=``: ``__call__(text) -> value`` or argparse.ArgumentTypeError with a
    short reason; ``domain`` is what it accepts, in words ("a finite number > 0")."""

    domain: str = ""

    def __call__(self, text: str) -> Any:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.domain!r})"


def _fmt(x: float | int) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


class Number(OptionType):
    """A finite int or float within bounds (see :func:`finite_float`, :func:`int_range`)."""

    def __init__(
        self,
        kind: type,
        min: float | int | None,
        max: float | int | None,
        min_inclusive: bool = True,
        max_inclusive: bool = True,
        multiple_of: int | None = None,
        note: str = "",
    ) -> None:
        if kind not in (int, float):
            raise TypeError(f"kind must be int or float, got {kind!r}")
        self.kind = kind
        self.bounds = (min, max)
        self.inclusive = (min_inclusive, max_inclusive)
        self.multiple_of = multiple_of
        self.note = note
        self.__name__ = kind.__name__  # argparse names a type by it in its own messages
        self.domain = self._describe()

    def _describe(self) -> str:
        lo, hi = self.bounds
        lo_in, hi_in = self.inclusive
        if self.kind is int:
            if lo is not None and hi is not None and lo_in and hi_in:
                words = f"an integer in {lo}..{hi}"
            else:
                words = "an integer" + self._one_sided()
            if self.multiple_of:
                words += f", a multiple of {self.multiple_of}"
        elif lo is not None and hi is not None:
            words = f"a number in {'[' if lo_in else '('}{_fmt(lo)}, {_fmt(hi)}{']' if hi_in else ')'}"
        else:
            words = "a finite number" + self._one_sided()
        return f"{words} ({self.note})" if self.note else words

    def _one_sided(self) -> str:
        (lo, hi), (lo_in, hi_in) = self.bounds, self.inclusive
        parts = []
        if lo is not None:
            parts.append(f"{'>=' if lo_in else '>'} {_fmt(lo)}")
        if hi is not None:
            parts.append(f"{'<=' if hi_in else '<'} {_fmt(hi)}")
        return (" " + " and ".join(parts)) if parts else ""

    def accepts(self, value: Any) -> bool:
        """Whether the typed `value` lies in the domain (an int for an int option)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.kind is int and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        (lo, hi), (lo_in, hi_in) = self.bounds, self.inclusive
        if lo is not None and not (value >= lo if lo_in else value > lo):
            return False
        if hi is not None and not (value <= hi if hi_in else value < hi):
            return False
        return not (self.multiple_of and value % self.multiple_of)

    def problem(self, value: Any) -> str | None:
        """None when `value` is in the domain, else "must be <domain>, got <value>"."""
        return None if self.accepts(value) else f"must be {self.domain}, got {value!r}"

    def __call__(self, text: str) -> int | float:
        try:
            value = self.kind(text.strip())
        except (ValueError, TypeError, AttributeError):
            raise argparse.ArgumentTypeError(f"must be {self.domain}, got {text!r}") from None
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"must be {self.domain}, got {text!r}")
        return value


def finite_float(
    min: float | None = None,
    max: float | None = None,
    *,
    min_inclusive: bool = True,
    max_inclusive: bool = True,
    note: str = "",
) -> Number:
    """A float option: finite (never NaN or an infinity), within [min, max] (a bound None:
    open; ``min_inclusive=False``: strictly above min). `note` follows the domain in words,
    e.g. "0: off"."""
    return Number(float, min, max, min_inclusive, max_inclusive, note=note)


def int_range(
    min: int | None = None, max: int | None = None, *, multiple_of: int | None = None, note: str = ""
) -> Number:
    """An int option in min..max, both included (a bound None: open); `multiple_of` too."""
    return Number(int, min, max, multiple_of=multiple_of, note=note)


class PathType(OptionType):
    """A path that must be, right now, one of `kinds` ("missing", "file", "folder"); returns the
    text unchanged. An output file's folder may be missing (the command makes it), but not a
    file."""

    def __init__(self, kinds: tuple[str, ...], domain: str, output: bool = False, urls: tuple[str, ...] = ()):
        unknown = set(kinds) - set(PATH_KINDS)
        if unknown:
            raise ValueError(f"unknown path kinds {sorted(unknown)}")
        self.kinds = frozenset(kinds)
        self.output = output
        self.urls = urls
        self.domain = domain + (f", or a {' / '.join(urls)} URL" if urls else "")
        self.__name__ = "path"

    @staticmethod
    def kind_of(path: str | os.PathLike) -> str:
        p = Path(path)
        if p.is_dir():
            return "folder"
        return "file" if p.exists() else "missing"

    def __call__(self, text: str) -> str:
        if not text or not text.strip():
            raise argparse.ArgumentTypeError(f"must be {self.domain}, got {text!r}")
        if self.urls and text.startswith(self.urls):
            return text
        kind = self.kind_of(text)
        if kind not in self.kinds:
            raise argparse.ArgumentTypeError(self._refusal(text, kind))
        if self.output and kind == "missing":
            parent = self._first_existing_parent(Path(text))
            if parent is not None and not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text!r}: {str(parent)!r} is a file, not a folder")
        return text

    def _refusal(self, text: str, kind: str) -> str:
        if kind == "missing":
            return f"no such {' or '.join(k for k in ('file', 'folder') if k in self.kinds)}: {text!r}"
        return f"{text!r} is a {kind}; must be {self.domain}"

    @staticmethod
    def _first_existing_parent(path: Path) -> Path | None:
        for parent in path.absolute().parents:
            if parent.exists():
                return parent
        return None


existing_file = PathType(("file",), "an existing file")
existing_dir = PathType(("folder",), "an existing folder")
existing_path = PathType(("file", "folder"), "an existing file or folder")
output_dir = PathType(
    ("missing", "folder"), "a folder to write (absent or a folder, not a file)", output=True
)


def output_file(urls: tuple[str, ...] = ()) -> PathType:
    """A file to write: absent or a file, not a folder (its folder may be made); `urls`: URL
    prefixes taken as they are instead (e.g. a live Rerun viewer's ``grpc://``)."""
    return PathType(("missing", "file"), "a file to write (not a folder)", output=True, urls=urls)


LIVE_RECORDING_URLS = ("grpc://", "rerun+http://", "rerun+https://", "rerun://")
recording_target = output_file(urls=LIVE_RECORDING_URLS)
"""--record: a .rrd file to write, or a live Rerun viewer's address as
workbench.recording.stream takes it (``grpc://HOST:PORT``, ``rerun+http://...``)."""


class NamedPath(OptionType):
    """``NAME=PATH`` with PATH checked by `path_type`; returns the text unchanged."""

    def __init__(self, path_type: PathType) -> None:
        self.path_type = path_type
        self.domain = f"NAME=PATH, PATH {path_type.domain}"
        self.__name__ = "named path"

    def __call__(self, text: str) -> str:
        try:
            split_named_path(text)
        except WorkbenchError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        self.path_type(text.partition("=")[2])  # as typed: the message names the user's path
        return text


def named_path(path_type: PathType) -> NamedPath:
    """An option ``NAME=PATH`` (a model's name and its file or folder), PATH as `path_type`."""
    return NamedPath(path_type)


class Text(OptionType):
    """A non-empty string whose form (`domain`) the command reads; no other check here."""

    def __init__(self, domain: str) -> None:
        self.domain = domain
        self.__name__ = "text"

    def __call__(self, text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"must be {self.domain}, got {text!r}")
        return text


def text(domain: str) -> Text:
    """A free-form option value, e.g. ``text("KEY=VALUE")``: refuses only an empty string."""
    return Text(domain)


class Parsed(OptionType):
    """`parse(text)` as the type; its ValueError (or ArgumentTypeError) is the reason given."""

    def __init__(self, parse: Callable[[str], Any], domain: str) -> None:
        self.parse = parse
        self.domain = domain
        self.__name__ = getattr(parse, "__name__", "value")

    def __call__(self, text: str) -> Any:
        try:
            return self.parse(text)
        except argparse.ArgumentTypeError:
            raise
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e) or f"must be {self.domain}, got {text!r}") from None


def parsed(parse: Callable[[str], Any], domain: str) -> Parsed:
    """A type made of a parse function raising ValueError, with the domain it accepts in words."""
    return Parsed(parse, domain)


class DomainHelpFormatter(argparse.HelpFormatter):
    """Appends each option's domain (its validator's ``domain``) to its help: the help text and
    the check come from one declaration."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = super()._get_help_string(action)
        domain = getattr(action.type, "domain", "")
        if help_text is None or not domain or isinstance(action.type, Text):
            return help_text
        return f"{help_text} [{domain.replace('%', '%%')}]"
