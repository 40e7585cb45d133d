"""A command writes only inside what it was told to write, and never destroys what it did not
write (workbench.output_paths).

- Generated from the commands themselves: every output option of every subcommand (found by
  walking ``workbench.cli.build_parser()``: its dest is in OUTPUT_DESTS) pointed at each input
  the same argv names is refused with exit 2 and one line naming both options, and nothing on
  disk changes; an output option that is not declared fails the walk.
- The cases a user met, each as the user would: a split-list entry or a --name that climbs out
  of its root, a --force onto a folder that is not a scene sfmwb wrote, a predict into its own
  earlier output holding the user's files, prepare and the user's own train.txt / val.txt, an
  output that is an input, and scripts/study.py with a relative --work.

Every case asserts the exit code, the one line, and what is and is not on disk.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.checkpoints import random_checkpoint
from support.cli_faults import cli, error_line, fails

from workbench.cli import build_parser
from workbench.data.folders import read_split
from workbench.errors import WorkbenchError
from workbench.output_paths import OUTPUT_DESTS, is_path_option, option_name, resolve_under

ROOT = Path(__file__).resolve().parents[1]
H, W = 32, 96


def _snapshot(root: Path) -> dict[str, bytes | None]:
    """Every path under `root` -> its bytes (None for a folder, the target for a link)."""
    out: dict[str, bytes | None] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = os.readlink(p).encode()
        else:
            out[rel] = p.read_bytes() if p.is_file() else None
    return out


# --------------------------------------------------------------------------------------------
# The generated test: every output option of every subcommand against each of its inputs
# --------------------------------------------------------------------------------------------


def _leaves(parser: argparse.ArgumentParser, prefix=(), chain=()):
    """(subcommand words, its parser, the actions of its parser chain) of every leaf command."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    own = [
        a
        for a in parser._actions
        if a.nargs != 0
        and not isinstance(a, (argparse._SubParsersAction, argparse._HelpAction, argparse._VersionAction))
    ]
    if sub is None:
        yield prefix, parser, [*chain, *own]
        return
    seen = set()
    for name, child in sub.choices.items():
        if id(child) in seen:  # an alias
            continue
        seen.add(id(child))
        yield from _leaves(child, (*prefix, name), (*chain, *own))


LEAVES = list(_leaves(build_parser()))


def _kinds(action) -> set[str]:
    kinds = getattr(action.type, "kinds", None)
    return set(kinds) if kinds is not None else {"missing", "file", "folder"}


def _cases():
    for words, _, actions in LEAVES:
        outputs = [a for a in actions if a.dest in OUTPUT_DESTS]
        inputs = [a for a in actions if a.dest not in OUTPUT_DESTS and is_path_option(a)]
        for o in outputs:
            for i in inputs:
                yield pytest.param(words, o.dest, i.dest, id=f"{' '.join(words)}:{o.dest}->{i.dest}")


def _find(words, dest):
    for w, parser, actions in LEAVES:
        if w == words:
            return parser, actions, next(a for a in actions if a.dest == dest)
    raise KeyError(words)


def _dataset(folder: Path) -> Path:
    """A folder that reads as a dataset: train.txt and one scene folder s0 (cam.txt, a frame)."""
    (folder / "s0").mkdir(parents=True)
    (folder / "train.txt").write_bytes(b"s0\n")
    (folder / "s0" / "cam.txt").write_bytes(b"50 0 47.5\n0 50 15.5\n0 0 1\n")
    cv2.imwrite(str(folder / "s0" / "000000.png"), np.zeros((H, W, 3), np.uint8))
    return folder


def _filler(action, tmp: Path) -> str:
    """A value argparse accepts for a required argument that is neither the output nor the input
    under test: a fresh path (an absent one for an output), a number, a choice."""
    if action.choices is not None:
        return str(next(iter(action.choices)))
    if not is_path_option(action):
        return str(action.default if action.default is not None else 1)
    kinds = _kinds(action)
    path = tmp / f"other-{action.dest}"
    if action.dest in OUTPUT_DESTS and "missing" in kinds:
        return str(path)
    if "file" in kinds:
        path.write_bytes(b"another input\n")
    else:
        _dataset(path)
    return str(path)


