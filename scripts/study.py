"""Learning studies on a fixed dataset, in parts that any machine can continue: whole runs, each
finished run's numbers committed as small JSON, the tables and plots rebuilt from that JSON alone.

    .venv/bin/python scripts/study.py run docs/results/kitchen --work WORK/kitchen --budget-min 100 \\
        --reference-checkout WORK/refs/SfmLearner-Pytorch --reference-python WORK/refs/venv/bin/python
    .venv/bin/python scripts/study.py status docs/results/kitchen
    .venv/bin/python scripts/study.py report docs/results/kitchen    # -> report.md, curves.png

A study is a folder STUDY holding study.json (what is compared, written by hand and committed):

    {"format": "sfmwb-study", "version": 1, "name": ..., "description": ...,
     "data": {"stages": [[sfmwb argv...], ...],   # {data} = the work data folder, {shared} = ../shared
              "train": [scene, ...], "val": [scene, ...]},       # optional: the split lists to write
     "schedule": {"steps", "batch_size", "height", "width", "val_every", "checkpoint_every", "precision"},
     "train_args": [extra `sfmwb train` arguments of every run],
     "variants": [...],                      # runs named after their preset, or, for other runs:
     "runs": [{"name": ..., "variant": ..., "train_args": [...]}, ...],   # e.g. a fine-tune
     "seeds": [...],
     "evaluate": {"depth": [argv], "pose": [argv]},   # optional; {checkpoint}, {json}, {data}, ...
     "reference": {"seeds": [...], "args": [SfmLearner-Pytorch train.py arguments]}}   # optional

Placeholders in the stages, train_args and evaluate: {data} (the work data folder), {shared}
(../shared, or --shared), {work} (--work), {study} (the study folder), and in evaluate also
{checkpoint} and {json}. The default evaluation is `sfmwb eval depth` and `sfmwb eval pose` on
the data's val split.

And, once runs have finished, STUDY/runs/NAME.json (NAME = VARIANT-sSEED, or reference-sSEED for
SfmLearner-Pytorch's own train.py): the settings and machine it ran with, the held-out curve, the
final scores of `sfmwb eval depth` and `sfmwb eval pose` on the val split, the epipolar weight's
statistics during the last 100 steps, wall time. Nothing else (no checkpoints) goes to STUDY.

`run` makes the data in WORK/data from the stages (once; refused if WORK/data was made from
other stages), then trains the runs that have no STUDY/runs/NAME.json yet, one per core, each
with one torch thread, evaluates each one as it finishes, and writes its JSON. With --budget-min
it starts no run after the deadline and stops the running ones there: an `sfmwb train` run
resumes from WORK/runs/NAME/last.pt at the next call on the same machine (exact); a reference
run cannot resume and starts again; on another machine every unfinished run starts again.
`report` needs nothing but STUDY.

The reference runs SfmLearner-Pytorch's train.py from its own checkout (never copied here) on
the data exported to its format (scripts/export_sfmlearner_pytorch.py), with the schedule's
epoch size = val_every, so its per-epoch checkpoint gives a point of the curve; each epoch's
checkpoint is copied as it appears, imported (workbench/training/imported.py) and scored by the same
held-out scorer as our runs (workbench.training.heldout) after the training ends.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a file from anywhere: import this checkout's workbench
    sys.path.insert(0, str(ROOT))

from workbench.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text, figure_png  # noqa: E402
from workbench.errors import WorkbenchError  # noqa: E402

SPEC_FILE = "study.json"
SPEC_FORMAT = "sfmwb-study"
RUN_FORMAT = "sfmwb-study-run"
DATA_MARK = ".study-data.json"
REFERENCE = "reference"
SCHEDULE_KEYS = ("steps", "batch_size", "height", "width", "val_every", "checkpoint_every", "precision")
DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "n_images")
POSE_KEYS = ("ate_mean", "ate_std", "n_snippets")
WEIGHT_KEYS = (
    "epipolar_weight_p50",
    "epipolar_weight_p99",
    "epipolar_weight_max",
    "epipolar_residual_p50",
    "epipolar_residual_p99",
)


@dataclasses.dataclass(frozen=True)
class Schedule:
    """What every run of a study shares: the training schedule and the image size."""

    steps: int
    batch_size: int
    height: int
    width: int
    val_every: int
    checkpoint_every: int
    precision: str = "fp32"


@dataclasses.dataclass(frozen=True)
class Study:
    """STUDY/study.json, checked."""

    folder: Path
    name: str
    description: str
    stages: tuple[tuple[str, ...], ...]
    train_scenes: tuple[str, ...] | None
    val_scenes: tuple[str, ...] | None
    schedule: Schedule
    train_args: tuple[str, ...]
    variants: tuple[str, ...]
    """The run groups in order: a preset's name, or a "runs" entry's name."""
    run_specs: dict[str, tuple[str, tuple[str, ...]]]
    """group name -> (preset, its own extra train arguments)."""
    seeds: tuple[int, ...]
    reference_seeds: tuple[int, ...]
    reference_args: tuple[str, ...]
    evaluate: dict[str, tuple[str, ...]] | None = None
    depth_columns: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Further depth evaluations, each its own column (e.g. the 4 Eigen test frames of a drive)."""
    predictions: dict[str, str] = dataclasses.field(default_factory=dict)
    """Rows of other methods' predictions: label -> a predictions array aligned with the lines of
    evaluate.depth's --split (e.g. PyDNet's), scored by every depth command."""

    @property
    def runs_dir(self) -> Path:
        return self.folder / "runs"

    def run_names(self) -> list[str]:
        """Seed by seed (the first seed of everything is complete first); the reference of a
        seed beside that seed's runs."""
        names = []
        for seed in sorted(set(self.seeds) | set(self.reference_seeds)):
            if seed in self.reference_seeds:
                names.append(f"{REFERENCE}-s{seed}")
            if seed in self.seeds:
                names += [f"{v}-s{seed}" for v in self.variants]
        return names


