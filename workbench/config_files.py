"""A command's typed config as a file: read (TOML or JSON), checked field by field, written as TOML.

``sfmwb train --config RUN.toml`` and ``sfmwb eval ... --config EVAL.toml`` load a config file;
the options typed on the command line replace its values; ``--print-config`` writes the
resolved config as TOML (:func:`to_toml`), which ``--config`` reads back to the same config.

- :func:`read_config_file`: a ``.toml`` (``tomllib``; on Python 3.10 ``tomli`` where
  installed) or ``.json`` file -> its top-level table.
- :func:`check_fields`: a table against a frozen dataclass, strictly: every key a field, every
  value of the field's type (``int``, ``float`` (an integer is read as a float), ``bool``,
  ``str``, a ``Literal``'s choices, ``X | None``, ``tuple[X, ...]``, a nested dataclass as a
  table) and in its option's domain (``metadata["type"]``: a ``workbench.cli_types`` validator;
  ``metadata["choices"]``). A fault raises WorkbenchError, one line:
  ``FILE: field NAME: what is wrong`` (NAME dotted for a nested table: ``objective_config.residual``).
- :func:`to_toml`: a dict of scalars, lists and nested dicts as TOML; None values are left out
  (TOML has no null: an absent key is the field's default, None for every field that may be None).
- :func:`given_options`: the dests of the options typed on the command line. The options
  declare one of the actions below (:class:`Store`, :class:`StoreTrue`, :class:`Append`,
  :class:`BooleanOptional`), which note the dest as they store its value; an option left out
  keeps its default and is not noted, even where the typed value equals the default.

No torch and no heavy import: every parser is built for ``sfmwb --help``.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from workbench.cli_types import Number, OptionType
from workbench.errors import WorkbenchError

__all__ = [
    "read_config_file",
    "check_fields",
    "to_toml",
    "given_options",
    "Store",
    "StoreTrue",
    "Append",
    "BooleanOptional",
]

SUFFIXES = (".toml", ".json")


# --------------------------------------------------------------------------------------------
# reading and checking
# --------------------------------------------------------------------------------------------


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The top-level table of a ``.toml`` or ``.json`` config file. Raises WorkbenchError naming
    the file where it cannot be read, is not valid TOML / JSON, or is not a table."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise WorkbenchError(
            f"{path}: a config file is TOML (.toml) or JSON (.json), not {suffix or 'no suffix'}"
        )
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise WorkbenchError(f"{path}: cannot be read ({e.strerror or e})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise WorkbenchError(f"{path}: not UTF-8 text (byte {e.start})") from None
    if suffix == ".toml":
        toml = _toml_reader()
        if toml is None:
            raise WorkbenchError(
                f"{path}: reading TOML needs Python 3.11 (tomllib) or the tomli package; give the "
                "config as JSON (.json, the same fields) instead"
            )
        try:
            table: Any = toml.loads(text)
        except toml.TOMLDecodeError as e:
            raise WorkbenchError(f"{path}: not valid TOML: {e}") from None
    else:
        try:
            table = json.loads(text)
        except json.JSONDecodeError as e:
            raise WorkbenchError(
                f"{path}: not valid JSON: {e.msg} (line {e.lineno}, column {e.colno})"
            ) from None
        if not isinstance(table, dict):
            raise WorkbenchError(f"{path}: a JSON config is an object of fields, got {type(table).__name__}")
    return table


def _toml_reader() -> Any:
    """tomllib (Python >= 3.11), or tomli where installed on Python 3.10, or None."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            return None
    return tomllib


