"""Every option of every `sfmwb` command is checked where it is declared (workbench.cli_types).

The cases are generated from the argparse tree itself (``workbench.cli.build_parser()``, every
subcommand and nested subcommand), so a new option is covered the day it is added:

- every option that takes a value has argparse ``choices`` or a cli_types validator as its
  type; a bare ``int`` / ``float`` / ``str`` (or no type) fails;
- every numeric option gets NaN, the infinities, -1, 0 and a huge value: either its declared
  domain (``.kind``, ``.bounds``, ``.inclusive``, ``.multiple_of``, read here independently of
  the validator's own code) accepts the value, and the validator returns it (the command is not
  run: no accepted value starts a training), or the real ``sfmwb ...`` exits 2 with one error
  line naming the option, and nothing appears in the test's folder;
- every path option gets a missing path, a folder and a file, likewise against ``.kinds``.

A parseable command line per subcommand is derived from the parser: its required positionals
and options (one of each required mutually exclusive group) get a value of their validator's
kind, a placeholder folder or file for the paths. The explicit cases at the end are the ones
that were once accepted.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest
from support.cli_faults import cli, error_line

from workbench.cli import build_parser
from workbench.cli_types import NamedPath, Number, OptionType, Parsed, PathType, Text

BAD_NUMBERS = ("nan", "inf", "-inf", "-1", "0", "1e30", str(10**12))
PATH_KINDS = ("missing", "file", "folder")


# --------------------------------------------------------------------------------------------
# the tree
# --------------------------------------------------------------------------------------------


def _leaves(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """(command words, parser) of every parser that runs a command (no subcommands below it)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix, parser
        return
    for sub in subs:
        for name, child in sub.choices.items():
            yield from _leaves(child, (*prefix, name))


def _takes_value(action: argparse.Action) -> bool:
    skip = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
    return not isinstance(action, skip) and action.nargs != 0


def _name(action: argparse.Action) -> str:
    """How argparse names the option in its error line ("argument --fx: ...")."""
    return argparse._get_action_name(action)


LEAVES = list(_leaves(build_parser()))
OPTIONS = [(words, parser, a) for words, parser in LEAVES for a in parser._actions if _takes_value(a)]


def _ids(cases):
    return [f"{' '.join(words)} {_name(a)}" for words, _, a in cases]


NUMERIC = [c for c in OPTIONS if isinstance(c[2].type, Number)]
PATHS = [c for c in OPTIONS if isinstance(c[2].type, (PathType, NamedPath))]


def test_the_walk_sees_every_command_and_the_nested_ones():
    commands = {" ".join(words) for words, _ in LEAVES}
    for expected in ("synth", "prepare kitti-raw", "prepare tum", "eval depth", "eval pose", "train", "view"):
        assert expected in commands
    assert len(NUMERIC) > 50 and len(PATHS) > 30  # the generated cases below are not vacuous


@pytest.mark.parametrize("words, parser, action", OPTIONS, ids=_ids(OPTIONS))
def test_every_option_is_checked_where_it_is_declared(words, parser, action):
    if action.choices is not None and not isinstance(action.type, OptionType):
        assert action.type is None, f"{action.type!r}: choices of a bare type"
        return
    assert isinstance(action.type, OptionType), (
        f"sfmwb {' '.join(words)} {_name(action)}: type {action.type!r}; declare a workbench.cli_types "
        "validator (finite_float, int_range, existing_file, output_dir, text, ...)"
    )
    assert action.type.domain, "a validator says what it accepts"
    if isinstance(action.default, (int, float)) and not isinstance(action.default, bool):
        assert isinstance(action.type, Number), "a numeric option takes a numeric validator"


# --------------------------------------------------------------------------------------------
# a parseable command line per subcommand, from the parser
# --------------------------------------------------------------------------------------------


class Places:
    """Placeholder paths in the test's folder: an existing folder and file, a missing path."""

    def __init__(self, root: Path):
        self.root = root
        self.folder = root / "a_folder"
        self.folder.mkdir()
        self.file = root / "a_file"
        self.file.write_bytes(b"placeholder\n")
        self.missing = root / "missing" / "path"

    def of_kind(self, kind: str) -> str:
        return str({"missing": self.missing, "file": self.file, "folder": self.folder}[kind])


def _number_in_domain(v: Number) -> str:
    (lo, hi), (lo_in, _) = v.bounds, v.inclusive
    x = lo if lo is not None else (hi if hi is not None else 1)
    if lo is not None and not lo_in:
        x = lo + (1 if v.kind is int else min(0.5, (hi - lo) / 2 if hi is not None else 0.5))
    if v.multiple_of:
        x = math.ceil(x / v.multiple_of) * v.multiple_of
    return str(v.kind(x))


