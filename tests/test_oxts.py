"""KITTI raw OXTS poses (workbench.data.oxts) and `sfmwb prepare kitti-raw`'s poses.txt.

The fixtures are written from known camera poses through the INVERSE of the devkit's chain,
coded here on its own (Mercator inverse, Euler angles out of R = Rz Ry Rx, the calibration
chain inverted), so reading them back must give the known poses to 1e-6.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.cli_faults import cli, fails
from test_kitti_tree import make_kitti_raw

from workbench.data import kitti, oxts
from workbench.data.folders import load_scene
from workbench.errors import WorkbenchError

R_EARTH = 6378137.0
LAT0, LON0, ALT0 = 49.011, 8.4243, 112.5  # Karlsruhe, where KITTI drove
DATE = "2011_09_26"


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rz(rz) @ Ry(ry) @ Rx(rx), written out here (not the module's)."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _rigid(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# IMU (x forward, y left, z up) -> velodyne: a small rotation and the rig's offsets (metres)
T_VELO_IMU = _rigid(_rot(0.0148, -0.002, -0.0008), [-0.81, 0.32, -0.80])
# velodyne -> camera 0: the axis change (x right, y down, z forward) and a small rotation
AXES = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
T_CAM0_VELO = _rigid(_rot(0.003, -0.007, 0.015) @ AXES, [-0.004, -0.076, -0.27])
R_RECT_00 = _rot(0.0043, -0.0074, 0.0098)
FX = 721.5377
P_RECT = {
    2: np.array([[FX, 0, 609.6, 44.857], [0, FX, 172.9, 0.216], [0, 0, 1, 0.0027]]),
    3: np.array([[FX, 0, 609.6, -339.52], [0, FX, 172.9, 2.2e-3], [0, 0, 1, 0.0027]]),
}


def _T_cam_imu(P: np.ndarray, T_velo_imu=T_VELO_IMU, T_cam0_velo=T_CAM0_VELO, R_rect=R_RECT_00):
    """The rectified camera's T_camX_imu, from its own statement: rectified camera X sits
    P[0, 3] / P[0, 0] along x from rectified camera 0."""
    T_camX_rect0 = _rigid(np.eye(3), [P[0, 3] / P[0, 0], 0, 0])
    return T_camX_rect0 @ _rigid(R_rect, [0, 0, 0]) @ T_cam0_velo @ T_velo_imu


def drive_poses(n: int) -> np.ndarray:
    """Hand-made T_first_cam (n, 4, 4) of camera 2: about 1 m a frame forward (+z), turning
    right 2 degrees a frame, pitching and rolling a little, climbing a few centimetres."""
    out, T = [], np.eye(4)
    for i in range(n):
        out.append(T.copy())
        # a step in the camera's own frame (x right, y down, z forward); yaw about -y is a right turn
        step = _rigid(_rot(0.004 * np.sin(i), -0.035, 0.003 * np.cos(i)), [0.02, -0.03, 1.1 + 0.05 * i])
        T = T @ step
    return np.stack(out)


def oxts_packets(T_first_cam: np.ndarray, P: np.ndarray, **calib) -> np.ndarray:
    """OXTS packets (n, 30) of a drive whose camera with projection P moves by T_first_cam:
    the inverse chain. The first frame's IMU sits at (LAT0, LON0, ALT0), heading 30 degrees."""
    T_cam_imu = _T_cam_imu(P, **calib)
    # place the first camera so that its IMU is level, heading 30 degrees north of east
    R_world_imu0 = _rot(0.0, 0.0, np.deg2rad(30.0))
    R_W = R_world_imu0 @ T_cam_imu[:3, :3].T @ np.eye(3)  # T_world_first rotation
    scale = np.cos(np.deg2rad(LAT0))
    m0 = np.array(
        [
            scale * R_EARTH * np.deg2rad(LON0),
            scale * R_EARTH * np.log(np.tan(np.pi * (90.0 + LAT0) / 360.0)),
            ALT0,
        ]
    )
    T_W = _rigid(R_W, [0, 0, 0])
    T_W[:3, 3] = m0 - (T_W @ T_cam_imu)[:3, 3]
    packets = []
    for T in T_first_cam:
        T_world_imu = T_W @ T @ T_cam_imu
        R, (x, y, z) = T_world_imu[:3, :3], T_world_imu[:3, 3]
        lon = np.rad2deg(x / (scale * R_EARTH))
        lat = 360.0 / np.pi * np.arctan(np.exp(y / (scale * R_EARTH))) - 90.0
        roll, pitch, yaw = np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-R[2, 0]), np.arctan2(R[1, 0], R[0, 0])
        rest = [0.1] * 17 + [0.43, 0.058, 4, 7, 4, 4, 0]  # velocities ... and the status codes
        packets.append([lat, lon, z, roll, pitch, yaw, *rest])
    return np.array(packets)


