"""A KITTI raw download: its drive folders, the frames of a camera, and the Eigen split lists
(the shipped copies in workbench/data/splits: test_files_eigen.txt, test_scenes_eigen.txt,
static_frames.txt)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from workbench.data.checked import read_text_file
from workbench.errors import WorkbenchError

__all__ = [
    "RawDrive",
    "list_raw_drives",
    "raw_frame_ids",
    "resolve_raw_image",
    "EigenEntry",
    "splits_dir",
    "parse_eigen_file_line",
    "read_eigen_files",
    "read_test_scenes",
    "read_static_frames",
]

_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")


@dataclasses.dataclass(frozen=True)
class RawDrive:
    """One drive folder of a KITTI raw download."""

    date: str
    name: str  # "<date>_drive_<nnnn>_sync"
    path: Path

    @property
    def short_name(self) -> str:
        """ "<date>_drive_<nnnn>", as test_scenes_eigen.txt spells it."""
        return self.name[: -len("_sync")]


def list_raw_drives(raw_root: str | Path) -> list[RawDrive]:
    """All ``<date>/<date>_drive_<nnnn>_sync`` folders under a KITTI raw root, sorted."""
    raw_root = Path(raw_root)
    if not raw_root.is_dir():
        raise WorkbenchError(f"{raw_root}: KITTI raw folder missing")
    drives = []
    for date_dir in sorted(p for p in raw_root.iterdir() if p.is_dir()):
        for d in sorted(p for p in date_dir.iterdir() if p.is_dir()):
            m = _DRIVE_RE.match(d.name)
            if m and m.group(1) == date_dir.name:
                drives.append(RawDrive(date=date_dir.name, name=d.name, path=d))
    if not drives:
        raise WorkbenchError(f"{raw_root}: no <date>/<date>_drive_<nnnn>_sync folders (not a KITTI raw tree)")
    return drives


def raw_frame_ids(drive_path: str | Path, cam: int = 2) -> list[int]:
    """Frame numbers present in ``image_0{cam}/data`` (png or jpg), sorted."""
    d = Path(drive_path) / f"image_{cam:02d}" / "data"
    if not d.is_dir():
        raise WorkbenchError(f"{d}: missing")
    ids = set()
    for p in d.iterdir():
        if p.suffix.lower() in (".png", ".jpg", ".jpeg") and p.stem.isdigit():
            ids.add(int(p.stem))
    return sorted(ids)


def resolve_raw_image(drive_path: str | Path, cam: int, frame: int) -> Path:
    """The image file of a raw frame (.png as KITTI ships it, or .jpg as some converters leave it)."""
    base = Path(drive_path) / f"image_{cam:02d}" / "data" / f"{frame:010d}"
    for ext in (".png", ".jpg"):
        if base.with_suffix(ext).is_file():
            return base.with_suffix(ext)
    raise WorkbenchError(f"{base}.png: image missing")


@dataclasses.dataclass(frozen=True)
class EigenEntry:
    """One line of test_files_eigen.txt: ``<date>/<drive>/image_0k/data/<frame>.png``."""

    date: str
    drive: str
    cam: int
    frame: int

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.drive, self.cam, self.frame)


def splits_dir() -> Path:
    """The shipped Eigen split lists (workbench/data/splits: test_files_eigen.txt,
    test_scenes_eigen.txt, static_frames.txt)."""
    return Path(__file__).resolve().parents[1] / "splits"


def parse_eigen_file_line(line: str, where: str = "") -> EigenEntry:
    parts = line.strip().split("/")
    try:
        date, drive, cam_dir, _, fname = parts
        cam = int(cam_dir.split("_")[1])
        frame = int(Path(fname).stem)
    except (ValueError, IndexError):
        raise WorkbenchError(
            f"{where}: {line.strip()!r} is not <date>/<drive>/image_0k/data/<frame>.png"
        ) from None
    return EigenEntry(date=date, drive=drive, cam=cam, frame=frame)


def read_eigen_files(path: str | Path) -> list[EigenEntry]:
    """test_files_eigen.txt (or any list in its format) -> entries in file order."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: split file missing")
    out = []
    for lineno, line in enumerate(read_text_file(path, "list file").splitlines(), 1):
        if line.strip():
            out.append(parse_eigen_file_line(line, f"{path}:{lineno}"))
    if not out:
        raise WorkbenchError(f"{path}: lists no images")
    return out


def read_test_scenes(path: str | Path) -> set[str]:
    """test_scenes_eigen.txt -> {"<date>_drive_<nnnn>"}."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    return {
        ln.strip().removesuffix("_sync")
        for ln in read_text_file(path, "list file").splitlines()
        if ln.strip()
    }


def read_static_frames(path: str | Path) -> set[tuple[str, int]]:
    """static_frames.txt (``date drive frame`` per line) -> {(drive folder name, frame)}."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"{path}: missing")
    out = set()
    for lineno, line in enumerate(read_text_file(path, "list file").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3 or not parts[2].isdigit():
            raise WorkbenchError(f"{path}:{lineno}: expected 'date drive frame'")
        out.add((parts[1], int(parts[2])))
    return out
