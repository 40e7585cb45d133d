"""A study's evaluation of one checkpoint: its `sfmwb eval` commands, each a child process.

The commands are the study's ``evaluate`` (default: :data:`DEFAULT_EVALUATE`, `sfmwb eval depth`
and `sfmwb eval pose` on the data's val split) and its ``depth_columns``; their JSON reports go
to a folder of the run, their headline numbers into the run's record.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import IO

from workbench.errors import WorkbenchError
from workbench.study.spec import Study, expand

__all__ = ["DEPTH_KEYS", "POSE_KEYS", "DEFAULT_EVALUATE", "one_thread_env", "sfmwb", "evaluate"]

DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "n_images")
POSE_KEYS = ("ate_mean", "ate_std", "n_snippets")

DEFAULT_EVALUATE = {
    "depth": ("eval", "depth", "--data", "{data}", "--split", "val", "--checkpoint", "{checkpoint}",
              "--device", "cpu", "--json", "{json}"),
    "pose": ("eval", "pose", "--data", "{data}", "--split", "val", "--checkpoint", "{checkpoint}",
             "--device", "cpu", "--json", "{json}"),
}  # fmt: skip


def one_thread_env() -> dict[str, str]:
    """The environment of a child that shares the cores with the others: one torch thread."""
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def start_sfmwb(argv: list[str], log: IO[str], **popen) -> subprocess.Popen:
    """Start `sfmwb ARGV` with one torch thread, its command line and its output into `log`
    (`popen`: more keyword arguments of subprocess.Popen)."""
    log.write(f"$ sfmwb {shlex.join(argv)}\n")
    log.flush()
    return subprocess.Popen(
        [sys.executable, "-m", "workbench", *argv],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=one_thread_env(),
        **popen,
    )


def sfmwb(argv: list[str], log: IO[str]) -> None:
    """Run `sfmwb ARGV` to its end, its output into `log`; WorkbenchError naming the log when it
    fails."""
    proc = start_sfmwb(argv, log)
    try:
        code = proc.wait()
    except BaseException:  # an interrupt: the child goes with us
        proc.kill()
        proc.wait()
        raise
    if code:
        raise WorkbenchError(f"{log.name}: `sfmwb {argv[0]} {argv[1]}` failed (exit {code})")


def evaluate(study: Study, data: Path, ckpt: Path, reports: Path, log: IO[str], places: dict) -> dict:
    """The study's evaluation of `ckpt`, reports in `reports` -> the record's ``depth``,
    ``depth_columns`` (where the study has them), ``pose`` and ``pose_reference_predictors``."""
    reports.mkdir(parents=True, exist_ok=True)
    depth_json, pose_json = reports / "depth.json", reports / "pose.json"
    commands = study.evaluate or DEFAULT_EVALUATE
    for kind, out in (("depth", depth_json), ("pose", pose_json)):
        if commands[kind] is None:
            continue
        argv = [expand(a, data, checkpoint=ckpt, json=out, **places) for a in commands[kind]]
        sfmwb(argv, log)
    depth = json.loads(depth_json.read_text())
    pose = json.loads(pose_json.read_text()) if commands["pose"] is not None else {}
    refs = pose.get("reference_predictors") or {}
    columns = {}
    for column, command in study.depth_columns.items():
        out = reports / f"depth-{column}.json"
        sfmwb([expand(a, data, checkpoint=ckpt, json=out, **places) for a in command], log)
        rep = json.loads(out.read_text())
        columns[column] = {k: rep.get(k) for k in DEPTH_KEYS}
    return {
        "depth": {k: depth.get(k) for k in DEPTH_KEYS},
        **({"depth_columns": columns} if columns else {}),
        "pose": {k: pose.get(k) for k in POSE_KEYS},
        "pose_reference_predictors": {k: (v or {}).get("ate_mean") for k, v in refs.items()},
    }
