"""WORK/data, made once from a study's data stages (each an `sfmwb` command line).

WORK/data/.study-data.json holds the recipe (stages and split lists) the folder was made from: a
later call with the same recipe uses it as it is, one with another recipe is refused. The data is
made in WORK/data.partial and renamed when whole, so a failed or killed call leaves no WORK/data
that looks made.
"""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.records import CHECKOUT
from workbench.study.runner import say
from workbench.study.spec import SPEC_FILE, Study, expand

__all__ = ["DATA_MARK", "data_recipe", "make_data"]

DATA_MARK = ".study-data.json"


def data_recipe(study: Study) -> dict:
    """The stages and split lists as JSON holds them (lists), so that a stored recipe compares
    equal."""
    return json.loads(
        json.dumps({"stages": study.stages, "train": study.train_scenes, "val": study.val_scenes})
    )


def make_data(study: Study, work: Path, places: dict) -> Path:
    """WORK/data, made from the study's stages unless it was already -> its path."""
    work = Path(work).absolute()  # the stages run in the checkout: a relative WORK would land there
    data = work / "data"
    recipe = data_recipe(study)
    mark = data / DATA_MARK
    if mark.is_file():
        try:
            made = json.loads(mark.read_text())
        except (OSError, ValueError) as e:
            raise WorkbenchError(f"{mark}: unreadable ({e}); remove {data} to make it again") from None
        if made != recipe:
            raise WorkbenchError(
                f"{mark}: {data} was made from other stages than {study.folder / SPEC_FILE}'s; use another "
                "--work or remove it"
            )
        return data
    if data.exists():
        raise WorkbenchError(f"{data}: exists but was not made by sfmwb study; use another --work")
    partial = work / "data.partial"
    if partial.exists():
        shutil.rmtree(partial)  # a killed call's half-made data
    partial.mkdir(parents=True)
    try:
        _make(study, partial, places, recipe)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)  # nothing half-made stays
        raise
    partial.rename(data)
    return data


def _make(study: Study, partial: Path, places: dict, recipe: dict) -> None:
    """Run the stages into `partial`, write the split lists, check they read, mark it."""
    from workbench.atomic import atomic_write_json
    from workbench.data.folders import list_scenes, write_split

    for stage in study.stages:
        argv = [expand(a, partial, **places) for a in stage]
        say(f"[study] $ sfmwb {shlex.join(argv)}")
        proc = subprocess.run([sys.executable, "-m", "workbench", *argv], cwd=CHECKOUT)
        if proc.returncode:
            raise WorkbenchError(
                f"{study.folder / SPEC_FILE}: data stage `sfmwb {argv[0]}` failed (exit {proc.returncode})"
            )
    for split, names in (("train", study.train_scenes), ("val", study.val_scenes)):
        if names is not None:
            missing = [n for n in names if not (partial / n / "cam.txt").is_file()]
            if missing:
                raise WorkbenchError(
                    f"{study.folder / SPEC_FILE}: data.{split} names scenes the stages did not make: "
                    f"{', '.join(missing)}"
                )
            write_split(partial, split, list(names))
    list_scenes(partial, "train"), list_scenes(partial, "val")  # readable, or the error names the file
    atomic_write_json(partial / DATA_MARK, recipe)
