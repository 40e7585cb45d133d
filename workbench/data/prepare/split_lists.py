"""train.txt / val.txt of a prepared dataset. Lists prepare wrote itself (the record
:data:`SPLITS_RECORD` holds exactly them) are recomputed over every scene folder there; lists of
the user's are never rewritten, only added to (:func:`write_splits`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from workbench.data.folders import read_split, write_split
from workbench.data.prepare.common import PrepareConfig, PrepareReport
from workbench.errors import WorkbenchError

__all__ = ["existing_scenes", "users_splits", "write_splits"]


def write_splits(
    out: Path,
    scenes: Sequence[str],
    cfg: PrepareConfig,
    val: Sequence[str] | None = None,
    report: PrepareReport | None = None,
    every_scene_in_val: bool = False,
) -> None:
    """train.txt / val.txt of the dataset `out` holding `scenes` (every scene folder there).

    Lists prepare wrote itself (the record :data:`SPLITS_RECORD` holds exactly them) are
    recomputed: `val` the scenes of val.txt (None: every k-th scene, cfg.val_fraction of them;
    `every_scene_in_val`: all of them, as for one own video), train.txt the others. Lists of the
    user's (made or edited by hand, or older than the record) are never rewritten: the scenes
    this call wrote that they do not name yet are appended (to val.txt those of `val`, to
    train.txt the others), every line already there kept as it is (:func:`_add_to_users_splits`).
    """
    scenes = sorted(set(scenes))
    if not scenes:
        # the report's last note says why the last candidate scene was not written
        why = f"; {report.notes[-1]}" if report is not None and report.notes else ""
        raise WorkbenchError(f"{out}: nothing was prepared (no usable scenes){why}")
    users = users_splits(out)
    if users is not None:
        _add_to_users_splits(out, users, scenes, val, report)
        return
    if every_scene_in_val:
        val = scenes
    elif val is None:
        n_val = int(round(cfg.val_fraction * len(scenes)))
        if len(scenes) >= 2:
            n_val = max(1, n_val)
        # Deterministic and spread over the list: every k-th scene.
        step = len(scenes) / n_val if n_val else 0
        val = [scenes[int(i * step)] for i in range(n_val)]
    train = [s for s in scenes if s not in set(val)] or list(scenes)
    _write_split_lists(out, train, list(val) or train[:1])


def _add_to_users_splits(
    out: Path,
    users: dict[str, list[str]],
    scenes: Sequence[str],
    val: Sequence[str] | None,
    report: PrepareReport | None,
) -> None:
    """Append the scenes this call wrote (report.scenes; all of `scenes` without a report) that
    the user's lists `users` ({split: names}, the files there) do not name: to val.txt those in
    `val`, to train.txt the others. A scene the user left out of both stays out unless this call
    wrote it anew; an entry naming no scene folder is kept (the user's to fix) and named in the
    note. Nothing is written when nothing is new, and the record is not touched: the lists stay
    the user's."""
    listed = {name for names in users.values() for name in names}
    written_now = set(report.scenes) if report is not None else set(scenes)
    new = [s for s in scenes if s not in listed and s in written_now]
    to_val = [s for s in new if val is not None and s in set(val)]
    to_train = [s for s in new if s not in set(to_val)]
    for split, names in (("train", to_train), ("val", to_val)):
        if names:
            write_split(out, split, names, append=True)
    if report is None:
        return
    not_there = sorted(listed - set(scenes))
    n_val = len(users.get("val", [])) + len(to_val)
    report.notes.append(
        f"{out}: kept your train.txt / val.txt ({n_val} val scenes)"
        + (f"; new scenes added to train.txt: {', '.join(to_train)}" if to_train else "")
        + (f"; new scenes added to val.txt: {', '.join(to_val)}" if to_val else "")
        + (
            f"; they name scene folders that are not there (kept): {', '.join(not_there)}"
            if not_there
            else ""
        )
        + ("; val.txt names no scene (sfmwb train needs one)" if not n_val else "")
    )


SPLITS_RECORD = ".sfmwb-splits.json"


def _write_split_lists(out: Path, train: Sequence[str], val: Sequence[str]) -> None:
    """train.txt and val.txt as prepare's own, and the record of them (:data:`SPLITS_RECORD`), so
    that a later call can tell its own lists (recomputed) from the user's (only added to). The
    record is written last: a kill between leaves lists that no longer match it, taken as the
    user's (kept), never the other way round."""
    from workbench.atomic import atomic_write_json

    write_split(out, "train", list(train))
    write_split(out, "val", list(val))
    atomic_write_json(out / SPLITS_RECORD, {"train": list(train), "val": list(val)})


def users_splits(out: Path) -> dict[str, list[str]] | None:
    """{split: names} of the train.txt / val.txt in `out` when they are the user's, None when
    there are none or they are exactly what prepare last wrote (both files there, equal to the
    record). The user's: made or edited by hand, one of the two missing, an empty one, or lists
    of a dataset prepared before the record existed (they cannot be told from the user's, so
    they are kept: nothing the user chose is lost). An entry read_split refuses (``..``, a path)
    is a WorkbenchError naming the list and the line."""
    import json

    present = {
        split: read_split(out, split) for split in ("train", "val") if (out / f"{split}.txt").is_file()
    }
    if not present:
        return None
    try:
        written = json.loads((out / SPLITS_RECORD).read_text())
    except (OSError, ValueError):
        written = None
    if set(present) == {"train", "val"} and written == present:
        return None
    return present


def existing_scenes(out: Path) -> list[str]:
    from workbench.data.folders import scene_folder_names

    return scene_folder_names(out)  # never a dot-named temporary of a killed writer