class TestReadOxtsFile:
    def _write(self, tmp_path, text) -> Path:
        p = tmp_path / "0000000000.txt"
        p.write_text(text)
        return p

    def test_reads_thirty_values(self, tmp_path):
        packet = oxts_packets(drive_poses(1), P_RECT[2])[0]
        p = tmp_path / "0000000000.txt"
        oxts.write_oxts_file(p, packet)
        np.testing.assert_array_equal(oxts.read_oxts_file(p), packet)
        # the six values that make a pose lead the line, in dataformat.txt's order, and the
        # indices the pose code reads them by point at them
        by_name = {
            "lat": oxts.LAT,
            "lon": oxts.LON,
            "alt": oxts.ALT,
            "roll": oxts.ROLL,
            "pitch": oxts.PITCH,
            "yaw": oxts.YAW,
        }
        assert len(oxts.OXTS_FIELDS) == 30 and list(by_name.values()) == list(range(6))
        assert [oxts.OXTS_FIELDS[i] for i in by_name.values()] == list(by_name)

    def test_missing_fields_are_named(self, tmp_path):
        p = self._write(tmp_path, " ".join(["1.0"] * 27) + "\n")
        with pytest.raises(
            WorkbenchError,
            match=r"0000000000.txt:1: 27 of the 30 OXTS values; missing posmode, velmode, orimode",
        ):
            oxts.read_oxts_file(p)

    @pytest.mark.parametrize(
        "index, value, needle",
        [(0, "nan", "non-finite"), (5, "inf", "non-finite"), (0, "91.0", "lat 91"), (1, "-181", "lon -181"),
         (4, "2.0", "pitch 2"), (3, "x", "'x' is not a number")],
    )  # fmt: skip
    def test_bad_values_are_refused(self, tmp_path, index, value, needle):
        values = ["49.0", "8.4", "110", "0.01", "0.02", "-0.3"] + ["0.5"] * 24
        values[index] = value
        p = self._write(tmp_path, " ".join(values) + "\n")
        with pytest.raises(WorkbenchError) as e:
            oxts.read_oxts_file(p)
        assert str(p) in str(e.value) and needle in str(e.value)

    def test_a_drive_needs_one_file_per_frame(self, tmp_path):
        drive = tmp_path / "drive"
        oxts.oxts_folder(drive).mkdir(parents=True)
        for f, packet in enumerate(oxts_packets(drive_poses(3), P_RECT[2])):
            oxts.write_oxts_file(oxts.oxts_path(drive, f), packet)
        assert oxts.read_oxts_drive(drive, [0, 2]).shape == (2, 30)
        with pytest.raises(
            WorkbenchError, match=r"0000000003.txt: missing: no OXTS for image frame 3 \(3 OXTS"
        ):
            oxts.read_oxts_drive(drive, [0, 1, 2, 3])


