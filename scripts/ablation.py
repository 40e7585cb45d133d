"""The ablation on the synthetic world with moving objects, in parts: every preset (method.md's
five variants, ours-paper, sfmlearner-pytorch, ours-flow) unless --variants says otherwise, each
trained with every --seeds seed, then scored on the held-out (val) scenes.

    .venv/bin/python scripts/ablation.py --out ablation-out --budget-min 50   # again until done
    .venv/bin/python scripts/ablation.py --out ablation-out --report-only

Same and not the same. The world is generated once, with --data-seed, into OUT/data (scenes,
frames, five-point and flow caches, the held-out scenes) and every run trains on it with the same
schedule. The training seed (--seeds) sets the initial weights, the data order (ResumableSampler:
each epoch's permutation of the training snippets is a function of (seed, epoch)) and the
augmentation (scale, crop and flip of a snippet: a function of (seed, epoch, snippet)). So under
one seed every variant sees the same snippets in the same order, augmented alike (and variants
with the same networks start from the same weights); two seeds differ in order, augmentation and
initial weights, never in the data.

Parts. A call works for at most --budget-min minutes (counted from its start): at the deadline
the running trainings are stopped and neither a waiting training nor an evaluation is started
(one under way finishes; making the world, the first call's job, is not cut). The next call with
the same OUT continues each run from its RUN/last.pt (`sfmwb train --resume`: exact, the
checkpoint holds Adam's state, the data position and every RNG; tests/test_ablation.py checks a
run trained in parts against one trained at once, bit for bit), losing the steps since its last
checkpoint (--checkpoint-every). Every run trains with the same number of torch threads in every
part. The first call stores its settings in OUT/ablation.json; a later call with other settings
is refused (exit 2). Once every run has reached --steps, each is evaluated once (the demo's `eval
depth --moving --pointclouds` and `eval pose --five-point`, reports in OUT/seed-S/reports), and
the script writes OUT/results.json, prints the table (per variant the mean over the seeds and
each seed's value, beside the constant-depth reference) and draws OUT/curves.png (held-out abs
rel against step, from each RUN/metrics.jsonl). Each call prints every run's step and, while any
is short of --steps, the command that continues.

Layout: OUT/ablation.json (settings), OUT/data, OUT/seed-S/runs/VARIANT, OUT/seed-S/reports,
OUT/results.json, OUT/curves.png. A run's last.pt is ~400 MB and its best.pt ~130 MB: the
default 8 variants x 2 seeds keep ~8.5 GB.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from pathlib import Path

from workbench.atomic import atomic_write_bytes, atomic_write_json, figure_png
from workbench.demo import (
    PRESETS,
    DemoConfig,
    TrainRun,
    evaluate_run,
    report_paths,
    results_entry,
    results_table,
    run_sfmwb,
    train_runs,
    world_stages,
)
from workbench.errors import WorkbenchError
from workbench.training.config import VARIANT_NAMES

ALL_VARIANTS = VARIANT_NAMES
SETTINGS_FILE = "ablation.json"
SETTINGS_FORMAT = "sfmwb-ablation"
# the settings a later call must repeat (the options of the same names)
SETTINGS = (
    "steps",
    "variants",
    "seeds",
    "data_seed",
    "scenes",
    "val_scenes",
    "frames",
    "height",
    "width",
    "moving",
    "batch_size",
    "val_every",
    "checkpoint_every",
    "precision",
)


@dataclasses.dataclass(frozen=True)
class Run:
    """One training of the ablation: `variant` under training seed `seed`."""

    variant: str
    seed: int
    out: Path

    @property
    def name(self) -> str:
        return f"seed-{self.seed}/{self.variant}"

    @property
    def run_dir(self) -> Path:
        return self.out / f"seed-{self.seed}" / "runs" / self.variant

    @property
    def reports(self) -> Path:
        return self.out / f"seed-{self.seed}" / "reports"


def _parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise WorkbenchError(f"--seeds {text!r}: give distinct integers >= 0, e.g. 0,1")
    return sorted(seeds)


def settings_from_args(args: argparse.Namespace) -> dict:
    """The call's settings (SETTINGS), checked; variants in the presets' order, seeds sorted."""
    from workbench.data.sizes import check_image_size

    if len(set(args.variants)) != len(args.variants):
        raise WorkbenchError(f"--variants {' '.join(args.variants)}: a variant is named twice")
    for name in ("steps", "scenes", "frames", "batch_size", "val_every", "checkpoint_every"):
        if getattr(args, name) < 1:
            raise WorkbenchError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if not 1 <= args.val_scenes < args.scenes:
        raise WorkbenchError(f"--val-scenes must be 1 .. --scenes - 1, got {args.val_scenes}")
    if args.budget_min is not None and args.budget_min < 0:
        raise WorkbenchError(f"--budget-min must be >= 0, got {args.budget_min}")
    check_image_size(args.height, args.width, "ablation --height/--width")
    settings = {name: getattr(args, name) for name in SETTINGS}
    settings["variants"] = [v for v in ALL_VARIANTS if v in args.variants]
    settings["seeds"] = _parse_seeds(args.seeds)
    if settings["precision"] == "auto":  # resolved once, so that every part trains alike
        settings["precision"] = _native_precision()
    return settings


def _native_precision() -> str:
    """What `sfmwb train --precision auto` picks on this machine's training device."""
    import torch

    from workbench.training.config import bf16_is_native

    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return "bf16" if bf16_is_native(device) else "fp32"


