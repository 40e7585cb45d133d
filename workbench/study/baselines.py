"""The rows a learned score is read against, on the val split: a constant depth, the untrained
`ours` networks (torch seed 0), and the study's rows of other methods' predictions.

``constant_*`` and ``untrained_*`` are scored as the table's runs are (the study's depth
evaluation where it has one, e.g. the Eigen protocol on KITTI scans, and each of its depth
columns); ``curve_constant_abs_rel`` as the held-out curve is (the trainer's score at the
study's size). A predictions row is scored by every depth command: its array has a row per line
of evaluate.depth's ``--split FILE``, and a column's split takes the rows of its own lines.
Cached in WORK/baselines.json (``version`` :data:`BASELINES_VERSION`, with what the rows were
made of: scored again when the data, the size, an evaluation command or a predictions row
changes); every run record carries a copy.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.evaluate import DEPTH_KEYS, sfmwb
from workbench.study.spec import Study, expand, unexpand

__all__ = ["BASELINES_VERSION", "split_lines", "with_predictions", "check_prediction_rows", "baselines"]

# 2: constant and untrained scored by the study's own depth evaluation; 3: depth columns, predictions rows
BASELINES_VERSION = 3


def split_lines(argv: tuple[str, ...], data: Path, places: dict) -> list[str]:
    """The lines of an eval command's ``--split FILE`` (the order its predictions rows follow)."""
    if "--split" not in argv:
        raise WorkbenchError(f"{shlex.join(argv)}: a predictions row needs a --split FILE to align with")
    path = Path(expand(argv[argv.index("--split") + 1], data, **places))
    try:
        return [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    except OSError as e:
        raise WorkbenchError(f"{path}: the split list cannot be read ({e.strerror})") from None


def with_predictions(argv: tuple[str, ...], predictions: Path) -> list[str]:
    """`sfmwb eval depth` argv with its ``--checkpoint X`` (and ``--device X``) replaced by
    ``--predictions FILE``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in ("--checkpoint", "--device"):
            skip = True
            if a == "--checkpoint":
                out += ["--predictions", str(predictions)]
            continue
        out.append(a)
    return out


def _needs_data(argv: tuple[str, ...] | list[str]) -> bool:
    return any("{data}" in a for a in argv)


def check_prediction_rows(study: Study, data: Path, places: dict, data_made: bool = True) -> dict[str, Path]:
    """The study's predictions rows checked against the splits they align with, before any is
    scored -> {label: the array's path}. WorkbenchError naming the file: an array that is
    missing, not an (N, H, W) .npy, or of another length than evaluate.depth's --split; a depth
    column whose split has a line that split lacks. Before `data_made`, the rows and splits
    that live in {data} are left for the call after it is made."""
    import numpy as np

    if not study.predictions:
        return {}
    main = study.evaluate["depth"]
    # before the data exist a split inside them cannot be read: the files are checked now,
    # their lengths against the split at the call that has made the data
    main_lines = split_lines(main, data, places) if data_made or not _needs_data(main) else None
    index = {line: i for i, line in enumerate(main_lines or ())}
    for column, command in study.depth_columns.items():
        if main_lines is None or (not data_made and _needs_data(command)):
            continue
        missing = [line for line in split_lines(command, data, places) if line not in index]
        if missing:
            raise WorkbenchError(
                f"{study.spec_path}: depth_columns.{column}'s split has {missing[0]!r}, "
                "not a line of evaluate.depth's split (a predictions row cannot be scored there)"
            )
    rows = {}
    for label, file in study.predictions.items():
        if not data_made and "{data}" in file:
            continue
        path = Path(expand(file, data, **places))
        if not path.is_file():
            raise WorkbenchError(f"{path}: missing (predictions row {label!r} of {study.spec_path})")
        try:
            shape = np.load(path, mmap_mode="r").shape
        except (OSError, ValueError) as e:
            raise WorkbenchError(f"{path}: not a .npy array ({e})") from None
        if len(shape) != 3:
            raise WorkbenchError(f"{path}: shape {shape}; a predictions array is (N, H, W)")
        if main_lines is not None and shape[0] != len(main_lines):
            raise WorkbenchError(
                f"{path}: {shape[0]} predictions for the {len(main_lines)} lines of evaluate.depth's --split"
            )
        rows[label] = path
    return rows


def baselines(data: Path, study: Study, work: Path, places: dict) -> dict:
    """The baseline rows of the study on `data` (cached in WORK/baselines.json) -> the dict every
    run record carries as ``baselines``."""
    from workbench.atomic import atomic_write_json

    cache = work / "baselines.json"
    made_of = _made_of(data, study)
    if cache.is_file():
        try:
            cached = json.loads(cache.read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            cached = None  # a cache: scored again (it is written whole, so only a hand edit gets here)
        if isinstance(cached, dict) and cached.get("version") == BASELINES_VERSION:
            if cached.get("made_of") == made_of:
                return {k: v for k, v in cached.items() if k != "made_of"}
    rows = check_prediction_rows(study, data, places)  # before anything is scored
    nets = _untrained(study)
    out = _trainer_scored(data, study, nets)
    if study.evaluate is not None:
        out.update(_study_scored(data, study, work, places, rows, nets))
    atomic_write_json(cache, {**out, "made_of": made_of})
    return out


def _made_of(data: Path, study: Study) -> dict:
    """What the baseline rows depend on: they are scored again when any of it changes (another
    --data, image size, evaluation command or predictions row). As JSON reads it back."""
    made_of = {
        "data": str(data),
        "size": [study.schedule.height, study.schedule.width],
        "evaluate": study.evaluate,
        "depth_columns": study.depth_columns,
        "predictions": study.predictions,
    }
    return json.loads(json.dumps(made_of))


def _untrained(study: Study):
    """(TrainConfig, ArchConfig, depth net, pose net) of `ours` at the study's size, torch seed 0."""
    import torch

    from models.arch import build_networks
    from workbench.training.config import TrainConfig

    torch.manual_seed(0)
    train_cfg = TrainConfig(variant="ours", height=study.schedule.height, width=study.schedule.width)
    arch = train_cfg.arch()
    depth_net, pose_net = build_networks(arch)
    return train_cfg, arch, depth_net, pose_net


def _trainer_scored(data: Path, study: Study, nets: tuple) -> dict:
    """Constant depth and the untrained network, scored as the trainer scores the curve."""
    import numpy as np
    import torch

    from workbench.data.folders import list_scenes
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.training.heldout import heldout_depth_score, scenes_with_depth

    scenes = scenes_with_depth(list_scenes(data, "val"))
    cfg = DepthEvalConfig(crop="none", max_depth=80.0)
    res = [evaluate_image(sc.read_depth(i), np.ones((8, 8)), cfg) for sc in scenes for i in sc.depth_frames]
    constant = mean_metrics([r for r in res if r is not None])
    depth_net = nets[2]
    untrained = heldout_depth_score(
        depth_net, scenes, study.schedule.height, study.schedule.width, torch.device("cpu")
    )
    return {
        "version": BASELINES_VERSION,
        "constant_abs_rel": constant["abs_rel"],
        "constant_a1": constant["a1"],
        "untrained_abs_rel": untrained["abs_rel"],
        "untrained_a1": untrained["a1"],
        "curve_constant_abs_rel": constant["abs_rel"],
        "depth_frames": len(res),
        "scored_by": "the trainer's held-out score (= the default evaluation)",
    }


def _study_scored(
    data: Path, study: Study, work: Path, places: dict, rows: dict[str, Path], nets: tuple
) -> dict:
    """The rows scored by the study's own depth commands: the runs are, so the rows are too; the
    constant as a predictions file of ones (median scaling makes any constant the same)."""
    import numpy as np

    from workbench.training.checkpoint import make_checkpoint, save_checkpoint

    folder = work / "baselines"
    folder.mkdir(parents=True, exist_ok=True)
    train_cfg, arch, depth_net, pose_net = nets
    ckpt = make_checkpoint(
        step=0,
        variant="ours",
        config=train_cfg.to_dict(),
        arch=arch.to_dict(),
        depth_net=depth_net.state_dict(),
        pose_net=pose_net.state_dict(),
    )
    untrained_pt = save_checkpoint(folder / "untrained.pt", ckpt)
    main = study.evaluate["depth"]

    def score(argv, json_name: str, **more) -> dict:
        out = folder / json_name
        sfmwb([expand(a, data, json=out, **more, **places) for a in argv], log)
        return json.loads(out.read_text())

    with open(folder / "eval.log", "w") as log:
        rep = score(main, "untrained.json", checkpoint=untrained_pt)
        ones = folder / "constant.npy"
        n_rows = int(rep["n_images"]) + int(rep.get("n_skipped") or 0)
        np.save(ones, np.ones((n_rows, 8, 8), np.float32))
        const = score(with_predictions(main, ones), "constant.json", checkpoint=untrained_pt)
        columns: dict[str, dict] = {}
        for column, command in study.depth_columns.items():
            untrained = score(command, f"untrained-{column}.json", checkpoint=untrained_pt)
            col = {"untrained": untrained["abs_rel"]}
            n_col = len(split_lines(command, data, places))
            np.save(folder / f"constant-{column}.npy", np.ones((n_col, 8, 8), np.float32))
            col["constant"] = score(
                with_predictions(command, folder / f"constant-{column}.npy"), f"constant-{column}.json"
            )["abs_rel"]
            columns[column] = col
        predictions = {}
        main_lines = split_lines(main, data, places) if rows else []
        for k, (label, preds) in enumerate(rows.items()):
            row: dict = {"file": unexpand(str(preds), data, places)}
            got = score(with_predictions(main, preds), f"row{k}.json")
            row["depth"] = {m: got.get(m) for m in DEPTH_KEYS}
            array = np.load(preds)
            index = {line: i for i, line in enumerate(main_lines)}
            row["depth_columns"] = {}
            for column, command in study.depth_columns.items():
                lines = split_lines(command, data, places)
                sub = folder / f"row{k}-{column}.npy"
                np.save(sub, array[[index[line] for line in lines]])
                got = score(with_predictions(command, sub), f"row{k}-{column}.json")
                row["depth_columns"][column] = {m: got.get(m) for m in DEPTH_KEYS}
            predictions[label] = row
    out = {
        "constant_abs_rel": const["abs_rel"],
        "constant_a1": const["a1"],
        "untrained_abs_rel": rep["abs_rel"],
        "untrained_a1": rep["a1"],
        "depth_frames": int(rep["n_images"]),
        "scored_by": "the study's evaluate.depth command",
    }
    if columns:
        out["depth_columns"] = columns
    if predictions:
        out["predictions"] = predictions
    return out