def check_fields(
    cls: type,
    table: Mapping[str, Any],
    source: str | Path,
    *,
    unknown: Literal["refuse", "ignore"] = "refuse",
    check_paths: bool = True,
    prefix: str = "",
) -> dict[str, Any]:
    """The values of `table` for dataclass `cls`, each typed and checked (module docstring);
    a nested dataclass field's table comes back as a dict of its checked values. `unknown`:
    "refuse" a key that is no field, or "ignore" it (a stored config of another version); a
    nested table is always strict. `check_paths`: a path field's value must be what its option
    accepts now (an existing file for ``init``); off for a stored config, whose files may have
    gone since. `prefix`: the dotted path of `table` in its file. Raises WorkbenchError
    ``SOURCE: field NAME: ...``."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        f = fields.get(key)
        if f is None:
            if unknown == "ignore":
                continue
            near = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise WorkbenchError(f"{source}: field {name}: not a field of {cls.__name__}{hint}")
        try:
            out[key] = _typed(hints[key], value, f.metadata, _Where(source, name, check_paths))
        except _Bad as e:
            raise WorkbenchError(f"{source}: field {name}: {e}") from None
    return out


class _Bad(Exception):
    """What is wrong with one value (the caller adds the file and the field)."""


class _Where(typing.NamedTuple):
    source: str | Path
    name: str
    check_paths: bool


def _typed(hint: Any, value: Any, metadata: Mapping[str, Any], where: _Where) -> Any:
    """`value` as of type `hint` and in the domain of `metadata`, or _Bad saying why not."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            if len(options) < len(typing.get_args(hint)):
                return None
            raise _Bad("must be set (null is not allowed here)")
        if len(options) != 1:
            raise TypeError(f"{where.name}: a union of several types is not a config field")
        return _typed(options[0], value, metadata, where)
    if value is None:
        raise _Bad("must be set (null is not allowed here)")
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise _Bad(f"must be a table of {hint.__name__} fields, got {_shown(value)}")
        return check_fields(hint, value, where.source, check_paths=where.check_paths, prefix=f"{where.name}.")
    if origin is Literal:
        choices = typing.get_args(hint)
        if not any(type(value) is type(c) and value == c for c in choices):
            raise _Bad(f"must be one of {', '.join(map(repr, choices))}, got {_shown(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise _Bad(f"must be a list, got {_shown(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_typed(args[0], v, {}, where) for v in value]
        else:
            raise TypeError(f"{where.name}: only tuple[X, ...] is a config field")
        if not items:
            raise _Bad("must not be empty")
        check = metadata.get("type")
        for v in items:
            if isinstance(check, Number) and (problem := check.problem(v)):
                raise _Bad(f"each item {problem}")
        return tuple(items)
    typed = _scalar(hint, value)
    if "choices" in metadata and typed not in metadata["choices"]:
        raise _Bad(f"must be one of {', '.join(map(repr, metadata['choices']))}, got {_shown(value)}")
    check = metadata.get("type")
    if isinstance(check, Number):
        if problem := check.problem(typed):
            raise _Bad(problem)
    elif isinstance(check, OptionType) and isinstance(typed, str) and where.check_paths:
        try:
            check(typed)  # a path option's check: what the same value given as the option meets
        except argparse.ArgumentTypeError as e:
            raise _Bad(str(e)) from None
    return typed


def _scalar(hint: Any, value: Any) -> Any:
    if hint is bool:
        if not isinstance(value, bool):
            raise _Bad(f"must be true or false, got {_shown(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Bad(f"must be an integer, got {_shown(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(f"must be a number, got {_shown(value)}")
        if not math.isfinite(value):
            raise _Bad(f"must be a finite number, got {_shown(value)}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise _Bad(f"must be a string, got {_shown(value)}")
        return value
    raise TypeError(f"no config-file reading for type {hint!r}")


def _shown(value: Any) -> str:
    """A value as the message shows it, with its kind where the text alone is ambiguous."""
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "a list"
    return repr(value)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------


def to_toml(values: Mapping[str, Any], header: str = "") -> str:
    """`values` as a TOML document: scalars and lists first, then each nested dict as a
    ``[table]``; None values are left out. `header`: comment lines put on top."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _table(lines, (), values)
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(lines: list[str], path: tuple[str, ...], values: Mapping[str, Any]) -> None:
    nested = []
    if path:
        lines += ["", f"[{'.'.join(map(_key, path))}]"]
    for k, v in values.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            nested.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in nested:
        _table(lines, (*path, k), v)


def _key(k: str) -> str:
    if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k):
        return k
    return _string(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__} {v!r}")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _string(s: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for c in s:
        if c in _ESCAPES:
            out.append(_ESCAPES[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


# --------------------------------------------------------------------------------------------
# the options typed on the command line
# --------------------------------------------------------------------------------------------

_GIVEN = "_given_options"


def given_options(args: argparse.Namespace) -> frozenset[str]:
    """The dests of the options typed on the command line (those declared with the actions below)."""
    return frozenset(getattr(args, _GIVEN, ()))


def _note(namespace: argparse.Namespace, dest: str) -> None:
    given = getattr(namespace, _GIVEN, None)
    if given is None:
        given = set()
        setattr(namespace, _GIVEN, given)
    given.add(dest)


class Store(argparse.Action):
    """argparse's ``store``, noting that the option was typed."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        _note(namespace, self.dest)


class StoreTrue(argparse.Action):
    """argparse's ``store_true``, noting that the switch was typed."""

    def __init__(self, option_strings, dest, default=False, required=False, help=None):
        super().__init__(
            option_strings, dest, nargs=0, const=True, default=default, required=required, help=help
        )

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, True)
        _note(namespace, self.dest)


class Append(argparse.Action):
    """argparse's ``append`` (a new list, never the default's), noting that the option was typed."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        items = list(getattr(namespace, self.dest, None) or [])
        items.append(values)
        setattr(namespace, self.dest, items)
        _note(namespace, self.dest)


class BooleanOptional(argparse.BooleanOptionalAction):
    """``--x`` / ``--no-x``, noting that one of them was typed."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        super().__call__(parser, namespace, values, option_string)
        _note(namespace, self.dest)