def split_name(name: str) -> tuple[str, int]:
    """'ours-flow-s1' -> ('ours-flow', 1)."""
    variant, _, seed = name.rpartition("-s")
    return variant, int(seed)


def load_study(folder: str | Path) -> Study:
    from workbench.data.sizes import check_image_size
    from workbench.training.config import VARIANT_NAMES

    folder = Path(folder)
    path = folder / SPEC_FILE
    try:
        spec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: missing (a study folder holds study.json)") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise WorkbenchError(f"{path}: not readable as JSON ({e})") from None

    def bad(what: str) -> WorkbenchError:
        return WorkbenchError(f"{path}: {what}")

    if not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT:
        raise bad(f"not a study file (format must be {SPEC_FORMAT!r})")
    try:
        data, sched = spec["data"], spec["schedule"]
        stages = tuple(tuple(str(a) for a in st) for st in data["stages"])
        schedule = Schedule(**{k: sched[k] for k in SCHEDULE_KEYS if k in sched})
        variants = tuple(spec.get("variants", ()))
        run_specs = {v: (v, ()) for v in variants}
        for r in spec.get("runs", ()):
            name = str(r["name"])
            if name in run_specs:
                raise bad(f"run {name!r} is named twice")
            run_specs[name] = (str(r["variant"]), tuple(str(a) for a in r.get("train_args", ())))
        evaluate = spec.get("evaluate")
        if evaluate is not None:
            # "pose": null for data without poses (a KITTI raw drive without OXTS)
            evaluate = {
                k: None if evaluate.get(k) is None else tuple(str(a) for a in evaluate[k])
                for k in ("depth", "pose")
            }
            if evaluate["depth"] is None:
                raise bad("evaluate.depth: a depth evaluation command is needed")
            extra = spec["evaluate"].get("depth_columns") or {}
            columns = {str(k): tuple(str(a) for a in v) for k, v in extra.items()}
        else:
            columns = {}
        predictions = {str(k): str(v) for k, v in (spec.get("predictions") or {}).items()}
        if predictions and evaluate is None:
            raise bad("predictions: rows of predictions need an evaluate.depth command with --split")
        seeds = tuple(int(s) for s in spec.get("seeds", ()))
        ref = spec.get("reference") or {}
        ref_seeds = tuple(int(s) for s in ref.get("seeds", ()))
        ref_args = tuple(str(a) for a in ref.get("args", ()))
    except (KeyError, TypeError, ValueError) as e:
        raise bad(f"incomplete or mistyped ({type(e).__name__}: {e})") from None
    for name, (v, _) in run_specs.items():
        if v not in VARIANT_NAMES:
            raise bad(f"unknown variant {v!r} (one of {', '.join(VARIANT_NAMES)})")
        if not name or "/" in name or name == REFERENCE:
            raise bad(f"run name {name!r}: not a usable name")
    if len(set(variants)) != len(variants) or len(set(seeds)) != len(seeds):
        raise bad("a variant or a seed is named twice")
    if not run_specs and not ref_seeds:
        raise bad("nothing to run: no variants and no reference seeds")
    for k in SCHEDULE_KEYS[:-1]:
        v = getattr(schedule, k)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise bad(f"schedule.{k} must be an integer >= 1, got {v!r}")
    if schedule.precision not in ("fp32", "bf16"):
        raise bad(f"schedule.precision must be fp32 or bf16, got {schedule.precision!r}")
    if ref_seeds and schedule.steps % schedule.val_every:
        raise bad("schedule.steps must be a multiple of val_every (the reference's epoch size)")
    check_image_size(schedule.height, schedule.width, f"{path}: schedule height/width")
    splits = {k: (tuple(data[k]) if data.get(k) else None) for k in ("train", "val")}
    return Study(
        folder=folder,
        name=str(spec.get("name", folder.name)),
        description=str(spec.get("description", "")),
        stages=stages,
        train_scenes=splits["train"],
        val_scenes=splits["val"],
        schedule=schedule,
        train_args=tuple(str(a) for a in spec.get("train_args", ())),
        variants=tuple(run_specs),
        run_specs=run_specs,
        seeds=seeds,
        reference_seeds=ref_seeds,
        reference_args=ref_args,
        evaluate=evaluate,
        depth_columns=columns,
        predictions=predictions,
    )


def finished_runs(study: Study) -> dict[str, dict]:
    """{name: its STUDY/runs/NAME.json} of the runs that have one; WorkbenchError naming a file
    that is not a run record."""
    out = {}
    for name in study.run_names():
        path = study.runs_dir / f"{name}.json"
        if not path.is_file():
            continue
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise WorkbenchError(f"{path}: not readable as JSON ({e}); remove it to run it again") from None
        if not isinstance(rec, dict) or rec.get("format") != RUN_FORMAT:
            raise WorkbenchError(f"{path}: not a study run record; remove it to run it again")
        if rec.get("schedule") != dataclasses.asdict(study.schedule):
            raise WorkbenchError(
                f"{path}: made with another schedule than {study.folder / SPEC_FILE}'s; remove it to run "
                "it again"
            )
        out[name] = rec
    return out


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------


