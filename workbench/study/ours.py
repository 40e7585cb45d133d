"""One `sfmwb train` run of a study as a job: train (or resume) WORK/runs/NAME, evaluate it, and
answer its record.

The run trains with the study's schedule, one torch thread, its log in WORK/runs/NAME/train.log.
Stopped at the deadline, it resumes from its last.pt at the next call (`sfmwb train --resume`,
exact); WORK/runs/NAME/study-wall.json keeps the wall time of the parts before.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.evaluate import evaluate, start_sfmwb
from workbench.study.records import git_commit, make_record
from workbench.study.runner import JobContext, WallClock
from workbench.study.spec import Study, expand, split_name, unexpand

__all__ = ["WEIGHT_KEYS", "WALL_FILE", "START_FILE", "train_argv", "weight_stats", "train_ours"]

WEIGHT_KEYS = (
    "epipolar_weight_p50",
    "epipolar_weight_p99",
    "epipolar_weight_max",
    "epipolar_residual_p50",
    "epipolar_residual_p99",
)
WALL_FILE = "study-wall.json"
START_FILE = "study-run.json"
"""In WORK/runs/NAME: the train_argv (placeholders) and commit the run was started with."""


def train_argv(study: Study, name: str, data: Path, run_dir: Path, places: dict) -> list[str]:
    """`sfmwb train` argv of run `name` (a first part; a resume appends ``--resume``)."""
    group, seed = split_name(name)
    variant, own_args = study.run_specs[group]
    s = study.schedule
    return [
        "train", str(data), "--out", str(run_dir), "--variant", variant, "--seed", str(seed),
        "--steps", str(s.steps), "--batch-size", str(s.batch_size), "--height", str(s.height),
        "--width", str(s.width), "--val-every", str(s.val_every), "--checkpoint-every",
        str(s.checkpoint_every), "--precision", s.precision, "--val-depth-frames", "1000",
        "--no-channels-last", "--workers", "0", "--no-progress",
        *(expand(a, data, **places) for a in (*study.train_args, *own_args)),
    ]  # fmt: skip


def weight_stats(metrics: Path, steps: int) -> dict:
    """Median over the last 100 training steps of the epipolar weight's logged statistics."""
    rows = []
    for line in metrics.read_text().splitlines():
        try:
            r = json.loads(line)
        except ValueError:
            continue
        if r.get("event") == "step" and r.get("step", 0) > steps - 100:
            rows.append(r)

    def med(key):
        vals = sorted(r[key] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key]))
        return vals[len(vals) // 2] if vals else None

    return {k: med(k) for k in WEIGHT_KEYS}


def train_ours(ctx: JobContext, study: Study, name: str, data: Path, work: Path, places: dict) -> dict:
    """Train (or resume) run `name` in WORK/runs/NAME until it ends or `ctx` stops it (Stopped),
    evaluate its last.pt -> its record (train_argv with placeholders, not this machine's folders)."""
    from workbench.children import die_with_parent
    from workbench.evaluation.curves import curve_from_metrics

    run_dir = work / "runs" / name
    run_dir.mkdir(parents=True, exist_ok=True)
    resume = (run_dir / "last.pt").is_file()
    argv = train_argv(study, name, data, run_dir, places)
    recorded = [unexpand(a, data, places) for a in argv[3:]]  # the record's: no machine folder
    commit = git_commit()
    started = _started_as(run_dir, study, name, recorded) if resume else None
    if resume:
        argv.append("--resume")
    else:
        from workbench.atomic import atomic_write_json

        started = {"train_argv": recorded, "commit": commit}
        atomic_write_json(run_dir / START_FILE, started)
    clock = WallClock(run_dir / WALL_FILE, resume)  # wall time of the parts before, for the record
    with open(run_dir / "train.log", "a" if resume else "w") as log:
        proc = start_sfmwb(argv, log, preexec_fn=die_with_parent)
        try:
            code = ctx.wait(proc, clock.poll)
        finally:
            clock.save()
        if code:
            raise WorkbenchError(f"{run_dir / 'train.log'}: training {name} failed (exit {code})")
        final = evaluate(study, data, run_dir / "last.pt", run_dir / "reports", log, places)
    curve = [(step, v) for step, v, _ in curve_from_metrics(run_dir / "metrics.jsonl")]
    extra = {
        "weight_stats_last100": weight_stats(run_dir / "metrics.jsonl", study.schedule.steps),
        "train_argv": recorded,  # the command of the run, whether or not a part resumed
        "resumed": resume,  # trained in more than one call (each part resumed exactly)
    }
    if started is not None and started.get("commit") and started["commit"] != commit:
        # the code that trained it first; the evaluation (and any resumed part) ran at the other
        extra.update(commit=started["commit"], resumed_at_commit=commit)
    return make_record(study, name, clock.total(), curve, final, extra)


def _started_as(run_dir: Path, study: Study, name: str, recorded: list[str]) -> dict | None:
    """What run `name` in `run_dir` was started with (None: a folder of an older runner, which
    kept no record of it); WorkbenchError where study.json now gives it another command, so a
    resume would continue another run than the one asked for."""
    path = run_dir / START_FILE
    if not path.is_file():
        return None
    try:
        started = json.loads(path.read_text(encoding="utf-8"))
        before = [str(a) for a in started["train_argv"]]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as e:
        raise WorkbenchError(
            f"{path}: not a run start file ({e}); remove {run_dir} to start {name} again"
        ) from None
    if before != recorded:
        first = next(
            (f"{a!r} -> {b!r}" for a, b in zip(before, recorded, strict=False) if a != b),
            f"{len(before)} -> {len(recorded)} arguments",
        )
        raise WorkbenchError(
            f"{run_dir}: started with another command than {study.spec_path} gives {name} now "
            f"({first}); remove the folder to start the run again"
        )
    return started
