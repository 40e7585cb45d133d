"""Nothing is left behind, whatever ends a writer: a failure, or a kill -9 at any point.

- every `sfmwb prepare` kind (walked from the parser) with a damaged frame fails with one line
  and leaves no empty --out folder it made itself;
- every writing command (the table WRITERS) is killed with SIGKILL exactly as it renames a
  temporary into place (``SFMWB_TEST_KILL_AT=<target name>``, read by workbench.atomic) and
  after increasing delays; then every reading command runs on what is left and either works or
  fails with one clear line (never a traceback), and after the writer runs again no temporary
  (``.NAME.PID.XXXXXXXX.tmp`` / ``.partial``) is left anywhere below the place.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support.cli_faults import error_line, fails

from workbench.atomic import is_own_temporary
from workbench.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--height", "32", "--width", "96"]


def _subcommands(parser, *path: str) -> list[str]:
    """The sub-command names below `sfmwb PATH...` (from the parser itself)."""
    import argparse

    for name in path:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(action.choices)


def _damage(image: Path) -> None:
    image.write_bytes(b"not an image")


def _png(path: Path, value: int, size=(24, 32)) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(value).integers(0, 255, (*size, 3), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)


def _kitti_raw(tmp: Path, make_synth, bad: bool) -> tuple[Path, list[str]]:
    root = make_synth(tmp / "raw", layout="kitti-raw", scenes=1, frames=6, val_scenes=0)
    if bad:
        _damage(sorted(root.glob("*/*_sync/image_02/data/*.png"))[-1])
    return root, ["--min-parallax", "0"]


def _kitti_odometry(tmp: Path, make_synth, bad: bool) -> tuple[Path, list[str]]:
    root = make_synth(tmp / "odom", layout="kitti-odometry", scenes=1, frames=6, val_scenes=0)
    if bad:
        _damage(sorted(root.glob("sequences/00/image_2/*.png"))[-1])
    return root, ["--min-parallax", "0"]


def _tum(tmp: Path, make_synth, bad: bool) -> tuple[Path, list[str]]:
    import cv2

    seq = tmp / "tum"
    rgb, depth, gt = ["# rgb"], ["# depth"], ["# gt"]
    for k in range(5):
        t = 10.0 + k / 30
        _png(seq / "rgb" / f"{t:.6f}.png", k)
        (seq / "depth").mkdir(exist_ok=True)
        cv2.imwrite(str(seq / "depth" / f"{t:.6f}.png"), np.full((24, 32), 5000, np.uint16))
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth.append(f"{t:.6f} depth/{t:.6f}.png")
        gt.append(f"{t:.4f} {k * 0.1} 0 0 0 0 0 1")
    for name, lines in (("rgb.txt", rgb), ("depth.txt", depth), ("groundtruth.txt", gt)):
        (seq / name).write_text("\n".join(lines) + "\n")
    if bad:
        _damage(sorted((seq / "rgb").iterdir())[-1])
    return seq, ["--fx", "30"]


def _sevenscenes(tmp: Path, make_synth, bad: bool) -> tuple[Path, list[str]]:
    import cv2

    seq = tmp / "kitchen" / "seq-01"
    seq.mkdir(parents=True)
    for k in range(5):
        img = np.random.default_rng(k).integers(0, 255, (24, 32, 3), dtype=np.uint8)
        assert cv2.imwrite(str(seq / f"frame-{k:06d}.color.jpg"), img)
        T = np.eye(4)
        T[0, 3] = 0.05 * k
        np.savetxt(seq / f"frame-{k:06d}.pose.txt", T)
    if bad:  # found before anything is written (prepare 7scenes checks every frame first)
        _damage(seq / "frame-000004.color.jpg")
    return seq, ["--stride", "1", "--fx", "30", "--min-parallax", "0"]


def _video(tmp: Path, make_synth, bad: bool) -> tuple[Path, list[str]]:
    frames = tmp / "frames"
    for k in range(5):
        _png(frames / f"{k:04d}.png", k)
    if bad:
        _damage(frames / "0004.png")
    return frames, ["--fx", "30", "--min-parallax", "0"]


# a valid input of each kind, or with one damaged frame (`bad`)
INPUT = {
    "kitti-raw": _kitti_raw,
    "kitti-odometry": _kitti_odometry,
    "tum": _tum,
    "7scenes": _sevenscenes,
    "video": _video,
}


def test_every_prepare_kind_has_an_input():
    assert sorted(_subcommands(build_parser(), "prepare")) == sorted(INPUT)


def _disk_full(*args, **kwargs):
    import errno

    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("fault", ["damaged frame", "disk full"])
@pytest.mark.parametrize("kind", sorted(INPUT))
def test_failed_prepare_leaves_no_empty_out_folder(kind, fault, tmp_path, make_synth, capsys, monkeypatch):
    """A damaged frame (found before or while the scene is written) or a write that fails once
    the scene is being written (--out made by then): one line, and no --out folder left."""
    src, extra = INPUT[kind](tmp_path, make_synth, bad=fault == "damaged frame")
    if fault == "disk full":
        from workbench.data import folders

        monkeypatch.setattr(folders.SceneWriter, "add_frame", _disk_full)
    out = tmp_path / "new" / "data"
    fails(capsys, "prepare", kind, src, "--out", out, *TINY, *extra)
    assert not out.exists(), sorted(out.rglob("*"))
    # a folder the user had is kept, even empty
    mine = tmp_path / "mine"
    mine.mkdir()
    fails(capsys, "prepare", kind, src, "--out", mine, *TINY, *extra)
    assert mine.is_dir() and not any(mine.iterdir())


# ------------------------------------------------------------------------------ the kill loop


def _temporaries(place: Path) -> list[Path]:
    """Every temporary of workbench.atomic below `place` (what `find -name '.*.tmp' -o -name
    '.*.partial'` lists, by the module's own pattern)."""
    found = []
    for folder, dirs, files in os.walk(place):
        found += [Path(folder) / n for n in dirs + files if is_own_temporary(n)]
    return sorted(found)


@pytest.fixture(scope="module")
def world(make_synth, module_tmp, tiny_train_argv):
    """A small dataset, a one-step run (its last.pt) and its predictions, made in this process."""
    from workbench.cli import main

    base = module_tmp.mktemp("kill_world")
    data = make_synth(base / "data", scenes=2, frames=8, val_scenes=1)
    run = base / "run"
    argv = tiny_train_argv(
        data, run, "--variant", "norm-only", "--steps", "1", "--checkpoint-every", "1", "--no-channels-last"
    )
    assert main(argv) == 0
    pred = base / "pred"
    assert main(["predict", str(run / "last.pt"), str(data), "--out", str(pred)]) == 0
    frames = base / "frames"
    for k in range(5):
        _png(frames / f"{k:04d}.png", k, size=(48, 64))
    return {"data": data, "run": run, "ckpt": run / "last.pt", "pred": pred, "frames": frames}


def _copy(src: Path, dst: Path) -> Path:
    """A copy whose big files are hard links (a writer replaces files by renaming, never in place)."""
    import shutil

    shutil.copytree(src, dst, copy_function=os.link)
    return dst


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _load_app(data: Path, model: Path):
    """What `sfmwb app` reads (and caches) before its server starts."""

    def read():
        from workbench.app.server import AppConfig, load_inputs

        load_inputs(AppConfig(data=data, models=(("m", model),)), log=lambda m: None)

    return read


def _tiny(*extra: str) -> list[str]:
    return ["--height", "32", "--width", "96", "--batch-size", "2", "--workers", "0", "--no-progress",
            "--no-channels-last", *extra]  # fmt: skip


# name -> setup (the place, from the world -> ctx), argv (the writer), kill_at (target names or
# patterns), place (the folder it writes, scanned for temporaries), readers (run on what a kill
# left: argv, or a callable), again (the next writer: argv or a callable; default argv)
WRITERS = {
    "train": dict(
        setup=lambda w, t: {"run": _copy(w["run"], t / "run")},
        argv=lambda w, c: ["train", w["data"], "--out", c["run"], *_tiny("--variant", "norm-only"),
                           "--steps", "2", "--checkpoint-every", "1", "--resume"],
        kill_at=("last.pt", "best.pt", "config.json"),
        place=lambda w, c: c["run"],
        readers=lambda w, c: [
            ["eval", "depth", "--data", w["data"], "--checkpoint", c["run"] / "last.pt", "--no-progress"],
            ["predict", c["run"] / "last.pt", w["data"], "--out", c["tmp"] / "p"],
        ],
    ),
    "predict": dict(
        setup=lambda w, t: {"pred": _copy(w["pred"], t / "pred")},  # replaced: the folder swap
        argv=lambda w, c: ["predict", w["ckpt"], w["data"], "--out", c["pred"],
                           "--poses"],
        kill_at=("pred", "depth.npy"),
        place=lambda w, c: c["tmp"],
        readers=lambda w, c: [
            ["eval", "depth", "--data", w["data"], "--predictions", c["pred"] / "depth.npy", "--no-progress"],
            _load_app(w["data"], c["pred"]),
        ],
    ),
    "synth": dict(
        setup=lambda w, t: {"out": t / "synth"},
        argv=lambda w, c: ["synth", c["out"], "--scenes", "2", "--frames", "6", "--height", "64", "--width",
                           "208", "--val-scenes", "1"],
        kill_at=("synth_001", "val.txt"),
        place=lambda w, c: c["out"],
        readers=lambda w, c: [
            ["eval", "depth", "--data", c["out"], "--checkpoint", w["ckpt"], "--no-progress"],
            ["essential", c["out"], "--no-progress"],
        ],
        again=lambda w, c: ["synth", c["out"], "--scenes", "2", "--frames", "6", "--height", "64", "--width",
                            "208", "--val-scenes", "1", "--overwrite"],
    ),
    "prepare": dict(
        setup=lambda w, t: {"out": t / "prepared"},
        argv=lambda w, c: ["prepare", "video", w["frames"], "--out", c["out"], "--fx", "30", "--min-parallax",
                           "0", *TINY],
        kill_at=("frames", "train.txt"),
        place=lambda w, c: c["out"],
        readers=lambda w, c: [["essential", c["out"], "--no-progress"], ["flow", c["out"], "--no-progress"]],
    ),
    "essential": dict(
        setup=lambda w, t: {"data": _copy(w["data"], t / "data")},
        argv=lambda w, c: ["essential", c["data"], "--workers", "2", "--no-progress"],
        kill_at=("essential_L3_s1.npz",),
        place=lambda w, c: c["data"],
        readers=lambda w, c: [
            ["eval", "pose", "--data", c["data"], "--checkpoint", w["ckpt"], "--no-progress"],
            ["train", c["data"], "--out", c["tmp"] / "run", *_tiny("--variant", "ours"), "--steps", "1"],
        ],
    ),
    "flow": dict(
        setup=lambda w, t: {"data": _copy(w["data"], t / "data")},
        argv=lambda w, c: ["flow", c["data"], "--no-progress"],
        kill_at=("flow_dis_L3_s1.npz",),
        place=lambda w, c: c["data"],
        readers=lambda w, c: [["eval", "depth", "--data", c["data"], "--checkpoint", w["ckpt"], "--moving",
                               "--no-progress"]],
    ),
    "app cache": dict(
        setup=lambda w, t: {"pred": _copy(w["pred"], t / "pred")},
        argv=lambda w, c: ["app", "--data", w["data"], "--model", f"m={c['pred']}", "--port",
                           str(_free_port())],
        kill_at=("synth_000-*",),
        place=lambda w, c: c["pred"],
        readers=lambda w, c: [_load_app(w["data"], c["pred"])],
        again=lambda w, c: _load_app(w["data"], c["pred"]),  # what writes the cache (no server)
    ),
}  # fmt: skip

# the first kill point of each writer in the default run, the others with -m slow
CASES = [
    pytest.param(name, at, id=f"{name}@{at}", marks=[pytest.mark.slow] if k else [])
    for name, spec in WRITERS.items()
    for k, at in enumerate(spec["kill_at"])
]


def _start(argv: list, **env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "workbench", *map(str, argv)],
        cwd=ROOT,
        env={**os.environ, **env},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _no_leftover_processes(leftover_processes) -> None:
    """The killed writer's children (pool workers, DataLoader workers) end with it."""
    deadline = time.monotonic() + 10
    while leftover_processes() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not leftover_processes()


def _read_what_is_left(world, ctx, spec, capsys) -> None:
    """Every reader either works or says what is wrong in one line; then the writer runs again
    and leaves no temporary anywhere in its place."""
    from support.cli_faults import cli

    for reader in spec["readers"](world, ctx):
        if callable(reader):
            from workbench.errors import WorkbenchError

            try:
                reader()
            except WorkbenchError as e:
                assert "\n" not in str(e), e
            continue
        code, out, err = cli(capsys, *reader)
        assert code == 0 or (code == 2 and error_line(err)), (reader, code, err)
    again = spec.get("again", spec["argv"])(world, ctx)
    if callable(again):
        again()
    else:
        code, out, err = cli(capsys, *again)
        assert code == 0, (again, err)
    left = _temporaries(spec["place"](world, ctx))
    assert not left, f"left after the writer ran again: {left}"


@pytest.mark.parametrize("name,at", CASES)
def test_killed_mid_write(name, at, world, tmp_path, capsys, leftover_processes):
    """SIGKILL exactly as the writer renames the temporary of `at` into place."""
    spec = WRITERS[name]
    ctx = {"tmp": tmp_path, **spec["setup"](world, tmp_path)}
    proc = _start(spec["argv"](world, ctx), SFMWB_TEST_KILL_AT=at)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL, f"never reached the write of {at}: {err}"
    assert _temporaries(spec["place"](world, ctx)), "the kill left no temporary: not mid-write"
    _no_leftover_processes(leftover_processes)
    _read_what_is_left(world, ctx, spec, capsys)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["train", "synth", "essential", "predict", "prepare"])