def _value(action: argparse.Action, places: Places) -> str:
    t = action.type
    if isinstance(t, NamedPath):
        return "name=" + _value_of_path(t.path_type, places)
    if isinstance(t, PathType):
        return _value_of_path(t, places)
    if isinstance(t, Number):
        return _number_in_domain(t)
    if action.choices is not None:
        return str(list(action.choices)[0])
    if isinstance(t, Parsed) and isinstance(action.default, str):
        return action.default
    assert isinstance(t, Text), f"{_name(action)}: no placeholder for {t!r}"
    return "x"


def _value_of_path(t: PathType, places: Places) -> str:
    for kind in ("folder", "file", "missing"):
        if kind in t.kinds:
            return places.of_kind(kind)
    raise AssertionError(t)


def _argv(words, parser, places: Places, bad: argparse.Action | None = None, text: str | None = None):
    """`words` + the required arguments, with `bad` given `text` (in place of its value, or added)."""
    groups = [g for g in parser._mutually_exclusive_groups if g.required]
    chosen = {id(bad if bad in g._group_actions else g._group_actions[0]) for g in groups}
    grouped = {id(a) for g in groups for a in g._group_actions}
    argv = list(words)
    for a in parser._actions:
        if not _takes_value(a):
            continue
        needed = a.required or (id(a) in grouped and id(a) in chosen)
        if a is bad:
            argv += [text] if not a.option_strings else [f"{a.option_strings[0]}={text}"]
        elif needed:
            value = _value(a, places)
            argv += [value] if not a.option_strings else [a.option_strings[0], value]
    return argv


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.fixture
def places(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # defaults such as demo's --out demo-out are relative
    return Places(tmp_path)


@pytest.mark.parametrize("words, parser", LEAVES, ids=[" ".join(w) for w, _ in LEAVES])
def test_the_derived_command_line_parses(words, parser, places):
    args = build_parser().parse_args(_argv(words, parser, places))
    assert args._run is not None


def _refused(capsys, places: Places, words, parser, action, text):
    """`sfmwb ...` with `action` given `text`: exit 2, one line naming it, nothing written."""
    before = _tree(places.root)
    code, out, err = cli(capsys, *_argv(words, parser, places, action, text))
    assert code == 2, (code, out, err)
    line = error_line(err)
    assert f"argument {_name(action)}: " in line, line
    assert _tree(places.root) == before
    return line


# --------------------------------------------------------------------------------------------
# numbers
# --------------------------------------------------------------------------------------------


def _declared_accepts(v: Number, text: str) -> bool:
    """Whether `text` lies in the domain `v` declares (its attributes, not its code)."""
    try:
        x = v.kind(text)
    except ValueError:
        return False  # e.g. "1e30" or "nan" for an integer
    if not math.isfinite(x):
        return False
    (lo, hi), (lo_in, hi_in) = v.bounds, v.inclusive
    if lo is not None and (x < lo or (x == lo and not lo_in)):
        return False
    if hi is not None and (x > hi or (x == hi and not hi_in)):
        return False
    return not (v.multiple_of and x % v.multiple_of)


@pytest.mark.parametrize("words, parser, action", NUMERIC, ids=_ids(NUMERIC))
def test_numeric_options_take_their_domain_and_refuse_the_rest(capsys, places, words, parser, action):
    v = action.type
    for bound in v.bounds:
        if bound is not None:
            assert f"{bound:g}" in v.domain or str(bound) in v.domain, v.domain  # the help says it
    if action.default is not None:
        defaults = action.default if isinstance(action.default, list) else [action.default]
        assert all(v.accepts(d) for d in defaults), f"default {action.default!r} outside {v.domain}"
    for text in BAD_NUMBERS:
        if _declared_accepts(v, text):
            assert v(text) == v.kind(text)  # accepted: checked against the domain, not run
            continue
        with pytest.raises(argparse.ArgumentTypeError):
            v(text)  # refused by the validator itself, so the command below never runs
        line = _refused(capsys, places, words, parser, action, text)
        assert repr(text) in line and v.domain in line, line


# --------------------------------------------------------------------------------------------
# paths
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("words, parser, action", PATHS, ids=_ids(PATHS))
def test_path_options_take_their_kinds_and_refuse_the_rest(capsys, places, words, parser, action):
    named = isinstance(action.type, NamedPath)
    v = action.type.path_type if named else action.type
    assert v.kinds and v.kinds <= set(PATH_KINDS)
    for kind in PATH_KINDS:
        text = ("name=" if named else "") + places.of_kind(kind)
        if kind in v.kinds:
            assert action.type(text) == text  # accepted as given, a str
            continue
        with pytest.raises(argparse.ArgumentTypeError):
            action.type(text)
        _refused(capsys, places, words, parser, action, text)
    if v.output:  # a file to write cannot go below a file
        text = ("name=" if named else "") + str(places.file / "below")
        with pytest.raises(argparse.ArgumentTypeError):
            action.type(text)
        _refused(capsys, places, words, parser, action, text)


# --------------------------------------------------------------------------------------------
# one place: the config's check is its option's validator
# --------------------------------------------------------------------------------------------


def test_train_options_and_the_configs_check_share_one_validator():
    import dataclasses

    from losses.config import ObjectiveConfig
    from workbench.errors import WorkbenchError
    from workbench.training.config import TrainConfig

    train = dict(LEAVES)[("train",)]
    by_dest = {a.dest: a for a in train._actions}
    checked = 0
    for cls in (TrainConfig, ObjectiveConfig):
        for f in dataclasses.fields(cls):
            if isinstance(f.metadata.get("type"), Number):
                assert by_dest[f.name].type is f.metadata["type"]
                checked += 1
    assert checked >= 25
    with pytest.raises(WorkbenchError, match=r"--lr must be a finite number > 0, got -1"):
        TrainConfig(lr=-1.0)
    with pytest.raises(WorkbenchError, match=r"--val-batches must be an integer >= 0, got -2"):
        TrainConfig(val_batches=-2)
    with pytest.raises(ValueError, match=r"num_scales must be an integer in 1..6, got 9"):
        ObjectiveConfig(num_scales=9)


def test_help_states_each_options_domain(capsys):
    code, out, _ = _help(capsys, "essential")
    assert code == 0
    flat = " ".join(out.split())
    assert "[a number in (0, 1]]" in flat and "[a finite number > 0]" in flat
    code, out, _ = _help(capsys, "prepare", "tum")
    assert "[a finite number > 0]" in " ".join(out.split())


def _help(capsys, *words):
    return cli(capsys, *words, "--help")


# --------------------------------------------------------------------------------------------
# the cases that were once accepted
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_prepare_tum_refuses_a_focal_length_that_is_not_finite(capsys, tmp_path, value):
    seq = tmp_path / "seq"
    seq.mkdir()
    out = tmp_path / "out"
    code, _, err = cli(capsys, "prepare", "tum", seq, "--out", out, "--fx", value)
    assert code == 2
    line = error_line(err)
    assert line == f"sfmwb prepare tum: error: argument --fx: must be a finite number > 0, got '{value}'"
    assert not out.exists()


@pytest.fixture(scope="module")
def cached(make_synth, tmp_path_factory):
    """A tiny dataset with its five-point caches written by `sfmwb essential`."""
    from workbench.cli import main

    root = make_synth(
        tmp_path_factory.mktemp("cached"), scenes=2, frames=5, height=32, width=96, val_scenes=1
    )
    assert main(["essential", str(root), "--workers", "1", "--no-progress"]) == 0
    return root


@pytest.mark.parametrize(
    "option, needle",
    [
        (["--ratio", "-1"], "argument --ratio: must be a number in (0, 1], got '-1'"),
        (["--threshold", "0"], "argument --threshold: must be a finite number > 0, got '0'"),
        (["--threshold", "nan"], "argument --threshold: must be a finite number > 0, got 'nan'"),
    ],
)
def test_essential_bad_settings_leave_a_good_cache_untouched(capsys, cached, tmp_path, option, needle):
    caches = sorted(cached.rglob("essential_*.npz"))
    assert len(caches) == 2
    before = {p: p.read_bytes() for p in caches}
    listing = _tree(cached)
    report = tmp_path / "report.json"
    code, _, err = cli(capsys, "essential", cached, "--workers", "1", "--no-progress", "--force",
                       "--json", report, *option)  # fmt: skip
    assert code == 2
    assert needle in error_line(err)
    assert {p: p.read_bytes() for p in caches} == before
    assert _tree(cached) == listing and not report.exists()


def test_eval_depth_refuses_a_negative_limit(capsys, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    pred = tmp_path / "depth.npy"
    pred.write_bytes(b"")
    report = tmp_path / "r.json"
    code, _, err = cli(capsys, "eval", "depth", "--data", data, "--predictions", pred, "--limit", "-1",
                       "--json", report)  # fmt: skip
    assert code == 2
    assert "argument --limit: must be an integer >= 1, got '-1'" in error_line(err)
    assert not report.exists()