def demo_config(settings: dict) -> DemoConfig:
    return dataclasses.replace(
        PRESETS["full"],
        steps=settings["steps"],
        scenes=settings["scenes"],
        val_scenes=settings["val_scenes"],
        frames=settings["frames"],
        height=settings["height"],
        width=settings["width"],
        moving=settings["moving"],
        batch_size=settings["batch_size"],
        val_every=settings["val_every"],
        checkpoint_every=settings["checkpoint_every"],
        precision=settings["precision"],
        seed=settings["data_seed"],
    )


def runs_of(out: Path, settings: dict) -> list[Run]:
    """Seed by seed, so that the first seed's results are complete first."""
    return [Run(v, s, out) for s in settings["seeds"] for v in settings["variants"]]


def _read_state(path: Path) -> dict:
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise WorkbenchError(
            f"{path}: unreadable ({type(e).__name__}); remove it or choose another --out"
        ) from None
    if not isinstance(state, dict) or state.get("format") != SETTINGS_FORMAT or "settings" not in state:
        raise WorkbenchError(f"{path}: not an ablation settings file; choose another --out")
    return state


def open_out(out: Path, settings: dict) -> dict:
    """OUT's state ({"format", "settings", "data_ready"}): the stored one when its settings are
    these, a new one (written atomically) for a new OUT; WorkbenchError, with nothing written,
    for other settings or a folder this script did not make."""
    path = out / SETTINGS_FILE
    if path.is_file():
        state = _read_state(path)
        stored = state["settings"]
        diff = [
            f"{k} {stored.get(k)!r} there, {settings[k]!r} now"
            for k in SETTINGS
            if stored.get(k) != settings[k]
        ]
        if diff:
            raise WorkbenchError(
                f"{path}: OUT holds an ablation with other settings ({'; '.join(diff)}); repeat its "
                "settings to continue it, or choose another --out; nothing was changed"
            )
        return state
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise WorkbenchError(
            f"{path}: missing, and {out} is not empty (not an OUT of this script); choose another --out"
        )
    state = {"format": SETTINGS_FORMAT, "version": 1, "settings": settings, "data_ready": False}
    atomic_write_json(path, state)
    return state


def continue_command(out: Path, settings: dict, budget_min: float | None) -> str:
    """The call that continues this ablation: every setting spelled out, absolute paths."""
    argv = [sys.executable, str(Path(__file__).resolve()), "--out", str(out.resolve())]
    for k in SETTINGS:
        v = settings[k]
        flag = "--" + k.replace("_", "-")
        if k == "variants":
            argv += [flag, *v]
        elif k == "seeds":
            argv += [flag, ",".join(str(s) for s in v)]
        else:
            argv += [flag, str(v)]
    if budget_min is not None:
        argv += ["--budget-min", f"{budget_min:g}"]
    return shlex.join(argv)


def _mean(values: list) -> float | None:
    finite = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return sum(finite) / len(finite) if len(finite) == len(values) and finite else None


def mean_entry(entries: list[dict]) -> dict:
    """The mean over seeds of each number results_table shows (None where a seed lacks it)."""
    return {
        "depth": {k: _mean([e["depth"].get(k) for e in entries]) for k in entries[0]["depth"]},
        "pose": {k: _mean([e["pose"].get(k) for e in entries]) for k in entries[0]["pose"]},
        "moving_auc": _mean([e.get("moving_auc") for e in entries]),
        "moving_auc_explainability": _mean([e.get("moving_auc_explainability") for e in entries]),
    }