class TestPoseChain:
    def test_first_frame_at_the_mercator_origin_and_the_devkit_rotation(self):
        packet = np.zeros(30)
        packet[:6] = [LAT0, LON0, ALT0, 0.1, -0.2, 0.3]
        T = oxts.poses_from_oxts(packet[None])[0]
        s = np.cos(np.deg2rad(LAT0))
        y = s * R_EARTH * np.log(np.tan(np.pi * (90 + LAT0) / 360))
        np.testing.assert_allclose(T[:3, 3], [s * R_EARTH * np.deg2rad(LON0), y, ALT0])
        np.testing.assert_allclose(T[:3, :3], _rot(0.1, -0.2, 0.3), atol=1e-15)

    def test_north_is_plus_y_east_is_plus_x(self):
        p = np.zeros((3, 30))
        p[:, :3] = [[LAT0, LON0, 0.0], [LAT0 + 1e-4, LON0, 0.0], [LAT0, LON0 + 1e-4, 0.0]]
        T = oxts.poses_from_oxts(p)
        d_north, d_east = T[1, :3, 3] - T[0, :3, 3], T[2, :3, 3] - T[0, :3, 3]
        assert d_north[1] == pytest.approx(11.1, rel=0.01) and abs(d_north[0]) < 1e-6  # 1e-4 deg of latitude
        assert d_east[0] == pytest.approx(11.1 * np.cos(np.deg2rad(LAT0)), rel=0.01) and abs(d_east[1]) < 1e-6

    @pytest.mark.parametrize("cam", [2, 3])
    def test_round_trip_through_the_inverse_chain(self, cam):
        T_gt = drive_poses(12)  # camera 2's motion
        packets = oxts_packets(T_gt, P_RECT[2])
        T = oxts.camera_poses_from_oxts(
            oxts.poses_from_oxts(packets), T_VELO_IMU, T_CAM0_VELO, R_RECT_00, P_RECT[cam]
        )
        if cam == 3:  # the right camera: 0.5328 m to the right of camera 2, same rotation
            b = P_RECT[2][0, 3] / FX - P_RECT[3][0, 3] / FX
            T_c2_c3 = _rigid(np.eye(3), [b, 0, 0])
            T_gt = np.linalg.inv(T_c2_c3)[None] @ T_gt @ T_c2_c3
        np.testing.assert_allclose(T, T_gt, atol=1e-6)
        np.testing.assert_array_equal(T[0], np.eye(4))

    def test_relative_to_the_first_frame_given(self):
        T_gt = drive_poses(10)
        packets = oxts_packets(T_gt, P_RECT[2])
        kept = [2, 3, 7, 9]
        T = oxts.camera_poses_from_oxts(
            oxts.poses_from_oxts(packets[kept]), T_VELO_IMU, T_CAM0_VELO, R_RECT_00, P_RECT[2]
        )
        # the Mercator scale of frame 2 instead of frame 0: 1e-9 relative over ~10 m
        np.testing.assert_allclose(T, np.linalg.inv(T_gt[2])[None] @ T_gt[kept], atol=1e-6)


# --------------------------------------------------------------------------------------------
# sfmwb prepare kitti-raw on a tree with OXTS
# --------------------------------------------------------------------------------------------

