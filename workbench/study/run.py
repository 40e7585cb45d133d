"""`sfmwb study run`: the runs of a study not yet recorded, as jobs of the generic runner.

Everything the user can get wrong is checked before anything is written: study.json and the run
records, --only, --reference-checkout, each --input, every placeholder of study.json, the
predictions rows (where their files do not live in the data still to be made). Then, holding the
lock of WORK: WORK/data from the stages (workbench.study.data), the baselines
(workbench.study.baselines), and the runs, `jobs` at a time (workbench.study.runner), each
recorded as it finishes (workbench.study.records).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.records import CHECKOUT, finished_runs, write_record
from workbench.study.runner import Job, JobContext, JobEvent, run_jobs, say
from workbench.study.spec import (
    Study,
    check_placeholders,
    is_reference,
    load_study,
    parse_inputs,
    runs_to_do,
)

__all__ = ["RunOptions", "default_shared", "run_study"]


def default_shared() -> Path:
    """What {shared} means without --shared: the folder ``shared`` beside the checkout."""
    return CHECKOUT.parent / "shared"


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """The options of `sfmwb study run` (its --help says each)."""

    work: Path
    """Data, checkpoints and logs (never committed)."""
    data: Path | None = None
    """A prepared dataset to use instead of making WORK/data."""
    shared: Path | None = None
    """What {shared} means (None: :func:`default_shared`)."""
    budget_min: float | None = None
    """Start no run after this many minutes and stop the running ones (None: no limit)."""
    jobs: int = dataclasses.field(default_factory=lambda: os.cpu_count() or 1)
    """Runs at a time."""
    only: tuple[str, ...] | None = None
    """Only these runs, in this order."""
    inputs: tuple[str, ...] = ()
    """``NAME=PATH`` items filling {NAME}."""
    reference_checkout: Path | None = None
    """SfmLearner-Pytorch's checkout (None: the reference runs are left out)."""
    reference_python: str = sys.executable
    """The Python that runs the reference's train.py."""


def run_study(folder: str | Path, opts: RunOptions) -> int:
    """Train, evaluate and record the runs of STUDY `folder` that have no record yet -> 0 (a
    WorkbenchError naming the file for a fault; a failed run's error after the others ended)."""
    from workbench.locks import output_lock
    from workbench.study.baselines import baselines, check_prediction_rows
    from workbench.study.data import make_data

    t_start = time.monotonic()
    study = load_study(folder)
    deadline = None if opts.budget_min is None else t_start + 60.0 * opts.budget_min
    done = finished_runs(study)
    todo = runs_to_do(study, done, None if opts.only is None else list(opts.only))
    # absolute: the reference's train.py runs with its run folder as the working folder
    checkout = Path(opts.reference_checkout).absolute() if opts.reference_checkout else None
    reference_python = opts.reference_python
    if any(is_reference(n) for n in todo):
        if checkout is None:
            say("[study] no --reference-checkout: the reference runs are left out")
            todo = [n for n in todo if not is_reference(n)]
        elif not (checkout / "train.py").is_file():
            raise WorkbenchError(
                f"{checkout / 'train.py'}: missing (--reference-checkout is SfmLearner-Pytorch's checkout)"
            )
        else:
            reference_python = _interpreter(opts.reference_python)
    say(f"[study] {study.name}: {len(done)} runs finished, {len(todo)} to run: {' '.join(todo) or '-'}")
    if not todo:
        return 0
    # relative --work / --data mean what they mean where the user runs the command: the data
    # stages run with the checkout as their working folder, where a relative path would land
    # resolved once: the run folders are built from it, and a record's {work} must match them
    work = Path(opts.work).resolve()
    shared = Path(opts.shared) if opts.shared is not None else default_shared()
    places: dict = {"shared": shared.resolve(), "work": work, "study": study.folder.resolve()}
    places.update(parse_inputs(opts.inputs, study, places))
    check_placeholders(study, places)
    if work.is_relative_to(places["study"]):
        raise WorkbenchError(
            f"--work {opts.work}: inside the study folder {study.folder}, which holds only what is "
            "committed (study.json, the run records, the report); give a folder outside it"
        )
    given = Path(opts.data).resolve() if opts.data is not None else None
    check_prediction_rows(study, given or work / "data", places, data_made=given is not None)
    with output_lock(work, "sfmwb study run"):
        data = given if given is not None else make_data(study, work, places)
        base = baselines(data, study, work, places)
        study.runs_dir.mkdir(parents=True, exist_ok=True)
        jobs = [
            Job(n, _study_job(study, n, data, work, places, base, checkout, reference_python)) for n in todo
        ]
        outcome = run_jobs(jobs, opts.jobs, deadline, on_event=_teller(deadline))
    outcome.raise_failures()
    left = [n for n in study.run_names() if n not in finished_runs(study)]
    if left:
        say(f"[study] {len(left)} runs left ({' '.join(left)}); run the same command again")
    return 0


def _study_job(
    study: Study,
    name: str,
    data: Path,
    work: Path,
    places: dict,
    base: dict,
    checkout: Path | None,
    reference_python: str,
):
    """The job function of run `name`: train it, evaluate it, write its record -> the record."""

    def job(ctx: JobContext) -> dict:
        if is_reference(name):
            from workbench.study.reference import train_reference

            rec = train_reference(ctx, study, name, data, work, checkout, reference_python, places)
        else:
            from workbench.study.ours import train_ours

            rec = train_ours(ctx, study, name, data, work, places)
        rec["baselines"] = {**base, "zero_motion_ate": rec["pose_reference_predictors"].get("zero_motion")}
        write_record(study, rec)
        return rec

    return job


def _interpreter(python: str) -> str:
    """--reference-python as a path that works from any folder: a path made absolute (not
    resolved: a virtual environment's python is a link whose target is another environment),
    a bare name looked up on PATH now. WorkbenchError where there is none."""
    import os
    import shutil

    if os.sep in python:
        path = os.path.abspath(python)
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            raise WorkbenchError(f"--reference-python {python}: no executable file there")
        return path
    found = shutil.which(python)
    if found is None:
        raise WorkbenchError(f"--reference-python {python}: not found on PATH")
    return found


def _teller(deadline: float | None):
    """The runner's events as the study's progress lines."""
    return lambda event: _tell(event, deadline)


def _tell(event: JobEvent, deadline: float | None) -> None:
    if event.kind == "start":
        say(f"[study] start {event.name}")
    elif event.kind == "stopped":
        why = "at the deadline" if deadline is not None and time.monotonic() >= deadline else "(interrupted)"
        say(f"[study] {event.name}: stopped {why}")
    elif event.kind == "failed":
        say(f"[study] {event.name}: failed ({event.value}); the runs under way finish first")
    else:
        rec = event.value
        say(
            f"[study] done {event.name}: abs rel {_number(rec['depth'].get('abs_rel'))}, "
            f"ATE {_number((rec.get('pose') or {}).get('ate_mean'))}, {rec['wall_s'] / 60:.1f} min"
        )


def _number(value) -> str:
    """A record's score as a progress line shows it (a non-finite one is stored as null)."""
    return "none" if value is None else f"{value:.4f}"