def _expand(arg: str, data: Path, **places: Path | str) -> str:
    """`arg` with {data} and each of `places` ({shared}, {work}, {study}, the --input names, ...)
    filled in; WorkbenchError naming a placeholder left unfilled."""
    out = arg.replace("{data}", str(data))
    for key, value in places.items():
        out = out.replace("{" + key + "}", str(value))
    left = re.findall(r"\{([A-Za-z_][A-Za-z0-9_]*)\}", out)
    if left:
        raise WorkbenchError(
            f"{arg!r}: placeholder {{{left[0]}}} is not filled (give it with --input {left[0]}=PATH)"
        )
    return out


def _unexpand(arg: str, data: Path, places: dict) -> str:
    """The reverse of _expand for a record: this machine's folders back to their placeholders, so
    that a committed record carries no path of the machine it was made on."""
    pairs = [("data", str(data))] + [(k, str(v)) for k, v in places.items() if isinstance(v, (str, Path))]
    for key, value in sorted(pairs, key=lambda kv: -len(kv[1])):  # the longest (innermost) first
        if value and value not in (".", "/"):
            arg = arg.replace(value, "{" + key + "}")
    return arg


def data_recipe(study: Study) -> dict:
    """As JSON holds it (lists), so that a stored recipe compares equal."""
    return json.loads(
        json.dumps({"stages": study.stages, "train": study.train_scenes, "val": study.val_scenes})
    )


def make_data(study: Study, work: Path, places: dict) -> Path:
    """WORK/data, made from the study's stages unless it was already (WORK/data/.study-data.json
    holds the recipe it was made from). Made in WORK/data.partial and renamed when whole, so a
    killed call leaves no WORK/data that looks made."""
    from workbench.data.folders import list_scenes, write_split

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
        raise WorkbenchError(f"{data}: exists but was not made by this script; use another --work")
    partial = work / "data.partial"
    if partial.exists():
        shutil.rmtree(partial)  # a killed call's half-made data
    partial.mkdir(parents=True)
    for stage in study.stages:
        argv = [_expand(a, partial, **places) for a in stage]
        print(f"[study] $ sfmwb {shlex.join(argv)}", flush=True)
        proc = subprocess.run([sys.executable, "-m", "workbench", *argv], cwd=ROOT)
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
    partial.rename(data)
    return data


# --------------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------------


def machine_line() -> str:
    from workbench.machine import machine_line as line

    return line()


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _one_thread_env() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _sfmwb(argv: list[str], log) -> None:
    log.write(f"$ sfmwb {shlex.join(argv)}\n")
    log.flush()
    proc = subprocess.run(
        [sys.executable, "-m", "workbench", *argv],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=_one_thread_env(),
    )
    if proc.returncode:
        raise WorkbenchError(f"{log.name}: `sfmwb {argv[0]} {argv[1]}` failed (exit {proc.returncode})")


DEFAULT_EVALUATE = {
    "depth": ("eval", "depth", "--data", "{data}", "--split", "val", "--checkpoint", "{checkpoint}",
              "--device", "cpu", "--json", "{json}"),
    "pose": ("eval", "pose", "--data", "{data}", "--split", "val", "--checkpoint", "{checkpoint}",
             "--device", "cpu", "--json", "{json}"),
}  # fmt: skip


def evaluate(study: Study, data: Path, ckpt: Path, reports: Path, log, places: dict) -> dict:
    """The study's evaluation of `ckpt` (default: `sfmwb eval depth` and `sfmwb eval pose` on the
    val split) -> their headline numbers."""
    reports.mkdir(parents=True, exist_ok=True)
    depth_json, pose_json = reports / "depth.json", reports / "pose.json"
    commands = study.evaluate or DEFAULT_EVALUATE
    for kind, out in (("depth", depth_json), ("pose", pose_json)):
        if commands[kind] is None:
            continue
        argv = [_expand(a, data, checkpoint=ckpt, json=out, **places) for a in commands[kind]]
        _sfmwb(argv, log)
    depth = json.loads(depth_json.read_text())
    pose = json.loads(pose_json.read_text()) if commands["pose"] is not None else {}
    refs = pose.get("reference_predictors") or {}
    columns = {}
    for column, command in study.depth_columns.items():
        out = reports / f"depth-{column}.json"
        _sfmwb([_expand(a, data, checkpoint=ckpt, json=out, **places) for a in command], log)
        rep = json.loads(out.read_text())
        columns[column] = {k: rep.get(k) for k in DEPTH_KEYS}
    return {
        "depth": {k: depth.get(k) for k in DEPTH_KEYS},
        **({"depth_columns": columns} if columns else {}),
        "pose": {k: pose.get(k) for k in POSE_KEYS},
        "pose_reference_predictors": {k: (v or {}).get("ate_mean") for k, v in refs.items()},
    }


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


def record(study: Study, name: str, wall_s: float, curve: list, final: dict, extra: dict) -> dict:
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


_PRINT_LOCK = threading.Lock()


def say(text: str) -> None:
    """One whole line at a time from the runner's threads."""
    with _PRINT_LOCK:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


class Stopped(Exception):
    """The call's deadline came while the run trained."""


def _wait(proc: subprocess.Popen, deadline: float | None, poll=None) -> None:
    """Wait for `proc`, calling `poll()` every second; at `deadline` terminate it and raise Stopped."""
    while proc.poll() is None:
        if deadline is not None and time.monotonic() >= deadline:
            proc.terminate()
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            raise Stopped
        if poll is not None:
            poll()
        time.sleep(1.0)
    if poll is not None:
        poll()


def wall_clock(timing: Path, before: float, t0: float, every_s: float = 30.0):
    """-> poll() for _wait: writes {"wall_s": before + time since t0} to `timing` at most every
    `every_s`, so that a runner killed mid-run (Ctrl-C, SIGTERM, a lost machine) leaves the wall
    time of the part it ran, to within `every_s`, for the resumed run's record."""
    last = [float("-inf")]

    def poll() -> None:
        now = time.monotonic()
        if now - last[0] >= every_s:
            atomic_write_json(timing, {"wall_s": before + now - t0})
            last[0] = now

    return poll