K_RAW_P = {2: np.array([[50.0, 0, 49.5, 0.0], [0, 50.0, 19.5, 0], [0, 0, 1, 0]])}
K_RAW_P[3] = K_RAW_P[2].copy()
K_RAW_P[3][0, 3] = -50.0 * 0.54  # make_kitti_raw's camera 3
T_CAM_VELO_TREE = np.array(
    [[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float
)  # make_kitti_raw's


def raw_with_oxts(root: Path, drives: dict[int, int]) -> tuple[Path, dict[int, np.ndarray]]:
    """make_kitti_raw's tree plus calib_imu_to_velo.txt and one OXTS file per frame, written from
    drive_poses (camera 2) -> (root, {drive number: T_first_cam2 (n, 4, 4)})."""
    make_kitti_raw(root, drives)
    kitti.write_calib_imu_to_velo(root / DATE / "calib_imu_to_velo.txt", T_VELO_IMU)
    truth = {}
    for num, n in drives.items():
        drive = root / DATE / f"{DATE}_drive_{num:04d}_sync"
        truth[num] = drive_poses(n)
        calib = dict(T_cam0_velo=T_CAM_VELO_TREE, R_rect=np.eye(3))
        oxts.oxts_folder(drive).mkdir(parents=True)
        for f, packet in enumerate(oxts_packets(truth[num], K_RAW_P[2], **calib)):
            oxts.write_oxts_file(oxts.oxts_path(drive, f), packet)
    return root, truth


def _prepare(raw: Path, out: Path, *extra) -> list:
    return ["prepare", "kitti-raw", raw, "--out", out, "--height", "32", "--width", "96", *extra]


def _relative(T_first: np.ndarray, frames: list[int]) -> np.ndarray:
    return np.linalg.inv(T_first[frames[0]])[None] @ T_first[frames]


def _source_frames(scene: Path) -> list[int]:
    return [int(s) for s in (scene / "source_frames.txt").read_text().split()]


class TestPrepareKittiRawPoses:
    def test_poses_follow_the_kept_frames_of_each_camera(self, tmp_path, capsys):
        raw, truth = raw_with_oxts(tmp_path / "raw", {1: 10})
        static = tmp_path / "static.txt"
        static.write_text(f"{DATE} {DATE}_drive_0001_sync 0000000004\n")  # runs 0-3 and 5-9
        out = tmp_path / "data"
        code, stdout, err = cli(capsys, *_prepare(raw, out, "--static-frames", static, "--min-parallax", "0"))
        assert code == 0, err
        assert "poses.txt from OXTS" in stdout
        b = 0.54  # camera 3 sits 0.54 m right of camera 2 (P_rect_03's baseline)
        T_c2_c3 = _rigid(np.eye(3), [b, 0, 0])
        for name, frames in (("02_0", [0, 1, 2, 3]), ("02_1", [5, 6, 7, 8, 9]), ("03_1", [5, 6, 7, 8, 9])):
            scene = out / f"{DATE}_drive_0001_sync_{name}"
            assert _source_frames(scene) == frames
            want = _relative(truth[1], frames)
            if name.startswith("03"):
                want = np.linalg.inv(T_c2_c3)[None] @ want @ T_c2_c3
            np.testing.assert_allclose(load_scene(scene).poses, want, atol=1e-6)

    def test_poses_follow_the_thinned_frames(self, tmp_path, capsys, monkeypatch):
        from workbench.data.prepare import common as P

        class EveryOther:  # thin_by_parallax's answer: keep frames 0, 2, 4, ... of the run
            def __init__(self, frames, *args, **kwargs):
                self.kept = tuple(range(0, len(frames), 2))

            def note(self, name):
                return f"{name}: thinned to every other frame"

        monkeypatch.setattr(P, "thin_by_parallax", EveryOther)
        raw, truth = raw_with_oxts(tmp_path / "raw", {1: 9})
        out = tmp_path / "data"
        code, _, err = cli(capsys, *_prepare(raw, out, "--cams", "2", "--min-parallax", "3"))
        assert code == 0, err
        scene = out / f"{DATE}_drive_0001_sync_02"
        assert _source_frames(scene) == [0, 2, 4, 6, 8]
        np.testing.assert_allclose(load_scene(scene).poses, _relative(truth[1], [0, 2, 4, 6, 8]), atol=1e-6)

    def test_eval_pose_five_point_runs_on_the_prepared_drive(self, tmp_path, capsys):
        raw, _ = raw_with_oxts(tmp_path / "raw", {1: 5})
        out = tmp_path / "data"
        assert cli(capsys, *_prepare(raw, out, "--cams", "2", "--min-parallax", "0"))[0] == 0
        report = tmp_path / "pose.json"
        code, _, err = cli(capsys, "eval", "pose", "--data", out, "--split", "all", "--five-point",
                           "--no-progress", "--json", report)  # fmt: skip
        assert code == 0, err
        import json

        r = json.loads(report.read_text())
        assert r["n_snippets"] == 3 and {s["scene"] for s in r["snippets"]} == {f"{DATE}_drive_0001_sync_02"}
        # the true baselines are the OXTS ones: 1.1 m + 5 cm a frame
        assert min(p["baseline_m"] for p in r["pairs"]) == pytest.approx(1.1, abs=0.05)

    def test_a_drive_without_oxts_has_no_poses(self, tmp_path, capsys):
        raw = make_kitti_raw(tmp_path / "raw", {1: 4})
        out = tmp_path / "data"
        code, stdout, _ = cli(capsys, *_prepare(raw, out, "--cams", "2", "--min-parallax", "0"))
        assert code == 0 and "no oxts/, so no poses.txt" in stdout
        assert load_scene(out / f"{DATE}_drive_0001_sync_02").poses is None


def _damage_missing_fields(path: Path) -> None:
    path.write_text(" ".join(path.read_text().split()[:25]) + "\n")


def _damage_nan(path: Path) -> None:
    values = path.read_text().split()
    values[2] = "nan"
    path.write_text(" ".join(values) + "\n")


def _damage_empty(path: Path) -> None:
    path.write_bytes(b"")


@pytest.mark.parametrize(
    "damage, needle",
    [(_damage_missing_fields, "25 of the 30 OXTS values; missing navstat"), (_damage_nan, "non-finite"),
     (_damage_empty, "empty (0 bytes)"), (Path.unlink, "missing: no OXTS for image frame 3")],
    ids=["missing-fields", "nan", "empty", "fewer-files-than-frames"],
)  # fmt: skip
def test_damaged_oxts_stops_prepare_naming_the_file(tmp_path, capsys, damage, needle):
    raw, _ = raw_with_oxts(tmp_path / "raw", {1: 6})
    bad = oxts.oxts_path(raw / DATE / f"{DATE}_drive_0001_sync", 3)
    damage(bad)
    out = tmp_path / "data"
    line = fails(capsys, *_prepare(raw, out, "--min-parallax", "0"), needles=[bad, needle])
    assert line.startswith("error: ")
    assert not out.exists()


def test_missing_imu_calibration_is_named(tmp_path, capsys):
    raw, _ = raw_with_oxts(tmp_path / "raw", {1: 4})
    calib = raw / DATE / "calib_imu_to_velo.txt"
    calib.unlink()
    out = tmp_path / "data"
    fails(capsys, *_prepare(raw, out, "--min-parallax", "0"), needles=[calib])
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# --keep-test-drives
# --------------------------------------------------------------------------------------------


class TestKeepTestDrives:
    """Drive 0002 is an Eigen test drive (test_scenes_eigen.txt), 0001 is not."""

    def _scenes(self, out: Path) -> list[str]:
        return sorted(p.name for p in out.iterdir() if (p / "cam.txt").is_file())

    def test_test_drives_are_excluded_by_default(self, tmp_path, capsys):
        raw = make_kitti_raw(tmp_path / "raw", {1: 4, 2: 4})
        out = tmp_path / "data"
        code, stdout, _ = cli(capsys, *_prepare(raw, out, "--cams", "2", "--min-parallax", "0"))
        assert code == 0 and "1 of 2 drives excluded" in stdout
        assert self._scenes(out) == [f"{DATE}_drive_0001_sync_02"]

    def test_kept_on_purpose_and_said_to_be_test_time_training(self, tmp_path, capsys):
        raw = make_kitti_raw(tmp_path / "raw", {1: 4, 2: 4})
        out = tmp_path / "data"
        argv = _prepare(raw, out, "--cams", "2", "--min-parallax", "0", "--keep-test-drives")
        code, stdout, _ = cli(capsys, *argv)
        assert code == 0
        assert self._scenes(out) == [f"{DATE}_drive_0001_sync_02", f"{DATE}_drive_0002_sync_02"]
        assert f"1 Eigen test drive(s) prepared as training data ({DATE}_drive_0002_sync)" in stdout
        assert "test-time training, not a held-out result" in stdout

    def test_not_with_test_scenes(self, tmp_path, capsys):
        raw = make_kitti_raw(tmp_path / "raw", {1: 4})
        scenes = tmp_path / "scenes.txt"
        scenes.write_text("")
        out = tmp_path / "data"
        argv = _prepare(raw, out, "--keep-test-drives", "--test-scenes", scenes)
        fails(capsys, *argv, needles=["--keep-test-drives", "--test-scenes"])
        assert not out.exists()

    def test_help_says_what_it_means(self, capsys):
        code, stdout, _ = cli(capsys, "prepare", "kitti-raw", "--help")
        assert code == 0
        text = " ".join(stdout.split())
        assert "--keep-test-drives" in text and "test-time training, not a held-out result" in text