def ablation_table(results: dict) -> str:
    """results_table with, per variant, a row for the mean over the seeds and one per seed."""
    rows = {}
    for variant, r in results["variants"].items():
        rows[f"{variant}: mean of {len(r['seeds'])} seeds"] = r["mean"]
        for seed, entry in r["seeds"].items():
            rows[f"{variant}: seed {seed}"] = entry
    return results_table({"variants": rows})


def print_report(results: dict) -> None:
    s = results["settings"]
    print(
        f"\n[ablation] held-out synthetic scenes (depth median-scaled, 80 m cap), {s['steps']} steps, "
        f"seeds {', '.join(map(str, s['seeds']))}:"
    )
    print(ablation_table(results))
    print(
        f"\nconstant depth (the score of a model that has learned nothing): abs rel "
        f"{results['constant_depth_abs_rel']:.4f}"
    )


def write_curves(out: Path, results: dict) -> Path:
    """OUT/curves.png: held-out abs rel against step per variant, the mean over the seeds as a
    line (at the steps every seed validated), each seed faint, and the constant-depth level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workbench.evaluation.curves import curve_from_metrics

    s = results["settings"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, variant in enumerate(s["variants"]):
        colour = f"C{k % 10}"
        curves = {}
        for seed in s["seeds"]:
            metrics = Run(variant, seed, out).run_dir / "metrics.jsonl"
            curves[seed] = (
                {step: v for step, v, _ in curve_from_metrics(metrics)} if metrics.is_file() else {}
            )
            points = sorted(curves[seed].items())
            ax.plot([p[0] for p in points], [p[1] for p in points], color=colour, alpha=0.25, linewidth=0.8)
        common = sorted(set.intersection(*(set(c) for c in curves.values())))
        mean = [sum(c[step] for c in curves.values()) / len(curves) for step in common]
        final = f" ({mean[-1]:.3f} at {common[-1]})" if common else ""
        ax.plot(common, mean, "o-", color=colour, markersize=2, label=variant + final)
    constant = results["constant_depth_abs_rel"]
    ax.axhline(constant, color="grey", linestyle="--", label=f"constant depth ({constant:.3f})")
    ax.set_xlabel("step")
    ax.set_ylabel("held-out median-scaled abs rel")
    ax.set_title(
        f"ablation: mean over seeds {', '.join(map(str, s['seeds']))} (line), each seed (faint)", fontsize=9
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return atomic_write_bytes(out / "curves.png", figure_png(fig, dpi=110))


def report_only(out: Path) -> int:
    path = out / "results.json"
    if not path.is_file():
        raise WorkbenchError(
            f"{path}: no results yet (the ablation has not finished: run it without --report-only)"
        )
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{path}: not readable as ablation results ({type(e).__name__})") from None
    if not isinstance(results, dict) or results.get("format") != "sfmwb-ablation-results":
        raise WorkbenchError(f"{path}: not the results of this script (an older ablation's?)")
    print_report(results)
    print(f"\n[ablation] curves: {write_curves(out, results)}")
    return 0


def _fresh_reports(run: Run) -> bool:
    """Both reports are there and newer than the run's last.pt: the run was evaluated."""
    ckpt = run.run_dir / "last.pt"
    paths = report_paths(run.reports, run.variant)
    return all(p.is_file() and p.stat().st_mtime_ns >= ckpt.stat().st_mtime_ns for p in paths)