def _argv(words, parser, actions, values: dict[str, str], tmp: Path) -> list[str]:
    """`sfmwb WORDS ...` with `values` ({dest: text}) and every other required argument filled
    (with files and folders made in `tmp`)."""
    chosen = dict(values)
    for a in actions:
        if (not a.option_strings or a.required) and a.dest not in chosen:
            chosen[a.dest] = _filler(a, tmp)
    for group in parser._mutually_exclusive_groups:
        if group.required and not any(a.dest in chosen for a in group._group_actions):
            first = group._group_actions[0]
            chosen[first.dest] = _filler(first, tmp)
    argv = list(words)
    argv += [chosen[a.dest] for a in actions if not a.option_strings]
    for a in actions:
        if a.option_strings and a.dest in chosen:
            argv += [a.option_strings[0], chosen[a.dest]]
    return argv


@pytest.mark.parametrize("words, out_dest, in_dest", list(_cases()))
def test_an_output_option_pointed_at_an_input_is_refused(capsys, tmp_path, words, out_dest, in_dest):
    parser, actions, out_action = _find(words, out_dest)
    in_action = next(a for a in actions if a.dest == in_dest)
    case = tmp_path / "case"
    case.mkdir()
    o_kinds, i_kinds = _kinds(out_action), _kinds(in_action)
    if "file" in i_kinds:  # the same file
        target = case / "input.bin"
        target.write_bytes(b"the user's input\n")
        out_value, protected = target, target
    else:  # a folder-only input: a dataset, its split list or the folder itself
        target = _dataset(case / "input")
        out_value = target if "folder" in o_kinds else target / "train.txt"
        protected = target / "train.txt"
    argv = _argv(words, parser, actions, {out_dest: str(out_value), in_dest: str(target)}, case)
    before = _snapshot(tmp_path)
    code, out, err = cli(capsys, *argv)
    assert code == 2, (argv, out, err)
    line = error_line(err)
    if out_value.is_file() and "file" not in o_kinds:
        # an output folder given an input file: its own type refuses it before the command runs
        assert option_name(out_action) in line and str(out_value) in line, line
    else:
        assert option_name(out_action) in line and option_name(in_action) in line, (argv, line)
        assert line.startswith(f"error: {option_name(out_action)} "), line
    assert protected.read_bytes() == before[str(protected.relative_to(tmp_path))]
    assert _snapshot(tmp_path) == before  # nothing written, nothing removed


def test_the_walk_finds_every_writer_and_every_output_option_is_declared():
    """An option that writes and is not in OUTPUT_DESTS would be taken for an input and never
    checked as an output: its type (cli_types' output paths) or its help says it writes."""
    writers = {" ".join(w) for w, _, actions in LEAVES if any(a.dest in OUTPUT_DESTS for a in actions)}
    assert {
        "synth",
        "prepare kitti-raw",
        "prepare video",
        "essential",
        "train",
        "predict",
        "eval depth",
        "eval pose",
        "import-checkpoint",
        "demo",
    } <= writers
    used = set()
    writes = re.compile(r"\b(write|writes|written|output|export|record|save)\b", re.I)
    for words, _, actions in LEAVES:
        for a in actions:
            used.add(a.dest)
            if not is_path_option(a):
                continue
            says_output = getattr(a.type, "output", False) or bool(writes.search(a.help or ""))
            if says_output:
                assert a.dest in OUTPUT_DESTS, f"sfmwb {' '.join(words)} {option_name(a)} writes: declare it"
            if a.dest in OUTPUT_DESTS and hasattr(a.type, "output"):
                assert a.type.output, f"sfmwb {' '.join(words)} {option_name(a)}: an output typed as an input"
    assert OUTPUT_DESTS <= used  # no stale declaration


