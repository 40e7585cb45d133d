"""Every input file is read by one reader that checks it (workbench.data.checked).

The tests are generated over a table of readers: for each, a writer of a good file, the line
the damages hit, and the damages that apply (NaN, inf, truncated, 0 bytes, wrong count). A
damaged file is refused with one line that names it; the good file reads. A coverage test
keeps the table whole: every ``read_*`` of the data modules is in it or is exempt with a reason.
Then the commands: damaged inputs stop `sfmwb` with exit status 2 and one line naming the file,
and nothing is written; dot-named (temporary) scene folders are never scenes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from support.cli_faults import cli, error_line, fails
from test_kitti_tree import make_kitti_raw

from workbench.data import checked, folders, kitti, oxts, sevenscenes, tum
from workbench.data.folders import SceneData, format_poses, load_scene, scene_folder_names
from workbench.errors import WorkbenchError
from workbench.evaluation import predictions
from workbench.geometry_np import euler_to_rotation

DAMAGES = ("nan", "inf", "truncated", "empty", "wrong_count")


def _poses(n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        T[i, :3, :3] = euler_to_rotation(np.array([0.01 * i, -0.02 * i, 0.03]))
        T[i, :3, 3] = [0.1 * i, -0.05, 1.2 * i]
    return T


# --------------------------------------------------------------------------------------------
# Good files, one writer per format
# --------------------------------------------------------------------------------------------


def _write_poses(path: Path) -> None:
    path.write_text(format_poses(_poses(3)))


def _write_cam(path: Path) -> None:
    np.savetxt(path, [[50.0, 0, 48], [0, 50, 16], [0, 0, 1]])


def _write_cam_to_cam(path: Path) -> None:
    P = np.array([[50.0, 0, 49.5, 0], [0, 50, 19.5, 0], [0, 0, 1, 0]])
    P3 = P.copy()
    P3[0, 3] = -27.0
    kitti.write_calib_cam_to_cam(
        path, {2: P, 3: P3}, (40, 100), euler_to_rotation(np.array([0.004, -0.007, 0.01]))
    )


def _write_velo_to_cam(path: Path) -> None:
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    T[:3, 3] = [-0.004, -0.076, -0.27]
    kitti.write_calib_velo_to_cam(path, T)


def _write_imu_to_velo(path: Path) -> None:
    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(np.array([0.0148, -0.002, -0.0008]))
    T[:3, 3] = [-0.81, 0.32, -0.80]
    kitti.write_calib_imu_to_velo(path, T)


def _write_odometry_calib(path: Path) -> None:
    P = np.array([[707.0, 0, 601.9, 0], [0, 707.0, 183.1, 0], [0, 0, 1, 0]])
    kitti.write_odometry_calib(path, [P, P, P, P], None)


def _write_times(path: Path) -> None:
    path.write_text("0.000000e+00\n1.036500e-01\n2.072100e-01\n")


def _write_groundtruth(path: Path) -> None:
    path.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        "1341847980.7900 -0.6832 2.6909 1.7373 0.0003 0.8617 -0.5072 -0.0145\n"
        "1341847980.8000 -0.6821 2.6914 1.7371 0.0003 0.8617 -0.5073 -0.0146\n"
        "1341847980.8100 -0.6811 2.6918 1.7368 0.0004 0.8616 -0.5074 -0.0147\n"
    )


def _write_7scenes_pose(path: Path) -> None:
    np.savetxt(path, _poses(2)[1], fmt="%.9e")


def _write_snippet(path: Path) -> None:
    T = np.linalg.inv(_poses(1)[0])[None] @ _poses(3)
    path.write_text(predictions.format_snippet([0.0, 0.1, 0.2], T))


def _write_oxts(path: Path) -> None:
    oxts.write_oxts_file(path, [49.0113, 8.4243, 112.5, 0.01, 0.02, -0.3] + [0.1] * 19 + [4, 7, 4, 4, 0])


def _write_velodyne(path: Path) -> None:
    rng = np.random.default_rng(0)
    kitti.write_velodyne(path, rng.uniform(-20, 20, size=(50, 4)).astype(np.float32))


def _write_depth(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.full((4, 6), 7.5, np.float32))


def _write_flow(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.full((4, 6, 2), 0.5, np.float32))


def _scene_of(path: Path) -> SceneData:
    """A SceneData whose frame 0 has `path` as its depth or flow file (scene/<kind>/000000...)."""
    scene = path.parent.parent
    return SceneData(path=scene, image_paths=(scene / "000000.png",), K=np.eye(3), poses=None)


# --------------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Reader:
    """One reader: `read(path)` of a good file written by `write(path)`; text damages hit line
    `line` (1-based) or the line starting with `key`; `kind` "text", "binary" (16-byte velodyne
    points) or "npy"; `damages`: those that apply (a list of timestamps cannot be told truncated)."""

    name: str
    filename: str
    write: Callable[[Path], None]
    read: Callable[[Path], object]
    covers: tuple[str, ...]
    line: int | None = 1
    key: str | None = None
    kind: str = "text"
    damages: tuple[str, ...] = DAMAGES


READERS = [
    Reader(
        "poses.txt",
        "poses.txt",
        _write_poses,
        lambda p: folders.read_poses_file(p, expected=3),
        ("folders.read_poses_file",),
        line=2,
    ),
    Reader(
        "cam.txt",
        "cam.txt",
        _write_cam,
        lambda p: folders.check_intrinsics(folders.read_matrix(p, (3, 3)), p),
        ("folders.read_matrix",),
        line=2,
    ),
    Reader(
        "calib_cam_to_cam.txt",
        "calib_cam_to_cam.txt",
        _write_cam_to_cam,
        lambda p: kitti.read_cam_to_cam(p, 2),
        ("kitti.read_cam_to_cam",),
        key="P_rect_02:",
    ),
    Reader(
        "calib_velo_to_cam.txt",
        "calib_velo_to_cam.txt",
        _write_velo_to_cam,
        kitti.read_velo_to_cam,
        ("kitti.read_velo_to_cam",),
        key="T:",
    ),
    Reader(
        "calib_imu_to_velo.txt",
        "calib_imu_to_velo.txt",
        _write_imu_to_velo,
        kitti.read_imu_to_velo,
        ("kitti.read_imu_to_velo",),
        key="R:",
    ),
    Reader(
        "odometry calib.txt",
        "calib.txt",
        _write_odometry_calib,
        kitti.read_odometry_calib,
        ("kitti.read_odometry_calib",),
        key="P3:",
    ),
    # one number a line and no count: a file cut at a line's end is a shorter, valid list
    Reader(
        "times.txt",
        "times.txt",
        _write_times,
        kitti.read_times,
        ("kitti.read_times",),
        line=2,
        damages=("nan", "inf", "empty", "wrong_count"),
    ),
    Reader(
        "TUM groundtruth.txt",
        "groundtruth.txt",
        _write_groundtruth,
        tum.read_groundtruth,
        ("tum.read_groundtruth", "tum.read_file_list"),
        line=3,
        damages=("nan", "inf", "empty", "wrong_count", "truncated"),
    ),
    Reader(
        "7-Scenes pose",
        "frame-000000.pose.txt",
        _write_7scenes_pose,
        sevenscenes.read_pose,
        ("sevenscenes.read_pose",),
        line=2,
    ),
    Reader(
        "snippet pose file",
        "000000.txt",
        _write_snippet,
        lambda p: predictions.read_snippet_file(p, expected_lines=3),
        ("predictions.read_snippet_file",),
        line=2,
    ),
    Reader("OXTS file", "0000000000.txt", _write_oxts, oxts.read_oxts_file, ("oxts.read_oxts_file",), line=1),
    Reader(
        "velodyne scan",
        "0000000000.bin",
        _write_velodyne,
        kitti.read_velodyne,
        ("kitti.read_velodyne",),
        line=None,
        kind="binary",
    ),
    Reader(
        "depth .npy",
        "scene/depth/000000.npy",
        _write_depth,
        lambda p: _scene_of(p).read_depth(0),
        ("SceneData.read_depth",),
        line=None,
        kind="npy",
    ),
    Reader(
        "flow .npy",
        "scene/flow/000000_next.npy",
        _write_flow,
        lambda p: _scene_of(p).read_flow(0, "next"),
        ("SceneData.read_flow",),
        line=None,
        kind="npy",
    ),
]

# read_* functions of the data modules that need no entry, and why
EXEMPT = {
    "folders.read_text_file": "text only: every reader above goes through it",
    "folders.read_image": "images: check_image_file and test_faults' damaged-image tests",
    "folders.read_split": "scene names, no numbers",
    "kitti.read_calib_file": "parses 'key: numbers'; calib_values checks each key a reader takes",
    "kitti.read_eigen_files": "file names, no numbers",
    "kitti.read_test_scenes": "drive names, no numbers",
    "kitti.read_static_frames": "drive names and frame numbers, parsed as integers",
    "tum.read_image_list": "read_file_list's timestamps (covered) and file names",
    "tum.read_depth_png": "16-bit integer PNG: always finite; type and size checked in test_tum",
    "sevenscenes.read_depth_png": "16-bit integer PNG: always finite; type and size checked",
    "oxts.read_oxts_drive": "one read_oxts_file per frame; missing files in test_oxts",
}


def test_every_reader_is_in_the_table_or_exempt():
    modules = {"folders": folders, "kitti": kitti, "tum": tum, "sevenscenes": sevenscenes, "oxts": oxts}
    found = {f"{m}.{name}" for m, mod in modules.items() for name in mod.__all__ if name.startswith("read_")}
    found |= {"predictions.read_snippet_file", "SceneData.read_depth", "SceneData.read_flow"}
    covered = {c for r in READERS for c in r.covers}
    assert found - covered - set(EXEMPT) == set(), "readers without a table entry"
    assert (covered | set(EXEMPT)) - found == set(), "table entries for readers that do not exist"


# --------------------------------------------------------------------------------------------
# Damages
# --------------------------------------------------------------------------------------------


def _target_line(reader: Reader, lines: list[str]) -> int:
    if reader.key is not None:
        return next(k for k, ln in enumerate(lines) if ln.startswith(reader.key))
    return reader.line - 1


def _damage_text(path: Path, reader: Reader, damage: str) -> None:
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    k = _target_line(reader, lines)
    words = lines[k].split()
    if damage in ("nan", "inf"):
        lines[k] = " ".join(words[:-1] + [damage]) + "\n"
    elif damage == "wrong_count":
        lines[k] = " ".join(words + ["1.5"]) + "\n"
    elif damage == "truncated":  # cut in the middle of the line: it and all after it are lost
        path.write_text("".join(lines[:k]) + lines[k][: len(lines[k]) // 2])
        return
    path.write_text("".join(lines))


def _damage_binary(path: Path, damage: str) -> None:
    data = bytearray(path.read_bytes())
    if damage in ("nan", "inf"):
        pts = np.frombuffer(bytes(data), np.float32).copy()
        pts[9] = np.nan if damage == "nan" else np.inf
        data = bytearray(pts.tobytes())
    elif damage == "truncated":
        data = data[:-6]
    elif damage == "wrong_count":  # one value of the last point missing
        data = data[:-4]
    path.write_bytes(bytes(data))


def _damage_npy(path: Path, damage: str) -> None:
    a = np.load(path)
    if damage in ("nan", "inf"):
        a.flat[3] = np.nan if damage == "nan" else np.inf
        np.save(path, a)
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "wrong_count":
        np.save(path, np.zeros(a.shape[:2] + (3,), a.dtype))


def damage_file(path: Path, reader: Reader, damage: str) -> None:
    if damage == "empty":
        path.write_bytes(b"")
    elif reader.kind == "text":
        _damage_text(path, reader, damage)
    elif reader.kind == "binary":
        _damage_binary(path, damage)
    else:
        _damage_npy(path, damage)


CASES = [(r, d) for r in READERS for d in r.damages]


@pytest.mark.parametrize("reader", READERS, ids=[r.name for r in READERS])
def test_good_file_reads(tmp_path, reader):
    path = tmp_path / reader.filename
    path.parent.mkdir(parents=True, exist_ok=True)
    reader.write(path)
    reader.read(path)


@pytest.mark.parametrize("reader, damage", CASES, ids=[f"{r.name}-{d}" for r, d in CASES])
def test_damaged_file_is_refused_in_one_line_naming_it(tmp_path, reader, damage):
    path = tmp_path / reader.filename
    path.parent.mkdir(parents=True, exist_ok=True)
    reader.write(path)
    before = path.read_bytes()
    damage_file(path, reader, damage)
    assert path.read_bytes() != before  # the damage did something
    with pytest.raises(WorkbenchError) as e:
        reader.read(path)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg, msg


# --------------------------------------------------------------------------------------------
# Poses: values that are finite but absurd
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda v: v.__setitem__(3, 1e300), "absurd"),
        (lambda v: v.__setitem__(11, -2e6), "absurd"),
        (lambda v: v.__setitem__(0, 2.0), "not a rotation"),
        (lambda v: v.__setitem__(slice(0, 3), [-1.0, 0, 0]), "not a rotation"),
    ],
    ids=["1e300", "2000-km", "stretched", "mirrored"],
)
def test_pose_file_refuses_absurd_values_naming_the_line(tmp_path, edit, needle):
    path = tmp_path / "poses.txt"
    _write_poses(path)
    lines = path.read_text().splitlines()
    values = [float(v) for v in lines[1].split()]
    edit(values)
    lines[1] = " ".join(repr(v) for v in values)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(WorkbenchError, match=needle) as e:
        folders.read_poses_file(path)
    assert str(e.value).startswith(f"{path}:2: ")


def test_rigid_poses_tolerates_recorded_drift():
    T = _poses(2)
    T[1, :3, :3] *= 1 + 3e-4  # 7-Scenes' poses drift this far off orthonormal
    checked.rigid_poses(T, "x.txt")
    T[1, :3, :3] *= 1.01
    with pytest.raises(WorkbenchError, match="x.txt: pose 1: pose rotation block is not a rotation"):
        checked.rigid_poses(T, "x.txt")


# --------------------------------------------------------------------------------------------
# The commands
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(make_synth, module_tmp) -> Path:
    """Two scenes of 5 frames at 32x96 with poses.txt and depth/. Read-only: copy it to change it."""
    return make_synth(
        module_tmp.mktemp("readers") / "data", scenes=2, frames=5, height=32, width=96, moving=0
    )


@pytest.fixture
def copy(data, tmp_path) -> Path:
    dst = tmp_path / "data"
    shutil.copytree(data, dst)
    return dst


def _edit_line(path: Path, lineno: int, word: int, value: str) -> None:
    lines = path.read_text().splitlines()
    words = lines[lineno - 1].split()
    words[word] = value
    lines[lineno - 1] = " ".join(words)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("value, needle", [("nan", "non-finite"), ("inf", "non-finite"), ("1e300", "absurd")])
def test_eval_pose_refuses_a_damaged_poses_txt(capsys, copy, tmp_path, value, needle):
    poses = copy / "synth_000" / "poses.txt"
    _edit_line(poses, 3, 7, value)
    report = tmp_path / "pose.json"
    argv = [
        "eval",
        "pose",
        "--data",
        copy,
        "--split",
        "all",
        "--five-point",
        "--no-progress",
        "--json",
        report,
    ]
    code, _, err = cli(capsys, *argv)
    assert code == 2 and "Warning" not in err, err  # no traceback, no numpy warning
    line = error_line(err)
    assert line.startswith(f"error: {poses}:3: ") and needle in line, line
    assert not report.exists()


def test_eval_pose_refuses_a_damaged_cam_txt(capsys, copy, tmp_path):
    cam = copy / "synth_001" / "cam.txt"
    _edit_line(cam, 1, 0, "nan")
    fails(
        capsys,
        "eval",
        "pose",
        "--data",
        copy,
        "--split",
        "all",
        "--five-point",
        "--no-progress",
        needles=[cam, "non-finite"],
    )


def test_eval_pose_refuses_a_damaged_snippet_file(capsys, copy, tmp_path):
    pred = tmp_path / "pred"
    (pred / "synth_000").mkdir(parents=True)
    T = load_scene(copy / "synth_000").poses
    for first in range(3):
        T_first = np.linalg.inv(T[first])[None] @ T[first : first + 3]
        (pred / "synth_000" / f"{first:06d}.txt").write_text(
            predictions.format_snippet([0, 0.1, 0.2], T_first)
        )
    bad = pred / "synth_000" / "000001.txt"
    _edit_line(bad, 2, 2, "inf")
    report = tmp_path / "pose.json"
    fails(
        capsys,
        "eval",
        "pose",
        "--data",
        copy,
        "--split",
        "all",
        "--predictions",
        pred,
        "--no-progress",
        "--json",
        report,
        needles=[f"{bad}:2:", "non-finite"],
    )
    assert not report.exists()


def _odometry_tree(root: Path, n: int = 5) -> Path:
    """A trimmed KITTI odometry root: sequences/00/image_2, calib.txt, times.txt and poses/00.txt."""
    import cv2

    seq = root / "sequences" / "00"
    (seq / "image_2").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), rng.integers(0, 255, (40, 100, 3), dtype=np.uint8))
    _write_odometry_calib(seq / "calib.txt")
    (seq / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n)))
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text(format_poses(_poses(n)))
    return root


@pytest.mark.parametrize(
    "value, needle", [("nan", "non-finite"), ("1e300", "absurd"), ("3.0", "not a rotation")]
)
def test_kitti_odometry_poses_are_checked_by_prepare_and_eval(capsys, tmp_path, value, needle):
    root = _odometry_tree(tmp_path / "odom")
    poses = root / "poses" / "00.txt"
    _edit_line(poses, 4, 3 if value != "3.0" else 0, value)
    out = tmp_path / "data"
    fails(
        capsys,
        "prepare",
        "kitti-odometry",
        root,
        "--out",
        out,
        "--height",
        "32",
        "--width",
        "96",
        "--min-parallax",
        "0",
        needles=[f"{poses}:4:", needle],
    )
    assert not out.exists()
    fails(
        capsys,
        "eval",
        "pose",
        "--kitti-odometry",
        root,
        "--sequence",
        "00",
        "--five-point",
        "--no-progress",
        needles=[f"{poses}:4:", needle],
    )


def _raw(tmp_path: Path, n: int = 5) -> tuple[Path, Path]:
    raw = make_kitti_raw(tmp_path / "raw", {1: n})
    return raw, raw / "2011_09_26" / "2011_09_26_drive_0001_sync"


def _prepare_raw(raw: Path, out: Path, *extra) -> list:
    return [
        "prepare",
        "kitti-raw",
        raw,
        "--out",
        out,
        "--height",
        "32",
        "--width",
        "96",
        "--min-parallax",
        "0",
        *extra,
    ]


@pytest.mark.parametrize(
    "damage, needle",
    [
        (lambda p: p.write_bytes(b""), "empty (0 bytes)"),
        (lambda p: p.write_bytes(p.read_bytes()[:-6]), "truncated"),
        (lambda p: p.write_bytes(np.full(8, np.nan, np.float32).tobytes()), "non-finite"),
    ],
    ids=["empty", "truncated", "nan"],
)
def test_prepare_kitti_raw_refuses_a_damaged_scan(capsys, tmp_path, damage, needle):
    raw, drive = _raw(tmp_path)
    scan = drive / "velodyne_points" / "data" / "0000000002.bin"
    damage(scan)
    out = tmp_path / "data"
    fails(capsys, *_prepare_raw(raw, out), needles=[scan, needle])
    assert not out.exists()


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("P_rect_02:", "nan", "non-finite"),
        ("R_rect_00:", None, "expected 9"),
        ("S_rect_02:", "x", "'x' is not a number"),
    ],
)
def test_prepare_kitti_raw_refuses_a_damaged_calibration(capsys, tmp_path, key, value, needle):
    raw, _ = _raw(tmp_path)
    calib = raw / "2011_09_26" / "calib_cam_to_cam.txt"
    lines = calib.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith(key))
    lines[k] = lines[k] + " 0.5" if value is None else " ".join(lines[k].split()[:-1] + [value])
    calib.write_text("\n".join(lines) + "\n")
    out = tmp_path / "data"
    fails(capsys, *_prepare_raw(raw, out), needles=[f"{calib}:{k + 1}:", needle])
    assert not out.exists()


def test_a_frame_of_another_size_is_named_by_its_path(capsys, tmp_path):
    import cv2

    raw, drive = _raw(tmp_path)
    frame = drive / "image_02" / "data" / "0000000003.png"
    cv2.imwrite(str(frame), np.zeros((30, 80, 3), np.uint8))
    out = tmp_path / "data"
    fails(
        capsys,
        *_prepare_raw(raw, out),
        needles=[f"error: {frame}: image size 80x30", "0000000000.png (100x40)"],
    )
    assert not out.exists()


class TestKeptScenes:
    def test_a_kept_raw_scene_of_another_size_is_refused(self, capsys, tmp_path):
        raw, _ = _raw(tmp_path)
        out = tmp_path / "data"
        assert cli(capsys, *_prepare_raw(raw, out))[0] == 0
        scene = out / "2011_09_26_drive_0001_sync_02"
        before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}
        argv = [
            "prepare",
            "kitti-raw",
            raw,
            "--out",
            out,
            "--height",
            "64",
            "--width",
            "192",
            "--min-parallax",
            "0",
        ]
        fails(
            capsys,
            *argv,
            needles=[f"error: {scene}: kept from an earlier prepare at 96x32", "192x64", "--force"],
        )
        assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*")} == before  # nothing written
        assert cli(capsys, *argv, "--force")[0] == 0
        assert load_scene(scene).read_image(0).shape == (64, 192, 3)

    def test_a_kept_raw_scene_of_other_intrinsics_is_refused(self, capsys, tmp_path):
        raw, _ = _raw(tmp_path)
        out = tmp_path / "data"
        assert cli(capsys, *_prepare_raw(raw, out))[0] == 0
        calib = raw / "2011_09_26" / "calib_cam_to_cam.txt"
        calib.write_text(
            calib.read_text().replace("P_rect_02: 5.000000000000e+01", "P_rect_02: 6.000000000000e+01")
        )
        cam = out / "2011_09_26_drive_0001_sync_02" / "cam.txt"
        fails(
            capsys,
            *_prepare_raw(raw, out),
            needles=[f"error: {cam}: kept from an earlier prepare with other intrinsics"],
        )

    def test_a_kept_odometry_scene_of_another_size_is_refused(self, capsys, tmp_path):
        root = _odometry_tree(tmp_path / "odom")
        out = tmp_path / "data"
        argv = ["prepare", "kitti-odometry", root, "--out", out, "--min-parallax", "0", "--height", "32"]
        assert cli(capsys, *argv, "--width", "96")[0] == 0
        fails(
            capsys,
            *argv,
            "--width",
            "128",
            needles=[f"error: {out / '00'}: kept from an earlier prepare at 96x32"],
        )

    def test_an_unchanged_rerun_keeps_its_scenes(self, capsys, tmp_path):
        raw, _ = _raw(tmp_path)
        out = tmp_path / "data"
        assert cli(capsys, *_prepare_raw(raw, out))[0] == 0
        code, stdout, _ = cli(capsys, *_prepare_raw(raw, out))
        assert code == 0 and "2 existing scenes kept" in stdout


# --------------------------------------------------------------------------------------------
# Dot-named folders are never scenes
# --------------------------------------------------------------------------------------------


def _with_partial(copy: Path) -> Path:
    """A copy of synth_001 under the temporary name a killed writer leaves (workbench.atomic)."""
    partial = copy / ".synth_001.4242.abcdefgh.partial"
    shutil.copytree(copy / "synth_001", partial)
    return partial


def test_scene_discovery_skips_dot_named_folders(copy):
    _with_partial(copy)
    (copy / ".hidden").mkdir()
    (copy / ".hidden" / "cam.txt").write_text("50 0 48\n0 50 16\n0 0 1\n")
    assert scene_folder_names(copy) == ["synth_000", "synth_001"]
    assert [s.name for s in folders.list_scenes(copy)] == ["synth_000", "synth_001"]


def test_eval_pose_scores_no_partial_scene(capsys, copy, tmp_path):
    _with_partial(copy)
    report = tmp_path / "pose.json"
    code, _, err = cli(
        capsys,
        "eval",
        "pose",
        "--data",
        copy,
        "--split",
        "all",
        "--five-point",
        "--no-progress",
        "--json",
        report,
    )
    assert code == 0, err
    assert {s["scene"] for s in json.loads(report.read_text())["snippets"]} == {"synth_000", "synth_001"}


def test_eval_depth_scores_no_partial_scene(capsys, copy, tmp_path):
    _with_partial(copy)
    n = sum(len(load_scene(copy / name).depth_frames) for name in ("synth_000", "synth_001"))
    pred = tmp_path / "pred.npy"
    np.save(pred, np.ones((n, 32, 96), np.float32))
    report = tmp_path / "depth.json"
    code, _, err = cli(
        capsys,
        "eval",
        "depth",
        "--data",
        copy,
        "--split",
        "all",
        "--predictions",
        pred,
        "--no-progress",
        "--json",
        report,
    )
    assert code == 0, err  # a partial scene's frames would need rows of their own
    assert json.loads(report.read_text())["n_images"] == n


def test_prepare_lists_no_partial_scene(capsys, tmp_path):
    raw, _ = _raw(tmp_path)
    out = tmp_path / "data"
    assert cli(capsys, *_prepare_raw(raw, out, "--cams", "2"))[0] == 0
    partial = out / ".2011_09_26_drive_0001_sync_03.4242.abcdefgh.partial"
    shutil.copytree(out / "2011_09_26_drive_0001_sync_02", partial)
    assert cli(capsys, *_prepare_raw(raw, out, "--cams", "2"))[0] == 0
    listed = (out / "train.txt").read_text().split() + (out / "val.txt").read_text().split()
    assert set(listed) == {"2011_09_26_drive_0001_sync_02"}
