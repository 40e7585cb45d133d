"""`sfmwb demo`: the whole story on the built-in synthetic world, end to end.

Synthetic world with moving objects -> five-point step -> train `ours` and the SfMLearner
baseline (recorded to Rerun) -> evaluate both (depth metrics, snippet ATE, ATDE against five-point,
moving-object AUC; recorded) -> a results table and JSON -> the commands that open the recording and the app.

The demo composes the same subcommands a user runs by hand (through `workbench.cli.main`), so
what it shows is exactly what the CLI does.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

from workbench.atomic import atomic_write_json
from workbench.errors import WorkbenchError

__all__ = [
    "DemoConfig",
    "SCHEDULES",
    "TrainRun",
    "checkpoint_step",
    "evaluate_run",
    "report_paths",
    "results_entry",
    "results_table",
    "run_demo",
    "run_sfmwb",
    "train_runs",
    "train_variants",
    "world_stages",
]

# The baseline is SfmLearner-Pytorch's recipe: SfMLearner-TF's (`sfmlearner`, what the paper
# compared against) collapses to a constant depth on this world (docs/results.md section 1).
DEMO_VARIANTS = ("ours", "sfmlearner-pytorch")
DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
POSE_KEYS = (
    "ate_mean",
    "ate_std",
    "ate_rmse_mean",
    "atde_mean",
    "atde_five_point_mean",
    "atde_common_mean",
    "atde_five_point_common_mean",
    "n_pairs_common",
)


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """One demo schedule."""

    scenes: int
    """Scenes generated; the last `val_scenes` are held out for evaluation."""
    val_scenes: int
    frames: int
    """Frames per scene."""
    height: int
    width: int
    moving: int
    """Independently moving objects per scene."""
    steps: int
    """Training steps per variant."""
    batch_size: int = 4
    log_images_every: int = 25
    val_every: int | None = None
    """Validation (held-out abs rel in the log) every N steps; None: a third of the steps."""
    seed: int = 0
    """Seed of the synthetic world, and of the demo's trainings (a TrainRun may give its own)."""
    checkpoint_every: int | None = None
    """last.pt every N steps (and at the end); None: half the steps. A run stopped between two
    checkpoints resumes from the earlier one, so parts of a long run want a small N."""
    precision: str | None = None
    """`sfmwb train --precision` (fp32, bf16, auto); None: the trainer's default."""


# The world and schedule of the learning study (docs/results.md section 1: both variants reach
# held-out abs rel ~0.2-0.25 by 1000 steps, a constant depth 0.64); the two trainings run side
# by side, one core each.
_FULL = DemoConfig(
    scenes=8, val_scenes=2, frames=40, height=64, width=208, moving=3, steps=1000, log_images_every=100
)
SCHEDULES = {
    "full": dataclasses.replace(_FULL, val_every=250),
    # Under 3 minutes: what the test suite runs. Not smaller than 64x208: below that SIFT finds
    # too few matches for the five-point step.
    "quick": dataclasses.replace(
        _FULL, scenes=3, val_scenes=1, frames=10, moving=2, steps=6, batch_size=2, log_images_every=3
    ),
}


def run_sfmwb(argv: list[str]) -> None:
    """`sfmwb ARGV` in this process, echoed; WorkbenchError when it fails."""
    from workbench.cli import main

    print(f"\n$ sfmwb {' '.join(argv)}", flush=True)
    rc = main(argv)
    if rc != 0:
        raise WorkbenchError(f"demo step failed (exit {rc}): sfmwb {' '.join(argv)}")


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{path}: cannot read the results ({e})") from None


def _fmt(v) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f}"


