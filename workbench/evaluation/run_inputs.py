"""What the evaluation runs share: the check of their outputs before any work, the checkpoint,
the depth run's inputs (read once, for the depth metrics and the moving objects alike), the
progress line, and the lifetime of the recording.

``recording(cfg, run_name)`` is the one place an evaluation's Rerun recording is opened and
closed: complete when the run returns, removed when it raises (the file already at
``--record`` stays as it was).
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from workbench.evaluation.config import EvalConfig, EvalDepthConfig
from workbench.evaluation.items import DepthItem
from workbench.evaluation.predictions import Predictions

__all__ = ["DepthInputs", "check_outputs", "depth_inputs", "load_checkpoint", "progress_printer", "recording"]


def check_outputs(cfg: EvalConfig) -> None:
    """Before the evaluation: ``json`` a file, not a folder; and neither it nor ``record`` one of
    the files read beside ``predictions`` that the config does not name (frames.txt, the
    predictions of sfmwb predict's OUT). Those the argv names are checked for every command by
    sfmwb itself (workbench.output_paths.check_command_outputs)."""
    from workbench.output_paths import refuse_outputs_among_inputs

    if cfg.json:
        from workbench.atomic import check_file_target

        check_file_target(cfg.json)  # a folder given as --json fails now, not after the evaluation
    if isinstance(cfg, EvalDepthConfig) and cfg.predictions:
        beside = Path(cfg.predictions).parent
        implicit = {} if cfg.frames else {"frames.txt beside --predictions": beside / "frames.txt"}
        implicit["the folder of --predictions"] = beside
        refuse_outputs_among_inputs({"--json": cfg.json, "--record": cfg.record}, implicit)


def load_checkpoint(cfg: EvalConfig) -> Any:
    """The LoadedModel of ``checkpoint`` on ``device`` (workbench.inference), or None."""
    if not cfg.checkpoint:
        return None
    from workbench.inference import load_model

    return load_model(cfg.checkpoint, device=cfg.device)


def progress_printer(cfg: EvalConfig) -> Callable[[int, int], None] | None:
    """`k/n` on stderr every 25 items and at the end, or None with ``progress`` off."""
    if not cfg.progress:
        return None

    def show(k: int, n: int) -> None:
        if k == n or k % 25 == 0:
            print(f"\r  {k}/{n}", end="\n" if k == n else "", file=sys.stderr, flush=True)

    return show


@dataclasses.dataclass(frozen=True)
class DepthInputs:
    """What a depth run reads, once: the images, their predictions (the checkpoint's, or a
    predictions array's), the checkpoint, the split's name for the report, and for the moving
    objects of a prediction folder its snippet poses (sfmwb predict's OUT/poses) and their
    length."""

    items: list[DepthItem]
    preds: Predictions
    model: Any
    split_name: str
    pose_dir: Path | None = None
    length: int = 3


def depth_inputs(cfg: EvalDepthConfig) -> DepthInputs:
    """The items of ``kitti_raw`` (its split list, default the shipped test_files_eigen.txt) or
    of ``data`` (its split), their predictions, the first ``limit`` of them."""
    from workbench.data.kitti import splits_dir
    from workbench.evaluation.items import folder_items, kitti_raw_items
    from workbench.evaluation.predictions import array_predictions, model_predictions

    if cfg.kitti_raw:
        split_file = Path(cfg.split) if cfg.split else splits_dir() / "test_files_eigen.txt"
        items = kitti_raw_items(
            Path(cfg.kitti_raw), split_file, cfg.gt_pixel_offset, cfg.gt_depth.replace("-", "_")
        )
        split_name = str(split_file)
    else:
        items = folder_items(Path(cfg.data), cfg.split)
        split_name = f"{cfg.data} ({cfg.split or 'default split'})"
    model = load_checkpoint(cfg)
    if model is not None:
        preds = model_predictions(model, items)
    else:
        preds = array_predictions(
            Path(cfg.predictions),
            items,
            split_name,
            kitti_raw=bool(cfg.kitti_raw),
            frames_file=Path(cfg.frames) if cfg.frames else None,
        )
    if cfg.limit is not None:
        items = items[: cfg.limit]
    pose_dir, length = None, 3
    if cfg.moving and cfg.predictions and (Path(cfg.predictions).parent / "poses").is_dir():
        from workbench.evaluation.predictions import snippet_length

        pose_dir = Path(cfg.predictions).parent / "poses"  # sfmwb predict's OUT/poses
        length = snippet_length(pose_dir)
    return DepthInputs(items, preds, model, split_name, pose_dir, length)


@contextlib.contextmanager
def recording(cfg: EvalConfig, run_name: str) -> Iterator[Any]:
    """The EvaluationRecorder of ``record`` (None without one) for the block: closed complete
    when the block ends, incomplete (the recording removed) when it raises."""
    if not cfg.record:
        yield None
        return
    from workbench.recording.evaluation import EvaluationRecorder  # imports rerun: only with a recording

    recorder = EvaluationRecorder.open(cfg.record, run_name=run_name)
    try:
        yield recorder
    except BaseException:
        recorder.close(complete=False)  # the recording already at --record stays as it was
        raise
    recorder.close()