# --------------------------------------------------------------------------------------------
# resolve_under, the one check of a name joined to its root
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "entry, plain, needle",
    [
        ("../x", True, "climbs out with '..'"),
        ("a/../../x", False, "climbs out with '..'"),
        ("/etc/passwd", True, "is an absolute path"),
        ("a/b", True, "is not one folder name"),
        ("", True, "an empty name"),
        (".", True, "is not one folder name"),
        ("link", True, "leads outside"),
        ("link/sub", False, "leads outside"),
    ],
)
def test_resolve_under_refuses_what_leaves_the_root(tmp_path, entry, plain, needle):
    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "link").symlink_to(outside, target_is_directory=True)
    with pytest.raises(WorkbenchError) as e:
        resolve_under(root, entry, "where.txt:3", plain=plain)
    assert str(e.value).startswith("where.txt:3: ") and needle in str(e.value), str(e.value)
    # what stays inside is the joined path, spelled as given
    assert resolve_under(root, "a/b.png", "w") == root / "a" / "b.png"
    assert resolve_under(root, "scene", "w", plain=True) == root / "scene"


# --------------------------------------------------------------------------------------------
# shared inputs of the cases
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(make_synth, module_tmp) -> Path:
    """Two scenes of 5 frames at 32x96 (train synth_000, val synth_001). Read-only: copy it."""
    return make_synth(
        module_tmp.mktemp("contain") / "data", scenes=2, frames=5, height=H, width=W, val_scenes=1
    )


@pytest.fixture(scope="module")
def ckpt(module_tmp) -> Path:
    return random_checkpoint(module_tmp.mktemp("ckpt") / "c.pt", height=H, width=W)


def _victim(tmp_path: Path) -> Path:
    victim = tmp_path / "victim" / "sub" / "img.png"
    victim.parent.mkdir(parents=True)
    cv2.imwrite(str(victim), np.full((H, W, 3), 7, np.uint8))
    return victim


# --------------------------------------------------------------------------------------------
# predict --png: the PNG of a split-list entry stays inside OUT/png
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["climbing", "absolute"])
def test_predict_png_of_a_list_entry_outside_out_is_refused(capsys, ckpt, tmp_path, form):
    victim = _victim(tmp_path)
    before = victim.read_bytes()
    root = tmp_path / "lists" / "a"
    root.mkdir(parents=True)
    entry = "../../victim/sub/img.png" if form == "climbing" else str(victim)
    lst = root / "val.txt"
    lst.write_text(f"{entry}\n")
    out = tmp_path / "pred"
    needle = "climbs out with '..'" if form == "climbing" else "is an absolute path"
    fails(
        capsys, "predict", ckpt, lst, "--out", out, "--png", needles=[f"{lst}:1: {entry} ", needle, "OUT/png"]
    )
    assert victim.read_bytes() == before
    assert not out.exists()
    assert sorted(p.name for p in victim.parent.iterdir()) == ["img.png"]
    # without --png the entry names an image to read only: the predictions are written, the image stays
    code, _, err = cli(capsys, "predict", ckpt, lst, "--out", out)
    assert code == 0, err
    assert victim.read_bytes() == before and (out / "depth.npy").is_file()


def test_predict_png_of_a_relative_entry_lands_under_out(capsys, ckpt, tmp_path):
    victim = _victim(tmp_path)
    lst = tmp_path / "list.txt"
    lst.write_text("sub/img.png\n")
    out = tmp_path / "pred"
    code, _, err = cli(capsys, "predict", ckpt, lst, "--root", victim.parent.parent, "--out", out, "--png")
    assert code == 0, err
    assert (out / "png" / "sub" / "img.png").is_file()
    assert (out / "frames.txt").read_text() == "sub img\n"


# --------------------------------------------------------------------------------------------
# prepare video --name / --force: only a scene sfmwb wrote is ever replaced
# --------------------------------------------------------------------------------------------


