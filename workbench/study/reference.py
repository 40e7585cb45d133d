"""SfmLearner-Pytorch's own train.py as a study job (the runs named reference-sSEED).

It runs from its own checkout (never copied here) on the study's data exported to its layout
(workbench.study.reference_export, once, in WORK/reference-data), with the schedule's epoch size
= val_every (train.txt repeated where the data holds fewer batches: fill_reference_epochs), so
that its per-epoch checkpoint gives a point of the curve: each epoch's checkpoint
pair is copied as it appears, and after the training ends imported
(workbench.training.imported) and scored by the held-out scorer of our runs
(workbench.training.heldout); the last one is evaluated as our runs are. A reference run cannot
resume: stopped, it starts again at the next call.
"""

from __future__ import annotations

import math
import shlex
import shutil
import subprocess
import threading
import time
from pathlib import Path

from workbench.atomic import atomic_write_text
from workbench.errors import WorkbenchError
from workbench.study.evaluate import evaluate, one_thread_env
from workbench.study.records import make_record
from workbench.study.runner import JobContext
from workbench.study.spec import Study, split_name

__all__ = ["EXPORT_FOLDER", "reference_command", "score_reference_epoch", "train_reference"]

EXPORT_FOLDER = "reference-data"
_EXPORT_LOCK = threading.Lock()  # two reference runs starting together export once