def test_killed_after_increasing_delays(name, world, tmp_path, capsys, leftover_processes):
    """SIGKILL at whatever the writer is doing after 0.5, 1.5, 3 and 5 s."""
    spec = WRITERS[name]
    for delay in (0.5, 1.5, 3.0, 5.0):
        tmp = tmp_path / f"after_{delay}"
        tmp.mkdir()
        ctx = {"tmp": tmp, **spec["setup"](world, tmp)}
        proc = _start(spec["argv"](world, ctx))
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            proc.kill()
        proc.communicate(timeout=60)
        _no_leftover_processes(leftover_processes)
        _read_what_is_left(world, ctx, spec, capsys)


@pytest.mark.parametrize("name", list(WRITERS))
def test_sigterm_mid_write_removes_its_temporary(name, world, tmp_path, capsys, monkeypatch):
    """SIGTERM (as Ctrl-C) exactly as the writer renames a temporary into place, in this process:
    exit status 143, 'interrupted', no traceback, and the writer's own temporary is gone at once
    (no next writer needed); the readers then work or say what is wrong in one line."""
    import fnmatch

    from support.cli_faults import cli

    from workbench import atomic

    spec = WRITERS[name]
    at = spec["kill_at"][0]
    fired = []

    def sigterm_once(target: Path) -> None:
        if not fired and fnmatch.fnmatchcase(target.name, at):
            fired.append(target)
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(atomic, "_test_kill_point", sigterm_once)
    ctx = {"tmp": tmp_path, **spec["setup"](world, tmp_path)}
    code, out, err = cli(capsys, *spec["argv"](world, ctx))
    assert fired, f"never reached the write of {at}"
    assert code == 128 + signal.SIGTERM, (code, err)
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "interrupted", err
    assert not _temporaries(spec["place"](world, ctx))
    monkeypatch.undo()
    _read_what_is_left(world, ctx, spec, capsys)