def _frames(tmp_path: Path) -> Path:
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(4):
        cv2.imwrite(str(frames / f"f{k:03d}.png"), np.full((60, 80, 3), 30 * k, np.uint8))
    return frames


def _prepare_video(frames, out, *extra):
    return ("prepare", "video", frames, "--out", out, "--fx", "70", "--height", "32", "--width", "64",
            "--min-parallax", "0", *extra)  # fmt: skip


@pytest.mark.parametrize("name", ["../important", "ABS", "a/b"])
def test_prepare_video_name_outside_out_is_refused(capsys, tmp_path, name):
    frames = _frames(tmp_path)
    important = tmp_path / "important"
    important.mkdir()
    (important / "thesis.txt").write_text("mine")
    name = str(important) if name == "ABS" else name
    out = tmp_path / "data"
    before = _snapshot(tmp_path)
    fails(capsys, *_prepare_video(frames, out, "--name", name, "--force"), needles=[f"--name: {name} "])
    assert _snapshot(tmp_path) == before and not out.exists()


@pytest.mark.parametrize("what", ["not-a-scene", "users-file-in-scene", "link-out", "a-file"])
def test_prepare_force_replaces_only_a_scene_sfmwb_wrote(capsys, tmp_path, what):
    frames = _frames(tmp_path)
    out = tmp_path / "data"
    assert cli(capsys, *_prepare_video(frames, out, "--name", "clip"))[0] == 0
    target = out / "NOTES"
    if what == "not-a-scene":
        target.mkdir()
        (target / "n.txt").write_text("mine")
        needle = "not a scene folder (no cam.txt and frames)"
    elif what == "users-file-in-scene":
        target = out / "clip"
        (target / "my-notes.txt").write_text("mine")
        needle = "holds files sfmwb does not write in a scene (my-notes.txt)"
    elif what == "link-out":
        elsewhere = tmp_path / "elsewhere"
        shutil.copytree(out / "clip", elsewhere)
        target.symlink_to(elsewhere, target_is_directory=True)
        needle = "leads outside"
    else:
        target.write_text("mine")
        needle = "is a file, not a scene folder"
    before = _snapshot(tmp_path)
    line = fails(capsys, *_prepare_video(frames, out, "--name", target.name, "--force"), needles=[needle])
    assert str(target) in line or f"--name: {target.name}" in line, line
    assert _snapshot(tmp_path) == before


def test_prepare_force_rewrites_its_own_scene_with_caches(capsys, tmp_path):
    frames = _frames(tmp_path)
    out = tmp_path / "data"
    assert cli(capsys, *_prepare_video(frames, out, "--name", "clip"))[0] == 0
    (out / "clip" / "essential_L3_s1.npz").write_bytes(b"a cache sfmwb essential wrote")
    old = (out / "clip" / "000000.png").read_bytes()
    code, _, err = cli(capsys, *_prepare_video(frames, out, "--name", "clip", "--force", "--height", "64"))
    assert code == 0, err
    assert (out / "clip" / "000000.png").read_bytes() != old  # rewritten at the new size
    assert not (out / "clip" / "essential_L3_s1.npz").exists()


# --------------------------------------------------------------------------------------------
# split lists: plain scene names under the root, for every reader (essential, flow, train, ...)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["climbing", "absolute", "nested", "link-out"])
@pytest.mark.parametrize("command", ["essential", "flow"])
def test_a_split_entry_outside_the_dataset_is_refused(capsys, data, tmp_path, command, form):
    ds = tmp_path / "ds"
    shutil.copytree(data, ds)
    outside = tmp_path / "outside_scene"
    shutil.copytree(data / "synth_000", outside)
    entry = {
        "climbing": "../outside_scene",
        "absolute": str(outside),
        "nested": "synth_000/../synth_001",
        "link-out": "linked",
    }[form]
    if form == "link-out":
        (ds / "linked").symlink_to(outside, target_is_directory=True)
    (ds / "train.txt").write_text(f"synth_000\n\n{entry}\n")
    before = _snapshot(tmp_path)
    argv = [command, ds, "--no-progress"] + (["--workers", "1"] if command == "essential" else [])
    fails(capsys, *argv, needles=[f"{ds / 'train.txt'}:3: {entry} "])
    # no cache anywhere, in the dataset or outside it; the writer's lock file stays (workbench.locks)
    after = _snapshot(tmp_path)
    assert {k for k in after if k not in before} == {f"ds/.sfmwb-{command}.lock"}
    assert {k: v for k, v in after.items() if k in before} == before
    with pytest.raises(WorkbenchError, match=re.escape(f"{ds / 'train.txt'}:3: {entry} ")):
        read_split(ds, "train")


