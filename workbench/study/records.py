"""The run records STUDY/runs/NAME.json: what a finished run leaves in the committed study folder.

A record (``"format": "sfmwb-study-run"``, version 1) holds ``name``, ``group``, ``variant``,
``seed``, ``schedule``, ``machine``, ``commit``, ``finished``, ``wall_s``, ``curve`` ([[step,
held-out abs rel], ...]), the final scores ``depth`` (``DEPTH_KEYS``), ``depth_columns`` (where
the study has them), ``pose`` (``POSE_KEYS``), ``pose_reference_predictors``, then what the kind
of run adds (``weight_stats_last100``, ``train_argv`` or ``reference_argv``) and ``baselines``.
Records are written whole (``workbench.atomic``); nothing else goes to STUDY.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import time
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.spec import REFERENCE, SPEC_FILE, Study, split_name

__all__ = ["RUN_FORMAT", "CHECKOUT", "finished_runs", "make_record", "write_record", "status_lines"]

RUN_FORMAT = "sfmwb-study-run"
CHECKOUT = Path(__file__).resolve().parents[2]
"""The folder holding the workbench package: its git commit goes into every record."""


def finished_runs(study: Study) -> dict[str, dict]:
    """{name: its STUDY/runs/NAME.json} of the runs that have one; WorkbenchError naming a file
    that is not a run record, or one made with another schedule."""
    out = {}
    for name in study.run_names():
        path = study.runs_dir / f"{name}.json"
        if not path.is_file():
            continue
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise WorkbenchError(f"{path}: not readable as JSON ({e}); {_again(name)}") from None
        if not isinstance(rec, dict) or rec.get("format") != RUN_FORMAT:
            raise WorkbenchError(f"{path}: not a study run record; {_again(name)}")
        if rec.get("schedule") != dataclasses.asdict(study.schedule):
            raise WorkbenchError(
                f"{path}: made with another schedule than {study.folder / SPEC_FILE}'s; {_again(name)}"
            )
        out[name] = rec
    return out


def _again(name: str) -> str:
    # without the record the runner resumes WORK/runs/NAME: a finished last.pt would only be
    # evaluated again
    return f"remove it, and WORK/runs/{name} to train it afresh, to run it again"


def machine_line() -> str:
    from workbench.machine import machine_line as line

    return line()


def git_commit() -> str | None:
    """The short commit of the checkout the package runs from (None outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(CHECKOUT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def make_record(study: Study, name: str, wall_s: float, curve: list, final: dict, extra: dict) -> dict:
    """The record of run `name`: `curve` [(step, held-out abs rel)], `final` (the evaluation's
    numbers, workbench.study.evaluate), `extra` (what the kind of run adds)."""
    group, seed = split_name(name)
    variant = REFERENCE if group == REFERENCE else study.run_specs[group][0]
    return {
        "format": RUN_FORMAT,
        "version": 1,
        "name": name,
        "group": group,
        "variant": variant,
        "seed": seed,
        "schedule": dataclasses.asdict(study.schedule),
        "machine": machine_line(),
        "commit": git_commit(),
        "finished": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "wall_s": round(wall_s, 1),
        "curve": [[int(s), float(v)] for s, v in curve],
        **final,
        **extra,
    }


def write_record(study: Study, record: dict) -> Path:
    """STUDY/runs/NAME.json, written whole (a killed call leaves the run unrecorded, not half)."""
    from workbench.atomic import atomic_write_json

    return atomic_write_json(study.runs_dir / f"{record['name']}.json", record)


def status_lines(study: Study) -> list[str]:
    """One line per run of the study: its name, and its abs rel and machine once recorded."""
    runs = finished_runs(study)
    names = study.run_names()
    width = max((len(n) for n in names), default=0)  # one column however long a run's name
    lines = []
    for name in names:
        rec = runs.get(name)
        lines.append(
            f"{name:<{width}}  "
            + ("-" if rec is None else f"abs rel {_score(rec['depth'].get('abs_rel'))}  ({rec['machine']})")
        )
    return lines


def _score(value) -> str:
    return "none (not finite)" if value is None else f"{value:.4f}"