def results_table(results: dict) -> str:
    """A Markdown table: one row per variant, the depth metrics, pose and moving-object AUC."""
    cols = [
        "abs rel",
        "sq rel",
        "RMSE",
        "RMSE log",
        "d<1.25",
        "d<1.25^2",
        "d<1.25^3",
        "ATE (SfMLearner)",
        "ATE (RMSE)",
        "ATDE net (same pairs)",
        "ATDE 5-pt (same pairs)",
        "moving AUC (epi weight)",
    ]
    lines = ["| variant | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name, r in results["variants"].items():
        d, p = r["depth"], r["pose"]
        vals = [d.get(k) for k in DEPTH_KEYS] + [
            p.get("ate_mean"),
            p.get("ate_rmse_mean"),
            p.get("atde_common_mean"),
            p.get("atde_five_point_common_mean"),
            r.get("moving_auc"),
        ]
        lines.append(f"| {name} | " + " | ".join(_fmt(v) for v in vals) + " |")
    return "\n".join(lines)


def _moving_auc(depth_report: dict, score: str) -> float | None:
    """Overall ROC AUC of `score` ('epipolar_weight' or 'explainability_inverted') against the
    ground-truth motion masks, from an `eval depth --moving` report."""
    entry = (depth_report.get("moving") or {}).get(score)
    return entry.get("auc_overall") if isinstance(entry, dict) else None


def _concurrent(n_variants: int) -> int:
    """Trainings at a time: one per core at most (--variants may name more than there are cores)."""
    return max(1, min(n_variants, os.cpu_count() or 1))


def _threads_each(n_variants: int) -> int:
    return max(1, (os.cpu_count() or 1) // _concurrent(n_variants))


def _train_argv(
    cfg: DemoConfig, data: Path, run_dir: Path, rrd: Path | None, variant: str, seed: int
) -> list[str]:
    """`sfmwb train` arguments of one run (training seed `seed`); `rrd` None: no recording."""
    argv = [
        "train",
        str(data),
        "--out",
        str(run_dir),
        "--variant",
        variant,
        "--steps",
        str(cfg.steps),
        "--batch-size",
        str(cfg.batch_size),
        "--height",
        str(cfg.height),
        "--width",
        str(cfg.width),
        "--seed",
        str(seed),
        "--val-every",
        str(cfg.val_every or max(cfg.steps // 3, 1)),
        "--checkpoint-every",
        str(cfg.checkpoint_every or max(cfg.steps // 2, 1)),
    ]
    if cfg.precision is not None:
        argv += ["--precision", cfg.precision]
    if rrd is not None:
        argv += ["--record", str(rrd), "--log-images-every", str(cfg.log_images_every)]
    return argv + [
        "--workers",
        "0",  # the cores go to the trainings; decoding a small snippet costs ~1% of a step
        "--no-progress",
    ]


@dataclasses.dataclass(frozen=True)
class TrainRun:
    """One `sfmwb train` process of :func:`train_runs`."""

    name: str
    """Its label in the messages and the key of its step in train_runs' answer ("ours", "seed-1/ours")."""
    variant: str
    run_dir: Path
    seed: int
    """Training seed: initial weights, data order and augmentation."""
    record: Path | None = None
    """Rerun recording of the training; a resumed run's holds only the part after the resume."""


def checkpoint_step(run_dir: Path) -> int:
    """The step of RUN/last.pt, 0 where there is none: how far a run has trained, and where
    `sfmwb train --resume` continues. RUN/metrics.jsonl can be ahead of it (the steps after the
    last checkpoint of a killed run are logged, then dropped by the resume), so the checkpoint
    is the record."""
    from workbench.training.checkpoint import load_checkpoint

    last = Path(run_dir) / "last.pt"
    return int(load_checkpoint(last)["step"]) if last.is_file() else 0


def train_runs(
    cfg: DemoConfig,
    data: Path,
    jobs: list[TrainRun],
    *,
    resume: bool = False,
    deadline: float | None = None,
    prefix: str = "[demo]",
) -> dict[str, int]:
    """Train `jobs` side by side as jobs of the project's runner (workbench.study.runner), up to
    one `sfmwb train` process per core, each with cores / n torch threads (two one-thread
    trainings make about twice the progress of one two-thread training on 2 cores), each logging
    to RUN/train.log; the held-out scores are echoed as they come. Raises WorkbenchError naming
    the log of the first training that failed (the others are stopped: ``on_failure="stop"``).

    A run folder from an earlier call is deleted (start afresh), unless `resume`: then a run
    whose last.pt has reached `cfg.steps` is not started again, and one with a last.pt continues
    it (`sfmwb train --resume`, exact; its train.log is appended to). `deadline` (a
    `time.monotonic()` value): after it the running trainings are terminated (a checkpoint is
    written atomically, so a killed run resumes from its last one) and the waiting ones are not
    started. Returns each job's step (by name): `cfg.steps` for a finished run, else the step of
    its last.pt (0: none)."""
    from workbench.study.runner import Job, run_jobs, say

    for job in jobs:  # before anything starts: a folder holding the user's files is refused
        if not (resume and (job.run_dir / "last.pt").is_file()):
            _check_demo_run(job.run_dir)
    # the thread count depends on the jobs, not on how many are left, so every part of a run
    # trains with the same number of threads
    env = {**os.environ, "OMP_NUM_THREADS": str(_threads_each(len(jobs)))}
    steps = {job.name: checkpoint_step(job.run_dir) if resume else 0 for job in jobs}
    todo = [
        Job(j.name, _training_job(cfg, data, j, resume, env, prefix))
        for j in jobs
        if steps[j.name] < cfg.steps
    ]
    outcome = run_jobs(todo, _concurrent(len(jobs)), deadline, on_failure="stop")
    outcome.raise_failures(named=False)  # the job's own message names its log
    if outcome.stopped or outcome.not_started:
        say(
            f"{prefix} time budget reached: stopped {', '.join(outcome.stopped) or 'none'}; "
            f"not started {', '.join(outcome.not_started) or 'none'}"
        )
    by_name = {job.name: job for job in jobs}
    for name in outcome.results:
        steps[name] = cfg.steps
    for name in outcome.stopped:
        steps[name] = checkpoint_step(by_name[name].run_dir)
    return steps


def _training_job(cfg: DemoConfig, data: Path, job: TrainRun, resume: bool, env: dict, prefix: str):
    """The runner's job function of one training: (re)start or resume its `sfmwb train`, echo
    its held-out scores, errors and warnings while it runs -> its exit status 0 (WorkbenchError
    naming its log when it fails; Stopped at the deadline or when another training failed)."""
    import subprocess

    from workbench.children import die_with_parent
    from workbench.study.runner import JobContext, say

    def run(ctx: JobContext) -> int:
        run_dir = job.run_dir
        again = resume and (run_dir / "last.pt").is_file()
        if run_dir.exists() and not again:
            _remove_demo_run(run_dir)  # the demo's own output from an earlier run: start afresh
        run_dir.mkdir(parents=True, exist_ok=True)
        argv = _train_argv(cfg, data, run_dir, job.record, job.variant, job.seed)
        if again:
            argv.append("--resume")
        say(f"$ sfmwb {' '.join(argv)}")
        log_path = run_dir / "train.log"
        shown = len(log_path.read_text(errors="replace").splitlines()) if again else 0

        def echo() -> None:
            nonlocal shown
            lines = log_path.read_text(errors="replace").splitlines()
            for line in lines[shown:]:
                if "held-out depth abs rel" in line or line.startswith(("error", "warning")):
                    say(f"{prefix}   {job.name}: {line}")
            shown = len(lines)

        with open(log_path, "a" if again else "w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "workbench", *argv],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                preexec_fn=die_with_parent,  # a killed demo leaves no training running
            )
            rc = ctx.wait(proc, echo)
        if rc != 0:
            raise WorkbenchError(f"{log_path}: training {job.name} failed (exit {rc}); its log says why")
        return rc

    return run


def _foreign_files(run_dir: Path) -> list[str]:
    """What in `run_dir` neither `sfmwb train` nor the demo wrote (names, sorted)."""
    from workbench.atomic import is_own_temporary
    from workbench.training.start_checks import RUN_FILES

    ours = {*RUN_FILES, "train.log"}
    return sorted(p.name for p in run_dir.iterdir() if p.name not in ours and not is_own_temporary(p.name))


def _check_demo_run(run_dir: Path) -> None:
    if run_dir.exists() and not run_dir.is_dir():
        raise WorkbenchError(f"{run_dir}: exists and is not a folder; move it or choose another --out")
    if run_dir.is_dir() and (foreign := _foreign_files(run_dir)):
        raise WorkbenchError(
            f"{run_dir}: holds files the demo did not write ({', '.join(foreign[:5])}); move them, or "
            "choose another --out; nothing was changed"
        )


def _remove_demo_run(run_dir: Path) -> None:
    """Delete an earlier demo run: only the files the demo and the trainer write (checked)."""
    _check_demo_run(run_dir)
    shutil.rmtree(run_dir)


def train_variants(
    cfg: DemoConfig,
    data: Path,
    runs: Path,
    recordings: Path,
    tag: str,
    variants: tuple[str, ...],
    *,
    resume: bool = False,
    deadline: float | None = None,
) -> dict[str, int]:
    """Train each variant into RUNS/VARIANT with seed `cfg.seed`, recorded to
    RECORDINGS/TAG-VARIANT-train.rrd (:func:`train_runs`: `resume`, `deadline` and the answer,
    each variant's step)."""
    jobs = [TrainRun(v, v, runs / v, cfg.seed, recordings / f"{tag}-{v}-train.rrd") for v in variants]
    return train_runs(cfg, data, jobs, resume=resume, deadline=deadline)


def world_stages(cfg: DemoConfig, data: Path, variants: tuple[str, ...]) -> list[tuple[str, str, list[str]]]:
    """(name, what it does, `sfmwb` arguments) of the steps that make the data the variants train
    on: the synthetic world (seed `cfg.seed`, replacing DATA), its five-point cache, and the DIS
    flow cache where a variant needs it."""
    from workbench.training.config import PRESETS

    synth = [
        "synth",
        str(data),
        "--scenes",
        str(cfg.scenes),
        "--val-scenes",
        str(cfg.val_scenes),
        "--frames",
        str(cfg.frames),
        "--height",
        str(cfg.height),
        "--width",
        str(cfg.width),
        "--moving",
        str(cfg.moving),
        "--seed",
        str(cfg.seed),
        "--overwrite",
    ]
    stages = [
        ("synth", f"synthetic world with moving objects -> {data}", synth),
        (
            "essential",
            "five-point step (SIFT + RANSAC) for every snippet pair",
            ["essential", str(data), "--workers", "2"],
        ),
    ]
    if any(PRESETS[v].variant_spec.needs_flow for v in variants):
        stages.append(
            (
                "flow",
                "DIS optical flow for every snippet pair (ours-flow's evidence)",
                ["flow", str(data), "--no-progress"],
            )
        )
    return stages


def _timed(timings: dict[str, float] | None, name: str, argv: list[str]) -> None:
    t0 = time.perf_counter()
    run_sfmwb(argv)
    if timings is not None:
        timings[name] = round(time.perf_counter() - t0, 1)


def report_paths(reports: Path, name: str) -> tuple[Path, Path]:
    """The depth and pose reports of :func:`evaluate_run`: REPORTS/NAME-depth.json, NAME-pose.json."""
    return reports / f"{name}-depth.json", reports / f"{name}-pose.json"


def results_entry(ckpt: Path, depth_json: Path, pose_json: Path) -> dict:
    """A run's entry in results["variants"] (what :func:`results_table` shows) from its reports."""
    depth_report = _read_json(depth_json)
    pose_report = _read_json(pose_json)
    return {
        "checkpoint": str(ckpt),
        "depth": {k: depth_report.get(k) for k in DEPTH_KEYS + ("n_images",)},
        "pose": {k: pose_report.get(k) for k in POSE_KEYS + ("n_snippets",)},
        "moving_auc": _moving_auc(depth_report, "epipolar_weight"),
        "moving_auc_explainability": _moving_auc(depth_report, "explainability_inverted"),
    }


def evaluate_run(
    data: Path,
    ckpt: Path,
    reports: Path,
    name: str,
    eval_rrd: Path | None = None,
    timings: dict[str, float] | None = None,
) -> dict:
    """Score `ckpt` on the held-out (val) scenes of `data`: `sfmwb eval depth --moving
    --pointclouds` (recorded to `eval_rrd` unless None) and `sfmwb eval pose --five-point`, CPU,
    reports at :func:`report_paths`. Returns :func:`results_entry`; `timings` gets
    eval_depth_NAME and eval_pose_NAME (seconds)."""
    depth_json, pose_json = report_paths(reports, name)
    record = [] if eval_rrd is None else ["--record", str(eval_rrd)]
    held_out = ["--data", str(data), "--split", "val", "--checkpoint", str(ckpt)]
    depth = [*held_out, "--moving", "--pointclouds", "--json", str(depth_json), *record, "--device", "cpu"]
    pose = [*held_out, "--five-point", "--json", str(pose_json), "--device", "cpu"]
    _timed(timings, f"eval_depth_{name}", ["eval", "depth", *depth])
    _timed(timings, f"eval_pose_{name}", ["eval", "pose", *pose])
    return results_entry(ckpt, depth_json, pose_json)


def run_demo(
    cfg: DemoConfig, out: Path, recordings: Path, tag: str = "demo", variants: tuple[str, ...] = DEMO_VARIANTS
) -> dict:
    """Run the demo for `variants` (same data, schedule and seed for each); returns the results
    dict also written to `out/results.json`."""
    t_start = time.perf_counter()
    out = Path(out)
    recordings = Path(recordings)
    recordings.mkdir(parents=True, exist_ok=True)
    data = out / "data"
    runs = out / "runs"
    reports = out / "reports"
    reports.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    labels = {"synth": "1/4", "essential": "2/4", "flow": "2b/4"}
    for name, what, argv in world_stages(cfg, data, variants):
        print(f"[demo] {labels[name]} {what}", flush=True)
        _timed(timings, name, argv)

    results: dict = {
        "config": dataclasses.asdict(cfg),
        "variants": {},
        "recordings": {},
        "timings_s": timings,
    }
    print(
        f"[demo] 3/4 training {', '.join(variants)} side by side ({cfg.steps} steps each, "
        f"{_threads_each(len(variants))} torch thread(s) each), recorded to {recordings}",
        flush=True,
    )
    t0 = time.perf_counter()
    train_variants(cfg, data, runs, recordings, tag, variants)
    timings["train"] = round(time.perf_counter() - t0, 1)
    for variant in variants:
        run_dir = runs / variant
        train_rrd = recordings / f"{tag}-{variant}-train.rrd"
        ckpt = run_dir / "last.pt"
        print(f"[demo] 4/4 evaluating {variant} on the held-out scenes", flush=True)
        eval_rrd = recordings / f"{tag}-{variant}-eval.rrd"
        results["variants"][variant] = evaluate_run(data, ckpt, reports, variant, eval_rrd, timings)
        results["recordings"][variant] = {"train": str(train_rrd), "eval": str(eval_rrd)}

    from workbench.data.folders import list_scenes
    from workbench.training.heldout import constant_depth_score

    results["constant_depth_abs_rel"] = constant_depth_score(list_scenes(data, "val"))
    results["total_s"] = round(time.perf_counter() - t_start, 1)
    atomic_write_json(out / "results.json", results)
    print("\n[demo] results on the held-out synthetic scenes (depth median-scaled, 80 m cap):")
    print(results_table(results))
    best = min(variants, key=lambda v: results["variants"][v]["depth"].get("abs_rel") or math.inf)
    print(
        f"[demo] best held-out abs rel: {best} {_fmt(results['variants'][best]['depth'].get('abs_rel'))}, "
        f"against {results['constant_depth_abs_rel']:.4f} for a constant depth (the score of a model "
        "that has learned nothing)"
    )
    models = " ".join(f"--model {v}={runs / v / 'last.pt'}" for v in variants)
    # the held-out frames show the metrics the evaluation measured
    models += "".join(f" --eval {v}={reports / f'{v}-depth.json'}" for v in variants)
    print(f"\n[demo] done in {results['total_s']:.0f} s; results in {out / 'results.json'}")
    print("[demo] open the training recording in Rerun's web viewer:")
    first = results["recordings"][variants[0]]["train"]
    print(f"    sfmwb view {first}")
    print("[demo] compare the two models in the app:")
    print(f"    sfmwb app --data {data} {models} --recording {first}")
    sys.stdout.flush()
    return results