def test_write_split_refuses_a_name_it_would_not_read_back(tmp_path):
    from workbench.data.folders import write_split

    with pytest.raises(WorkbenchError, match=r"train\.txt: scene name: \.\./x climbs out"):
        write_split(tmp_path, "train", ["a", "../x"])
    assert not (tmp_path / "train.txt").exists()


# --------------------------------------------------------------------------------------------
# predict into its own earlier output keeps the user's files
# --------------------------------------------------------------------------------------------


def test_predict_into_its_earlier_output_keeps_the_users_files(capsys, data, ckpt, tmp_path):
    out = tmp_path / "pred"
    assert cli(capsys, "predict", ckpt, data, "--out", out, "--png", "--poses")[0] == 0
    theirs = {
        "eval.json": b'{"abs_rel": 0.2}\n',
        "notes/today.md": b"tried the small model\n",
        "png/README": b"my legend\n",
        "poses/my-plot.svg": b"<svg/>",
    }
    for rel, content in theirs.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(content)
    (out / "empty-folder").mkdir()
    code, printed, err = cli(capsys, "predict", ckpt, data, "--out", out)  # no --png, no --poses now
    assert code == 0, err
    assert "kept your" in printed and "eval.json" in printed
    for rel, content in theirs.items():
        assert (out / rel).read_bytes() == content, rel
    assert (out / "empty-folder").is_dir()
    # the earlier run's own files are gone with it: no PNG or snippet file of the old model remains
    assert not list((out / "png").rglob("*.png")) and not list((out / "poses").rglob("*.txt"))
    assert (out / "depth.npy").is_file() and (out / "frames.txt").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pred"]  # no folder left beside it


def test_predict_refuses_a_users_file_where_it_writes_its_own(capsys, data, ckpt, tmp_path):
    out = tmp_path / "pred"
    assert cli(capsys, "predict", ckpt, data, "--out", out)[0] == 0
    (out / "poses").write_bytes(b"my file named poses")
    before = _snapshot(tmp_path)
    fails(
        capsys, "predict", ckpt, data, "--out", out, "--poses", needles=[out / "poses", "nothing was changed"]
    )
    assert _snapshot(tmp_path) == before


# --------------------------------------------------------------------------------------------
# prepare and the user's own train.txt / val.txt: only added to, never rewritten
# --------------------------------------------------------------------------------------------


def test_prepare_video_adds_to_the_users_lists_and_recomputes_its_own(capsys, tmp_path):
    frames = _frames(tmp_path)
    out = tmp_path / "data"
    assert cli(capsys, *_prepare_video(frames, out, "--name", "a"))[0] == 0
    assert (read_split(out, "train"), read_split(out, "val")) == (["a"], ["a"])  # its own: one video
    assert cli(capsys, *_prepare_video(frames, out, "--name", "b"))[0] == 0
    assert (read_split(out, "train"), read_split(out, "val")) == (["a", "b"], ["a", "b"])  # recomputed
    record = (out / ".sfmwb-splits.json").read_bytes()

    (out / "train.txt").write_bytes(b"b\n  a\nmissing-scene")  # the user's: order, spacing, no newline
    (out / "val.txt").write_bytes(b"a\n")
    code, printed, err = cli(capsys, *_prepare_video(frames, out, "--name", "c"))
    assert code == 0, err
    assert (out / "train.txt").read_bytes() == b"b\n  a\nmissing-scene\nc\n"
    assert (out / "val.txt").read_bytes() == b"a\n"
    assert (out / ".sfmwb-splits.json").read_bytes() == record  # still the user's lists next time
    assert "kept your train.txt / val.txt (1 val scenes); new scenes added to train.txt: c" in printed
    assert "not there (kept): missing-scene" in printed

    # a rerun that writes nothing new leaves the user's lists byte for byte
    code, _, err = cli(capsys, *_prepare_video(frames, out, "--name", "c"))
    assert code == 0, err
    assert (out / "train.txt").read_bytes() == b"b\n  a\nmissing-scene\nc\n"