def reference_command(study: Study, checkout: Path, python: str, export: Path, seed: int) -> list[str]:
    """The train.py command line of a reference run of `seed` on the exported data `export`."""
    s = study.schedule
    return [
        python, str(checkout / "train.py"), str(export), *study.reference_args,
        "-b", str(s.batch_size), "--epoch-size", str(s.val_every), "--epochs", str(s.steps // s.val_every),
        "--seed", str(seed),
    ]  # fmt: skip


def score_reference_epoch(disp: Path, pose: Path, data: Path, study: Study) -> dict:
    """The held-out score of one reference epoch's files, as the trainer scores our runs."""
    import torch

    from models.arch import build_networks
    from workbench.data.folders import list_scenes
    from workbench.training.heldout import heldout_depth_score, scenes_with_depth
    from workbench.training.imported import import_sfmlearner

    ckpt = import_sfmlearner(disp, pose)
    depth_net, _ = build_networks(ckpt["arch"])
    depth_net.load_state_dict(ckpt["depth_net"])
    scenes = scenes_with_depth(list_scenes(data, "val"))
    return heldout_depth_score(
        depth_net, scenes, study.schedule.height, study.schedule.width, torch.device("cpu")
    )


def exported_data(data: Path, work: Path, study: Study) -> tuple[Path, int]:
    """WORK/reference-data: `data` in SfmLearner-Pytorch's layout, exported on first use, its
    train.txt filled so that an epoch holds val_every batches -> (folder, repeat count)."""
    from workbench.study.reference_export import export

    out = work / EXPORT_FOLDER
    with _EXPORT_LOCK:
        if not out.is_dir():
            export(data, out)
        return out, fill_reference_epochs(study, out)


def reference_sequence_length(study: Study) -> int:
    """The snippet length the reference's arguments ask for (train.py's default: 3)."""
    args = list(study.reference_args)
    return int(args[args.index("--sequence-length") + 1]) if "--sequence-length" in args else 3


def fill_reference_epochs(study: Study, export: Path) -> int:
    """Repeat the export's train.txt lines so that one of train.py's epochs holds val_every
    batches -> the repeat count (1: unchanged).

    train.py ends an epoch at min(len(train_loader), --epoch-size) batches: on a small dataset
    (drive 0009: 49 three-frame samples, 13 batches of 4) an epoch would be 13 steps, not
    val_every, and the whole run about 8 times shorter than ours. Its SequenceFolder makes one
    sample per listed scene line and frame, so a scene listed k times gives k copies of each
    sample in one shuffled pass: as many steps as our trainer makes, each sample seen as often."""
    s = study.schedule
    path = export / "train.txt"
    listed = [x for x in path.read_text().splitlines() if x.strip()]
    lines = list(dict.fromkeys(listed))  # a second call on an export it already filled
    length = reference_sequence_length(study)
    samples = sum(max(0, len(list((export / n).glob("*.jpg"))) - (length - 1)) for n in lines)
    if samples == 0:
        raise WorkbenchError(f"{path}: no training sample of {length} frames for SfmLearner-Pytorch")
    repeats = max(1, math.ceil(s.val_every * s.batch_size / samples))
    if listed != lines * repeats:
        atomic_write_text(path, "".join(f"{n}\n" for n in lines * repeats))
    return repeats


class _EpochCopier:
    """poll() for JobContext.wait: copies each epoch's checkpoint pair of train.py, as it
    appears in RUN/checkpoints/, to RUN/epochs/ (train.py overwrites one pair every epoch)."""

    def __init__(self, run_dir: Path, epochs_dir: Path) -> None:
        self.run_dir = run_dir
        self.epochs_dir = epochs_dir
        self.copied: dict[int, tuple[Path, Path]] = {}
        self._seen: dict[Path, tuple] = {}

    def __call__(self, ended: bool = False) -> None:
        import torch

        for disp in self.run_dir.glob("checkpoints/**/dispnet_checkpoint.pth.tar"):
            pose = disp.with_name("exp_pose_checkpoint.pth.tar")
            # the files are ~140 MB: read them only once they changed and then stood still for
            # 2 s (train.py writes the pair at the end of an epoch), not on every poll
            try:
                stamp = tuple((p.stat().st_mtime_ns, p.stat().st_size) for p in (disp, pose))
            except OSError:
                continue
            settling = not ended and time.time() - max(t for t, _ in stamp) / 1e9 < 2.0
            if self._seen.get(disp) == stamp or settling:
                continue
            self._seen[disp] = stamp
            try:
                d = torch.load(disp, map_location="cpu", weights_only=True)
                p = torch.load(pose, map_location="cpu", weights_only=True)
            except Exception:  # noqa: BLE001 (being written: the next poll reads it again)
                self._seen.pop(disp, None)
                continue
            if d.get("epoch") != p.get("epoch") or d.get("epoch") in self.copied:
                continue
            epoch = int(d["epoch"])
            dst = (
                self.epochs_dir / f"dispnet-{epoch}.pth.tar",
                self.epochs_dir / f"exp_pose-{epoch}.pth.tar",
            )
            torch.save(d, dst[0])
            torch.save(p, dst[1])
            self.copied[epoch] = dst


def train_reference(
    ctx: JobContext,
    study: Study,
    name: str,
    data: Path,
    work: Path,
    checkout: Path,
    python: str,
    places: dict,
) -> dict:
    """SfmLearner-Pytorch's train.py from its checkout in WORK/runs/NAME (its checkpoints/ there),
    each epoch's checkpoint copied as it appears, then scored and the last one evaluated -> the
    run's record. Stopped by `ctx` (Stopped), it leaves nothing a later call continues."""
    from workbench.children import die_with_parent
    from workbench.training.checkpoint import save_checkpoint
    from workbench.training.imported import import_sfmlearner

    _, seed = split_name(name)
    export, repeats = exported_data(data, work, study)
    run_dir = work / "runs" / name
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a reference run cannot resume: start it again
    epochs_dir = run_dir / "epochs"
    epochs_dir.mkdir(parents=True)
    argv = reference_command(study, checkout, python, export, seed)
    copier = _EpochCopier(run_dir, epochs_dir)
    t0 = time.monotonic()
    with open(run_dir / "train.log", "w") as log:
        log.write(f"$ (cd {run_dir}) {shlex.join(argv)}\n")
        log.flush()
        # its progress bars (blessings) need a terminal size; off a terminal it reads LINES/COLUMNS
        env = {**one_thread_env(), "LINES": "40", "COLUMNS": "120", "TERM": "dumb"}
        proc = subprocess.Popen(
            argv, cwd=run_dir, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=die_with_parent
        )
        code = ctx.wait(proc, copier)
        copier(ended=True)  # the last epoch's pair, written just before the exit
        epochs = study.schedule.steps // study.schedule.val_every
        if code or epochs not in copier.copied:
            raise WorkbenchError(
                f"{run_dir / 'train.log'}: SfmLearner-Pytorch's train.py ended (exit {code}) "
                f"with epochs {sorted(copier.copied)} of {epochs} saved"
            )
        wall = time.monotonic() - t0
        curve = []
        for epoch in sorted(copier.copied):
            score = score_reference_epoch(*copier.copied[epoch], data, study)
            curve.append((epoch * study.schedule.val_every, score["abs_rel"]))
        ckpt_path = run_dir / "last.pt"
        size = {"height": study.schedule.height, "width": study.schedule.width}
        save_checkpoint(ckpt_path, import_sfmlearner(*copier.copied[epochs], **size))
        final = evaluate(study, data, ckpt_path, run_dir / "reports", log, places)
    shutil.rmtree(epochs_dir)
    extra = {
        "reference_argv": [Path(argv[1]).name, *argv[3:]],
        "reference_train_list_repeats": repeats,
        "weight_stats_last100": {},
    }
    return make_record(study, name, wall, curve, final, extra)