def train_ours(study: Study, name: str, data: Path, work: Path, deadline: float | None, places: dict) -> dict:
    """Train (or resume) one `sfmwb train` run in WORK/runs/NAME, evaluate it -> its record."""
    from workbench.children import die_with_parent
    from workbench.evaluation.curves import curve_from_metrics

    group, seed = split_name(name)
    variant, own_args = study.run_specs[group]
    s = study.schedule
    run_dir = work / "runs" / name
    run_dir.mkdir(parents=True, exist_ok=True)
    resume = (run_dir / "last.pt").is_file()
    argv = [
        "train", str(data), "--out", str(run_dir), "--variant", variant, "--seed", str(seed),
        "--steps", str(s.steps), "--batch-size", str(s.batch_size), "--height", str(s.height),
        "--width", str(s.width), "--val-every", str(s.val_every), "--checkpoint-every",
        str(s.checkpoint_every), "--precision", s.precision, "--val-depth-frames", "1000",
        "--no-channels-last", "--workers", "0", "--no-progress",
        *(_expand(a, data, **places) for a in (*study.train_args, *own_args)),
    ]  # fmt: skip
    if resume:
        argv.append("--resume")
    timing = run_dir / "study-wall.json"  # wall time of the parts before, for the record
    before = json.loads(timing.read_text())["wall_s"] if resume and timing.is_file() else 0.0
    t0 = time.monotonic()
    with open(run_dir / "train.log", "a" if resume else "w") as log:
        log.write(f"$ sfmwb {shlex.join(argv)}\n")
        log.flush()
        proc = subprocess.Popen(
            [sys.executable, "-m", "workbench", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=_one_thread_env(),
            preexec_fn=die_with_parent,
        )
        try:
            _wait(proc, deadline, wall_clock(timing, before, t0))
        finally:
            atomic_write_json(timing, {"wall_s": before + time.monotonic() - t0})
        if proc.returncode:
            raise WorkbenchError(f"{run_dir / 'train.log'}: training {name} failed (exit {proc.returncode})")
        final = evaluate(study, data, run_dir / "last.pt", run_dir / "reports", log, places)
    curve = [(step, v) for step, v, _ in curve_from_metrics(run_dir / "metrics.jsonl")]
    extra = {
        "weight_stats_last100": weight_stats(run_dir / "metrics.jsonl", s.steps),
        "train_argv": [_unexpand(a, data, places) for a in argv[3:]],
    }
    return record(study, name, before + time.monotonic() - t0, curve, final, extra)


def reference_command(study: Study, checkout: Path, python: str, export: Path, seed: int) -> list[str]:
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


def train_reference(
    study: Study,
    name: str,
    data: Path,
    work: Path,
    deadline: float | None,
    checkout: Path,
    python: str,
    places: dict,
) -> dict:
    """SfmLearner-Pytorch's train.py from its checkout in WORK/runs/NAME (its checkpoints/ there),
    each epoch's checkpoint copied as it appears, then scored and the last one evaluated."""
    import torch

    from workbench.children import die_with_parent
    from workbench.training.checkpoint import save_checkpoint

    _, seed = split_name(name)
    export = work / "reference-data"
    if not export.is_dir():
        sys.path.insert(0, str(ROOT / "scripts"))
        from export_sfmlearner_pytorch import export as export_data

        export_data(data, export)
    run_dir = work / "runs" / name
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a reference run cannot resume: start it again
    epochs_dir = run_dir / "epochs"
    epochs_dir.mkdir(parents=True)
    argv = reference_command(study, checkout, python, export, seed)
    copied: dict[int, tuple[Path, Path]] = {}

    seen: dict[Path, tuple] = {}

    def copy_new_epoch(ended: bool = False) -> None:
        for disp in run_dir.glob("checkpoints/**/dispnet_checkpoint.pth.tar"):
            pose = disp.with_name("exp_pose_checkpoint.pth.tar")
            # the files are ~140 MB: read them only once they changed and then stood still for
            # 2 s (train.py writes the pair at the end of an epoch), not on every poll
            try:
                stamp = tuple((p.stat().st_mtime_ns, p.stat().st_size) for p in (disp, pose))
            except OSError:
                continue
            settling = not ended and time.time() - max(t for t, _ in stamp) / 1e9 < 2.0
            if seen.get(disp) == stamp or settling:
                continue
            seen[disp] = stamp
            try:
                d = torch.load(disp, map_location="cpu", weights_only=True)
                p = torch.load(pose, map_location="cpu", weights_only=True)
            except Exception:  # noqa: BLE001 (being written: the next poll reads it again)
                seen.pop(disp, None)
                continue
            if d.get("epoch") != p.get("epoch") or d.get("epoch") in copied:
                continue
            epoch = int(d["epoch"])
            dst = (epochs_dir / f"dispnet-{epoch}.pth.tar", epochs_dir / f"exp_pose-{epoch}.pth.tar")
            torch.save(d, dst[0])
            torch.save(p, dst[1])
            copied[epoch] = dst

    t0 = time.monotonic()
    with open(run_dir / "train.log", "w") as log:
        log.write(f"$ (cd {run_dir}) {shlex.join(argv)}\n")
        log.flush()
        # its progress bars (blessings) need a terminal size; off a terminal it reads LINES/COLUMNS
        env = {**_one_thread_env(), "LINES": "40", "COLUMNS": "120", "TERM": "dumb"}
        proc = subprocess.Popen(
            argv, cwd=run_dir, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=die_with_parent
        )
        _wait(proc, deadline, copy_new_epoch)
        copy_new_epoch(ended=True)  # the last epoch's pair, written just before the exit
        epochs = study.schedule.steps // study.schedule.val_every
        if proc.returncode or epochs not in copied:
            raise WorkbenchError(
                f"{run_dir / 'train.log'}: SfmLearner-Pytorch's train.py ended (exit {proc.returncode}) "
                f"with epochs {sorted(copied)} of {epochs} saved"
            )
        wall = time.monotonic() - t0
        curve = []
        for epoch in sorted(copied):
            score = score_reference_epoch(*copied[epoch], data, study)
            curve.append((epoch * study.schedule.val_every, score["abs_rel"]))
        from workbench.training.imported import import_sfmlearner

        ckpt_path = run_dir / "last.pt"
        size = {"height": study.schedule.height, "width": study.schedule.width}
        save_checkpoint(ckpt_path, import_sfmlearner(*copied[epochs], **size))
        final = evaluate(study, data, ckpt_path, run_dir / "reports", log, places)
    shutil.rmtree(epochs_dir)
    extra = {"reference_argv": [Path(argv[1]).name, *argv[3:]], "weight_stats_last100": {}}
    return record(study, name, wall, curve, final, extra)


# 2: constant and untrained scored by the study's own depth evaluation; 3: depth columns, predictions rows
BASELINES_VERSION = 3


def baselines(data: Path, study: Study, work: Path, places: dict) -> dict:
    """The rows a learned score is read against, on the val split: a constant depth, and the
    untrained `ours` networks (torch seed 0). ``constant_*`` and ``untrained_*`` are scored as the
    table's runs are (the study's depth evaluation where it has one, e.g. the Eigen protocol on
    KITTI scans); ``curve_constant_abs_rel`` as the held-out curve is (the trainer's score at the
    study's size). Cached in WORK/baselines.json."""
    cache = work / "baselines.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("version") == BASELINES_VERSION:
            return cached
    import numpy as np
    import torch

    from models.arch import build_networks
    from workbench.data.folders import list_scenes
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.training.checkpoint import make_checkpoint, save_checkpoint
    from workbench.training.config import TrainConfig
    from workbench.training.heldout import heldout_depth_score, scenes_with_depth

    scenes = scenes_with_depth(list_scenes(data, "val"))
    cfg = DepthEvalConfig(crop="none", max_depth=80.0)
    res = [evaluate_image(sc.read_depth(i), np.ones((8, 8)), cfg) for sc in scenes for i in sc.depth_frames]
    constant = mean_metrics([r for r in res if r is not None])
    torch.manual_seed(0)
    train_cfg = TrainConfig(variant="ours", height=study.schedule.height, width=study.schedule.width)
    arch = train_cfg.arch()
    depth_net, pose_net = build_networks(arch)
    untrained = heldout_depth_score(
        depth_net, scenes, study.schedule.height, study.schedule.width, torch.device("cpu")
    )
    out = {
        "version": BASELINES_VERSION,
        "constant_abs_rel": constant["abs_rel"],
        "constant_a1": constant["a1"],
        "untrained_abs_rel": untrained["abs_rel"],
        "untrained_a1": untrained["a1"],
        "curve_constant_abs_rel": constant["abs_rel"],
        "depth_frames": len(res),
        "scored_by": "the trainer's held-out score (= the default evaluation)",
    }
    if study.evaluate is not None:
        # The runs are scored by the study's own command: score the rows by it too, the constant
        # as a predictions file of ones (median scaling makes any constant the same).
        folder = work / "baselines"
        folder.mkdir(parents=True, exist_ok=True)
        ckpt = make_checkpoint(
            step=0,
            variant="ours",
            config=train_cfg.to_dict(),
            arch=arch.to_dict(),
            depth_net=depth_net.state_dict(),
            pose_net=pose_net.state_dict(),
        )
        untrained_pt = save_checkpoint(folder / "untrained.pt", ckpt)
        with open(folder / "eval.log", "w") as log:
            argv = [_expand(a, data, checkpoint=untrained_pt, json=folder / "untrained.json", **places)
                    for a in study.evaluate["depth"]]  # fmt: skip
            _sfmwb(argv, log)
            rep = json.loads((folder / "untrained.json").read_text())
            ones = folder / "constant.npy"
            n_rows = int(rep["n_images"]) + int(rep.get("n_skipped") or 0)
            np.save(ones, np.ones((n_rows, 8, 8), np.float32))
            argv = [_expand(a, data, checkpoint=untrained_pt, json=folder / "constant.json", **places)
                    for a in _with_predictions(study.evaluate["depth"], ones)]  # fmt: skip
            _sfmwb(argv, log)
            const = json.loads((folder / "constant.json").read_text())
            columns, rows = {}, {}
            main_lines = _split_lines(study.evaluate["depth"], data, places)
            for column, command in study.depth_columns.items():
                col: dict = {}
                argv = [_expand(a, data, checkpoint=untrained_pt, json=folder / f"untrained-{column}.json",
                                **places) for a in command]  # fmt: skip
                _sfmwb(argv, log)
                col["untrained"] = json.loads((folder / f"untrained-{column}.json").read_text())["abs_rel"]
                n_col = len(_split_lines(command, data, places))
                np.save(folder / f"constant-{column}.npy", np.ones((n_col, 8, 8), np.float32))
                argv = [_expand(a, data, json=folder / f"constant-{column}.json", **places)
                        for a in _with_predictions(command, folder / f"constant-{column}.npy")]  # fmt: skip
                _sfmwb(argv, log)
                col["constant"] = json.loads((folder / f"constant-{column}.json").read_text())["abs_rel"]
                columns[column] = col
            for k, (label, file) in enumerate(study.predictions.items()):
                preds = Path(_expand(file, data, **places))
                row: dict = {"file": _unexpand(str(preds), data, places)}
                argv = [_expand(a, data, json=folder / f"row{k}.json", **places)
                        for a in _with_predictions(study.evaluate["depth"], preds)]  # fmt: skip
                _sfmwb(argv, log)
                got = json.loads((folder / f"row{k}.json").read_text())
                row["depth"] = {m: got.get(m) for m in DEPTH_KEYS}
                array = np.load(preds)
                if len(array) != len(main_lines):
                    raise WorkbenchError(
                        f"{preds}: {len(array)} predictions for the {len(main_lines)} lines of "
                        "evaluate.depth's --split"
                    )
                row["depth_columns"] = {}
                for column, command in study.depth_columns.items():
                    lines = _split_lines(command, data, places)
                    index = {line: i for i, line in enumerate(main_lines)}
                    missing = [line for line in lines if line not in index]
                    if missing:
                        raise WorkbenchError(
                            f"{study.folder / SPEC_FILE}: depth_columns.{column}'s split has {missing[0]!r}, "
                            "not a line of evaluate.depth's split (a predictions row cannot be scored there)"
                        )
                    sub = folder / f"row{k}-{column}.npy"
                    np.save(sub, array[[index[line] for line in lines]])
                    argv = [_expand(a, data, json=folder / f"row{k}-{column}.json", **places)
                            for a in _with_predictions(command, sub)]  # fmt: skip
                    _sfmwb(argv, log)
                    got = json.loads((folder / f"row{k}-{column}.json").read_text())
                    row["depth_columns"][column] = {m: got.get(m) for m in DEPTH_KEYS}
                rows[label] = row
        out.update(
            constant_abs_rel=const["abs_rel"],
            constant_a1=const["a1"],
            untrained_abs_rel=rep["abs_rel"],
            untrained_a1=rep["a1"],
            depth_frames=int(rep["n_images"]),
            scored_by="the study's evaluate.depth command",
        )
        if columns:
            out["depth_columns"] = columns
        if rows:
            out["predictions"] = rows
    atomic_write_json(cache, out)
    return out


def _split_lines(argv: tuple[str, ...], data: Path, places: dict) -> list[str]:
    """The lines of an eval command's ``--split FILE`` (the order its predictions rows follow)."""
    if "--split" not in argv:
        raise WorkbenchError(f"{shlex.join(argv)}: a predictions row needs a --split FILE to align with")
    path = Path(_expand(argv[argv.index("--split") + 1], data, **places))
    try:
        return [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    except OSError as e:
        raise WorkbenchError(f"{path}: the split list cannot be read ({e.strerror})") from None


def _with_predictions(argv: tuple[str, ...], predictions: Path) -> list[str]:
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


# --------------------------------------------------------------------------------------------
# run / status / report
# --------------------------------------------------------------------------------------------


def runs_to_do(study: Study, done, only: list[str] | None) -> list[str]:
    """The runs not yet recorded: all in the study's order, or those of --only in the order given
    (the user says which matter first)."""
    todo = [n for n in study.run_names() if n not in done]
    if only is None:
        return todo
    unknown = [n for n in only if n not in study.run_names()]
    if unknown:
        raise WorkbenchError(f"--only {' '.join(unknown)}: not runs of {study.folder / SPEC_FILE}")
    return [n for n in dict.fromkeys(only) if n in todo]


def run_study(args: argparse.Namespace) -> int:
    t_start = time.monotonic()
    study = load_study(args.study)
    deadline = None if args.budget_min is None else t_start + 60.0 * args.budget_min
    done = finished_runs(study)
    todo = runs_to_do(study, done, args.only)
    checkout = Path(args.reference_checkout) if args.reference_checkout else None
    if any(n.startswith(REFERENCE + "-s") for n in todo):
        if checkout is None:
            say("[study] no --reference-checkout: the reference runs are left out")
            todo = [n for n in todo if not n.startswith(REFERENCE + "-s")]
        elif not (checkout / "train.py").is_file():
            raise WorkbenchError(
                f"{checkout / 'train.py'}: missing (--reference-checkout is SfmLearner-Pytorch's checkout)"
            )
    print(
        f"[study] {study.name}: {len(done)} runs finished, {len(todo)} to run: {' '.join(todo) or '-'}",
        flush=True,
    )
    if not todo:
        return 0
    # relative --work / --data mean what they mean where the user runs this script: the data
    # stages run with the checkout as their working folder, where a relative path would land
    work = Path(args.work).absolute()
    work.mkdir(parents=True, exist_ok=True)
    places = {"shared": Path(args.shared).resolve(), "work": work.resolve(), "study": study.folder.resolve()}
    for item in args.input or ():
        key, sep, value = item.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key) or not value:
            raise WorkbenchError(f"--input {item!r}: expected NAME=PATH (fills {{NAME}} in study.json)")
        if key in places or key in ("data", "checkpoint", "json"):
            raise WorkbenchError(f"--input {item!r}: {{{key}}} is the runner's own placeholder")
        if not Path(value).exists():
            raise WorkbenchError(f"--input {item!r}: {value} does not exist")
        places[key] = Path(value).resolve()
    data = Path(args.data).absolute() if args.data else make_data(study, work, places)
    base = baselines(data, study, work, places)
    study.runs_dir.mkdir(parents=True, exist_ok=True)
    lock = threading.Lock()
    queue = list(todo)
    failures: list[str] = []
    stopped: list[str] = []

    def worker() -> None:
        while True:
            with lock:
                if not queue or failures or (deadline is not None and time.monotonic() >= deadline):
                    return
                name = queue.pop(0)
            say(f"[study] start {name}")
            try:
                if name.startswith(REFERENCE + "-s"):
                    rec = train_reference(
                        study, name, data, work, deadline, checkout, args.reference_python, places
                    )
                else:
                    rec = train_ours(study, name, data, work, deadline, places)
            except Stopped:
                with lock:
                    stopped.append(name)
                say(f"[study] {name}: stopped at the deadline")
                continue
            except WorkbenchError as e:
                with lock:
                    failures.append(f"{name}: {e}")
                return
            rec["baselines"] = {
                **base,
                "zero_motion_ate": rec["pose_reference_predictors"].get("zero_motion"),
            }
            atomic_write_json(study.runs_dir / f"{name}.json", rec)
            say(
                f"[study] done {name}: abs rel {rec['depth']['abs_rel']:.4f}, ATE {rec['pose']['ate_mean']}, "
                f"{rec['wall_s'] / 60:.1f} min"
            )

    threads = [threading.Thread(target=worker) for _ in range(max(1, min(args.jobs, len(todo))))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        raise WorkbenchError("; ".join(failures))
    left = [n for n in study.run_names() if n not in finished_runs(study)]
    if left:
        say(f"[study] {len(left)} runs left ({' '.join(left)}); run the same command again")
    return 0


def _stats(values: list[float]) -> tuple[float, float, float] | None:
    vals = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return (sum(vals) / len(vals), min(vals), max(vals)) if vals and len(vals) == len(values) else None


def _fmt(stats, digits: int = 3) -> str:
    if stats is None:
        return "-"
    mean, lo, hi = stats
    return f"{mean:.{digits}f}" if lo == hi else f"{mean:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


# the held-out curve jumps from one validation to the next: the table also gives a mean of the last few
LAST_VALIDATIONS = 5


def last_validations_mean(record: dict, count: int = LAST_VALIDATIONS) -> float | None:
    """Mean held-out abs rel of a run record's last `count` curve points (None if it has fewer)."""
    pts = sorted((int(s), v) for s, v in record.get("curve") or [])
    return sum(v for _, v in pts[-count:]) / count if len(pts) >= count else None


def report_table(study: Study, runs: dict[str, dict]) -> str:
    """Markdown: per variant (and the reference) the mean over its finished seeds and the range."""
    cols = list(study.depth_columns)
    head = "".join(f" {c}: abs rel |" for c in cols)
    lines = [
        f"| run | seeds | abs rel | d<1.25 |{head} snippet ATE (m) | last {LAST_VALIDATIONS} val "
        "| applied w p50 / p99 | r p50 / p99 | steps | wall (min) |",
        "|---|---|---|---|" + "---|" * len(cols) + "---|---|---|---|---|---|",
    ]
    blank = " |" * len(cols)
    groups = ([REFERENCE] if study.reference_seeds else []) + list(study.variants)
    for g in groups:
        recs = [r for n, r in sorted(runs.items()) if split_name(n)[0] == g]
        if not recs:
            lines.append(f"| {g} | none yet | | |{blank} | | | | | |")
            continue
        ws = [r.get("weight_stats_last100") or {} for r in recs]
        w50 = _stats([w.get("epipolar_weight_p50") for w in ws])
        w99 = _stats([w.get("epipolar_weight_p99") for w in ws])
        wtxt = "-" if w50 is None else f"{w50[0]:.5f} / {w99[0]:.5f}"
        r50 = _stats([w.get("epipolar_residual_p50") for w in ws])
        r99 = _stats([w.get("epipolar_residual_p99") for w in ws])
        rtxt = "-" if r50 is None else f"{r50[0]:.2e} / {r99[0]:.2e}"
        label = "SfmLearner-Pytorch train.py" if g == REFERENCE else f"`{g}`"
        if g != REFERENCE and study.run_specs[g][0] != g:
            label += f" (`{study.run_specs[g][0]}`, {' '.join(study.run_specs[g][1])})"
        lines.append(
            f"| {label} | {', '.join(str(r['seed']) for r in recs)} "
            f"| {_fmt(_stats([r['depth']['abs_rel'] for r in recs]))} "
            f"| {_fmt(_stats([r['depth']['a1'] for r in recs]))} "
            + "".join(
                f"| {_fmt(_stats([(r.get('depth_columns') or {}).get(c, {}).get('abs_rel') for r in recs]))} "
                for c in cols
            )
            + f"| {_fmt(_stats([r['pose']['ate_mean'] for r in recs]), 4)} "
            f"| {_fmt(_stats([last_validations_mean(r) for r in recs]))} | {wtxt} | {rtxt} "
            f"| {recs[0]['schedule']['steps']} | {_fmt(_stats([r['wall_s'] / 60 for r in recs]), 0)} |"
        )
    base = next(iter(runs.values()), None)
    if base is not None and base.get("baselines"):
        b = base["baselines"]
        zm = "-" if b.get("zero_motion_ate") is None else f"{b['zero_motion_ate']:.4f}"
        bcols = b.get("depth_columns") or {}

        def col(kind: str) -> str:
            return "".join(f" {bcols[c][kind]:.3f} |" if c in bcols else " - |" for c in cols)

        lines.append(
            f"| constant depth / zero motion | - | {b['constant_abs_rel']:.3f} | {b['constant_a1']:.3f} "
            f"|{col('constant')} {zm} | - | - | - | 0 | - |"
        )
        lines.append(
            f"| untrained network (`ours`, seed 0) | - | {b['untrained_abs_rel']:.3f} "
            f"| {b['untrained_a1']:.3f} |{col('untrained')} - | - | - | - | 0 | - |"
        )
        for label, row in (b.get("predictions") or {}).items():
            rc = row.get("depth_columns") or {}
            lines.append(
                f"| {label} (`{row['file']}`) | - | {row['depth']['abs_rel']:.3f} "
                f"| {row['depth']['a1']:.3f} |"
                + "".join(f" {rc[c]['abs_rel']:.3f} |" if c in rc else " - |" for c in cols)
                + " - | - | - | - | - | - |"
            )
    return "\n".join(lines)


def write_curves(study: Study, runs: dict[str, dict]) -> Path:
    """STUDY/curves.png: held-out abs rel against step, the mean over seeds (line), each seed faint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.8))
    groups = ([REFERENCE] if study.reference_seeds else []) + list(study.variants)
    for k, g in enumerate(groups):
        recs = [r for n, r in sorted(runs.items()) if split_name(n)[0] == g]
        if not recs:
            continue
        colour = "black" if g == REFERENCE else f"C{k % 10}"
        curves = [dict((int(s), v) for s, v in r["curve"]) for r in recs]
        for c in curves:
            pts = sorted(c.items())
            ax.plot([p[0] for p in pts], [p[1] for p in pts], color=colour, alpha=0.25, linewidth=0.8)
        common = sorted(set.intersection(*(set(c) for c in curves)))
        mean = [sum(c[s] for c in curves) / len(curves) for s in common]
        label = ("SfmLearner-Pytorch" if g == REFERENCE else g) + (f" ({mean[-1]:.3f})" if mean else "")
        ax.plot(common, mean, "o-", color=colour, markersize=2, label=label)
    base = next(iter(runs.values()), {}).get("baselines")
    title = f"{study.name}: mean over seeds (line), each seed (faint)"
    points = [(int(s), v) for r in runs.values() for s, v in r["curve"]]
    if base:  # on the curve's own scale (the trainer's score), which a study's evaluation may not share
        level = base.get("curve_constant_abs_rel", base["constant_abs_rel"])
        ax.axhline(level, color="grey", linestyle="--", label=f"constant depth ({level:.3f})")
    if base and points:  # an early point far off (batch norm's running statistics) would flatten every curve
        steps = max(s for s, _ in points)
        later = max([v for s, v in points if s > steps / 4], default=0.0)
        top = 1.05 * max(1.5 * level, later)
        highest = max(v for _, v in points)
        if highest > top:
            ax.set_ylim(max(0.0, min(v for _, v in points) - 0.02), top)
            title += f"; clipped at {top:.2f} (highest point {highest:.2f})"
    ax.set_xlabel("step")
    ax.set_ylabel("held-out median-scaled abs rel")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return atomic_write_bytes(study.folder / "curves.png", figure_png(fig, dpi=110))


def report(args: argparse.Namespace) -> int:
    study = load_study(args.study)
    runs = finished_runs(study)
    if not runs:
        raise WorkbenchError(f"{study.runs_dir}: no finished runs yet (scripts/study.py run first)")
    table = report_table(study, runs)
    missing = [n for n in study.run_names() if n not in runs]
    text = (
        f"# {study.name}\n\n{study.description}\n\n{table}\n\n"
        + (f"Not yet run: {', '.join(missing)}.\n\n" if missing else "")
        + "![held-out curves](curves.png)\n\n"
        + f"Built by `python scripts/study.py report {study.folder}` from {len(runs)} run records.\n"
    )
    write_curves(study, runs)
    atomic_write_text(study.folder / "report.md", text)
    print(table)
    if missing:
        print(f"\nnot yet run: {' '.join(missing)}")
    print(f"\n[study] wrote {study.folder / 'report.md'} and {study.folder / 'curves.png'}")
    return 0


def status(args: argparse.Namespace) -> int:
    study = load_study(args.study)
    runs = finished_runs(study)
    for name in study.run_names():
        rec = runs.get(name)
        print(
            f"{name:<28} "
            + ("-" if rec is None else f"abs rel {rec['depth']['abs_rel']:.4f}  ({rec['machine']})")
        )
    return 0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="train and evaluate the runs not yet recorded")
    p.add_argument("study", help="the study folder (holds study.json)")
    p.add_argument("--work", required=True, help="folder for the data, checkpoints and logs (not committed)")
    p.add_argument("--data", default=None, help="use this prepared dataset instead of making WORK/data")
    p.add_argument("--shared", default=str(ROOT.parent / "shared"), help="what {shared} in the stages means")
    p.add_argument(
        "--budget-min",
        type=float,
        default=None,
        help="start no run after this many minutes, stop the running ones",
    )
    p.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="runs at a time (default: one per core)"
    )
    p.add_argument(
        "--only", nargs="+", default=None, help="run only these, in this order (e.g. ours-s0 reference-s0)"
    )
    p.add_argument(
        "--input",
        action="append",
        metavar="NAME=PATH",
        help="fill {NAME} in study.json with PATH (data a study names but cannot ship, e.g. a fetched KITTI "
        "raw tree); repeat for more",
    )
    p.add_argument("--reference-checkout", default=None, help="SfmLearner-Pytorch's checkout (its train.py)")
    p.add_argument("--reference-python", default=sys.executable, help="the Python that runs the reference")
    p = sub.add_parser("report", help="report.md and curves.png from the run records alone")
    p.add_argument("study")
    p = sub.add_parser("status", help="which runs are recorded")
    p.add_argument("study")
    args = ap.parse_args(argv)
    try:
        return {"run": run_study, "report": report, "status": status}[args.command](args)
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