def test_prepare_video_keeps_a_users_empty_val_list(capsys, tmp_path):
    frames = _frames(tmp_path)
    out = tmp_path / "data"
    out.mkdir()
    (out / "train.txt").write_bytes(b"mine\n")
    (out / "val.txt").write_bytes(b"")
    code, printed, err = cli(capsys, *_prepare_video(frames, out, "--name", "clip"))
    assert code == 0, err
    assert (out / "train.txt").read_bytes() == b"mine\nclip\n" and (out / "val.txt").read_bytes() == b""
    assert "val.txt names no scene" in printed and not (out / ".sfmwb-splits.json").exists()


def test_the_other_prepares_keep_a_users_empty_val_list(tmp_path):
    """write_splits is what prepare kitti-raw / kitti-odometry / tum / 7scenes end with: an empty
    val.txt of the user's once made them take both lists for their own and rewrite them."""
    from workbench.data.prepare import split_lists as P

    out = tmp_path / "data"
    for name in ("a", "b"):
        (out / name).mkdir(parents=True)
        (out / name / "cam.txt").write_text("50 0 31.5\n0 50 15.5\n0 0 1\n")
    (out / "train.txt").write_bytes(b"a\n")
    (out / "val.txt").write_bytes(b"")
    report = P.PrepareReport(out=out, scenes=["b"], skipped_existing=["a"])
    P.write_splits(out, P.existing_scenes(out), P.PrepareConfig(), report=report)
    assert (out / "train.txt").read_bytes() == b"a\nb\n" and (out / "val.txt").read_bytes() == b""
    # an explicit validation request (prepare kitti-odometry --val) adds to val.txt instead
    (out / "c").mkdir()
    (out / "c" / "cam.txt").write_text("50 0 31.5\n0 50 15.5\n0 0 1\n")
    report = P.PrepareReport(out=out, scenes=["c"])
    P.write_splits(out, P.existing_scenes(out), P.PrepareConfig(), val=["c"], report=report)
    assert (out / "train.txt").read_bytes() == b"a\nb\n" and (out / "val.txt").read_bytes() == b"c\n"


def test_prepare_refuses_a_users_list_entry_before_writing(capsys, tmp_path):
    frames = _frames(tmp_path)
    out = tmp_path / "data"
    out.mkdir()
    (out / "train.txt").write_text("ok\n../../elsewhere\n")
    before = _snapshot(tmp_path)
    fails(
        capsys,
        *_prepare_video(frames, out, "--name", "clip"),
        needles=[f"{out / 'train.txt'}:2: ../../elsewhere "],
    )
    assert _snapshot(tmp_path) == before  # no scene written