def ablation(args: argparse.Namespace, argv: list[str], t_start: float) -> int:
    out = Path(args.out)
    settings = settings_from_args(args)
    state = open_out(out, settings)
    print("command: " + shlex.join([sys.executable, sys.argv[0], *argv]), flush=True)
    deadline = None if args.budget_min is None else t_start + 60.0 * args.budget_min
    cfg = demo_config(settings)
    data = out / "data"
    variants = tuple(settings["variants"])
    again = continue_command(out, settings, args.budget_min)

    if not state["data_ready"]:
        for _, what, argv in world_stages(cfg, data, variants):
            print(f"[ablation] {what}", flush=True)
            run_sfmwb(argv)
        state = {**state, "data_ready": True}
        atomic_write_json(out / SETTINGS_FILE, state)

    runs = runs_of(out, settings)
    jobs = [TrainRun(r.name, r.variant, r.run_dir, r.seed) for r in runs]
    print(
        f"[ablation] training {len(jobs)} runs ({len(variants)} variants x seeds "
        f"{', '.join(map(str, settings['seeds']))}) to {settings['steps']} steps"
        + ("" if deadline is None else f", for at most {args.budget_min:g} min from the start of this call"),
        flush=True,
    )
    steps = train_runs(cfg, data, jobs, resume=True, deadline=deadline, prefix="[ablation]")
    width = max(len(r.name) for r in runs)
    print(f"\n[ablation] progress (step reached of {settings['steps']}):")
    for r in runs:
        print(f"    {r.name:<{width}}  {steps[r.name]:>6}" + ("  done" if steps[r.name] >= cfg.steps else ""))
    short = [r for r in runs if steps[r.name] < cfg.steps]
    if short:
        print(f"[ablation] {len(short)} of {len(runs)} runs short of {cfg.steps} steps; continue with:")
        print(f"    {again}", flush=True)
        return 0

    timings: dict[str, float] = {}
    per_run = {}
    for r in runs:
        ckpt = r.run_dir / "last.pt"
        if _fresh_reports(r):
            per_run[r.name] = results_entry(ckpt, *report_paths(r.reports, r.variant))
            continue
        if deadline is not None and time.monotonic() >= deadline:
            left = [x.name for x in runs if x.name not in per_run]
            print(f"[ablation] time budget reached before evaluating {', '.join(left)}; continue with:")
            print(f"    {again}", flush=True)
            return 0
        print(f"[ablation] evaluating {r.name} on the held-out scenes", flush=True)
        r.reports.mkdir(parents=True, exist_ok=True)
        rrd = (
            None
            if args.recordings is None
            else Path(args.recordings) / f"ablation-seed-{r.seed}-{r.variant}-eval.rrd"
        )
        if rrd is not None:
            rrd.parent.mkdir(parents=True, exist_ok=True)
        per_run[r.name] = evaluate_run(data, ckpt, r.reports, r.variant, rrd, timings)

    from workbench.data.folders import list_scenes
    from workbench.training.heldout import constant_depth_score

    results: dict = {"format": "sfmwb-ablation-results", "settings": settings, "variants": {}}
    for variant in variants:
        by_seed = {str(r.seed): per_run[r.name] for r in runs if r.variant == variant}
        results["variants"][variant] = {"mean": mean_entry(list(by_seed.values())), "seeds": by_seed}
    results["constant_depth_abs_rel"] = constant_depth_score(list_scenes(data, "val"))
    results["eval_timings_s"] = timings
    atomic_write_json(out / "results.json", results)
    print_report(results)
    print(f"\n[ablation] results in {out / 'results.json'}; curves: {write_curves(out, results)}")
    return 0


def main(argv: list[str]) -> int:
    t_start = time.monotonic()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", default="ablation-out", help="folder of the whole ablation (reused by later calls)"
    )
    ap.add_argument("--steps", type=int, default=6000, help="training steps of every run")
    ap.add_argument(
        "--variants",
        nargs="+",
        default=list(ALL_VARIANTS),
        choices=ALL_VARIANTS,
        help="default: every preset",
    )
    ap.add_argument("--seeds", default="0,1", help="training seeds, comma-separated (default 0,1)")
    ap.add_argument("--data-seed", type=int, default=0, help="seed of the synthetic world (default 0)")
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--val-scenes", type=int, default=2)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--height", type=int, default=PRESETS["full"].height)
    ap.add_argument("--width", type=int, default=PRESETS["full"].width)
    ap.add_argument("--moving", type=int, default=PRESETS["full"].moving, help="moving objects per scene")
    ap.add_argument("--batch-size", type=int, default=PRESETS["full"].batch_size)
    ap.add_argument(
        "--val-every", type=int, default=200, help="validation (a point of the curves) every N steps"
    )
    ap.add_argument(
        "--checkpoint-every", type=int, default=100, help="last.pt every N steps: what a stopped run can lose"
    )
    ap.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default="fp32",
        help="of every run (default fp32, the trainer's); auto is resolved at the first call (bf16 where "
        "the device has it) and stored",
    )
    ap.add_argument(
        "--budget-min",
        type=float,
        default=None,
        help="stop training (and evaluating) after this many minutes; the next call with the same "
        "OUT resumes (default: no budget)",
    )
    ap.add_argument(
        "--recordings", default=None, help="write the evaluations' Rerun recordings here (default: none)"
    )
    ap.add_argument(
        "--report-only",
        action="store_true",
        help="print the table of OUT/results.json and redraw OUT/curves.png (the other options are ignored)",
    )
    args = ap.parse_args(argv)
    try:
        if args.report_only:
            return report_only(Path(args.out))
        return ablation(args, argv, t_start)
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