# --------------------------------------------------------------------------------------------
# an output that is one of the command's inputs
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def predictions(data, ckpt, module_tmp) -> Path:
    from workbench.cli import main

    out = module_tmp.mktemp("preds") / "P"
    assert main(["predict", str(ckpt), str(data), "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(
    "json_name, needle",
    [
        ("depth.npy", "is the same file as --predictions"),
        ("frames.txt", "is the same file as frames.txt beside --predictions"),
        ("link.npy", "is the same file as --predictions"),
        ("hard.npy", "is the same file as --predictions"),
        (".sfmwb-predictions.json", "is the record .sfmwb-predictions.json of the folder of --predictions"),
    ],
)
def test_eval_json_onto_its_predictions_is_refused(capsys, data, predictions, tmp_path, json_name, needle):
    P = tmp_path / "P"
    shutil.copytree(predictions, P)
    (P / "link.npy").symlink_to(P / "depth.npy")
    os.link(P / "depth.npy", P / "hard.npy")
    before = _snapshot(tmp_path)
    target = P / json_name
    fails(
        capsys,
        "eval", "depth", "--data", data, "--split", "all", "--predictions", P / "depth.npy", "--json", target,
        "--no-progress",
        needles=[f"--json {target}: ", needle],
    )  # fmt: skip
    assert _snapshot(tmp_path) == before


def test_eval_json_beside_its_predictions_is_written(capsys, data, predictions, tmp_path):
    P = tmp_path / "P"
    shutil.copytree(predictions, P)
    before = _snapshot(P)
    argv = ["eval", "depth", "--data", data, "--split", "all", "--predictions", P / "depth.npy"]
    code, _, err = cli(capsys, *argv, "--json", P / "eval.json", "--no-progress")
    assert code == 0, err
    assert (P / "eval.json").is_file() and {
        k: v for k, v in _snapshot(P).items() if k != "eval.json"
    } == before


@pytest.mark.parametrize(
    "target, needle",
    [
        ("train.txt", "is the split list train.txt of DATA"),
        ("val.txt", "is the split list val.txt of DATA"),
        ("synth_000/cam.txt", "is inside the scene folder synth_000 of DATA"),
        ("synth_000/essential_L3_s1.npz", "is inside the scene folder synth_000 of DATA"),
    ],
)
def test_essential_json_onto_the_datasets_own_files_is_refused(capsys, data, tmp_path, target, needle):
    ds = tmp_path / "ds"
    shutil.copytree(data, ds)
    before = _snapshot(tmp_path)
    fails(capsys, "essential", ds, "--json", ds / target, "--workers", "1", "--no-progress",
          needles=[f"--json {ds / target}: ", needle])  # fmt: skip
    assert _snapshot(tmp_path) == before
    # a report of its own beside the scenes is fine
    code, _, err = cli(
        capsys, "essential", ds, "--json", ds / "report.json", "--workers", "1", "--no-progress"
    )
    assert code == 0, err
    assert (ds / "report.json").is_file()


# --------------------------------------------------------------------------------------------
# scripts/study.py --work REL: relative to where it is run, never into the checkout
# --------------------------------------------------------------------------------------------


def test_study_relative_work_folder_is_where_the_user_runs_it(tmp_path):
    import json

    study = tmp_path / "study"
    study.mkdir()
    spec = {
        "format": "sfmwb-study",
        "version": 1,
        "name": "toy",
        "description": "a toy study",
        "data": {"stages": [["synth", "{data}", "--scenes", "2", "--val-scenes", "1", "--frames", "5",
                             "--height", "32", "--width", "64", "--seed", "0"]]},
        "schedule": {"steps": 1, "batch_size": 2, "height": 32, "width": 64, "val_every": 1,
                     "checkpoint_every": 1},
        "variants": ["sfmlearner-pytorch"],
        "seeds": [0],
    }  # fmt: skip
    (study / "study.json").write_text(json.dumps(spec))
    rel = f"work-{os.getpid()}"
    assert not (ROOT / rel).exists()
    try:
        proc = subprocess.run(
            [
                sys.executable,
                str(ROOT / "scripts" / "study.py"),
                "run",
                "study",
                "--work",
                rel,
                "--budget-min",
                "0",
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert (tmp_path / rel / "data" / ".study-data.json").is_file()
        assert read_split(tmp_path / rel / "data", "val") == ["synth_001"]
        assert not (ROOT / rel).exists()
    finally:
        shutil.rmtree(ROOT / rel, ignore_errors=True)  # what the old behaviour would have left
