"""Which part of the objective decides whether depth is learned? One factor at a time, 1000 steps.

Starts from SfmLearner-Pytorch's recipe (the `sfmlearner-pytorch` preset, which learns) and
changes one factor at a time towards `ours-paper` (the paper's objective and networks); then
changes `ours-paper` one factor at a time back. The run that learned (`ours-bnoff`: the paper's
objective without batch norm) became the `ours` preset; it is repeated over seeds.

Every run is `sfmwb train` itself (the code users run) with
`--objective KEY=VALUE` overrides, validated every 100 steps; the held-out score is the
trainer's own (workbench.training.heldout: median-scaled abs rel on every frame of the
held-out scenes, 0 < gt < 80 m, no crop).

    python scripts/objective_study.py --work WORK/study              # all runs, 2 at a time
    python scripts/objective_study.py --work WORK/study --only spt-s0,ours-paper
    python scripts/objective_study.py --work WORK/study --report-only

Data (made when WORK/data is missing): `sfmwb synth WORK/data --scenes 8 --frames 40 --height 64
--width 208 --seed 0 --val-scenes 2` (6 train + 2 held-out scenes, 80 held-out frames; a
constant depth scores abs rel 0.640) and its five-point cache. Runs go to WORK/runs/NAME
(log NAME.log); a finished run is not repeated, an interrupted one resumes. Writes
WORK/study.json, and the curve plot to --plot (default docs/objective_study.png).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SFMWB = [sys.executable, "-m", "workbench"]


@dataclass(frozen=True)
class Run:
    name: str
    variant: str
    factor: str
    objective: tuple[str, ...] = ()
    extra: tuple[str, ...] = ()
    seed: int = 0
    group: str = "study"
    world: int = 0
    """Seed of the synthetic world (0: WORK/data; k: WORK/data-w<k>, the same generator)."""
    flip: bool = False
    """Random horizontal flips (`sfmwb train --flip`); the runs before the option existed had none."""


def _runs() -> list[Run]:
    spt = "sfmlearner-pytorch"
    runs = [
        Run("spt-s0", spt, "SfmLearner-Pytorch's recipe (reference)", group="reference"),
        Run("ours-paper", "ours-paper", "the paper's objective and networks as written", group="ours"),
        Run("spt-s1", spt, "reference, seed 1", seed=1, group="reference"),
        Run("spt-s2", spt, "reference, seed 2", seed=2, group="reference"),
    ]
    # From sfmlearner-pytorch towards ours, one factor each.
    towards_ours = [
        (
            "spt-smooth-disp",
            "smoothness on disparity (TF, ours) instead of depth",
            ("smooth_target=disparity",),
        ),
        ("spt-edge1", "edge-aware 1st order (ours) instead of 2nd order", ("smoothness=edge_aware",)),
        ("spt-sw0.2", "smoothness weight 0.2 (ours) instead of 0.1", ("smooth_weight=0.2",)),
        ("spt-decay2", "per-scale decay 2 (ours, TF) instead of 2.3", ("smooth_decay=2.0",)),
        ("spt-validmean", "photometric mean over valid pixels (ours)", ("photometric_mean=valid",)),
        ("spt-srcmean", "photometric averaged over sources (old code)", ("source_reduction=mean",)),
        ("spt-norm", "unit-mean disparity (ours)", ("normalize_disp=true",)),
        ("spt-epi", "epipolar weight (ours) instead of the mask", ("weighting=epipolar",)),
    ]
    for name, factor, obj in towards_ours:
        runs.append(Run(name, spt, factor, objective=obj))
    runs.append(Run("spt-bn", spt, "batch norm in both nets (ours)", extra=("--batch-norm", "on")))
    # From ours, one factor each (candidates for the smallest change that makes it learn).
    back = [
        (
            "ours-dmean5",
            "inverse depth normalised to mean 5 (SfMLearner's initial disparity) instead of 1",
            ("normalized_disp_mean=5",),
            (),
        ),
        ("ours-sw0.02", "smoothness weight 0.02 instead of 0.2", ("smooth_weight=0.02",), ()),
        ("ours-bnoff", "no batch norm", (), ("--batch-norm", "off")),
        ("ours-nonorm", "no unit-mean disparity (= epi-only)", ("normalize_disp=false",), ()),
        (
            "ours-sampson",
            "weight exp(Sampson px), normalised to mean 1 per image",
            ("residual=sampson_px", "weight_norm=mean"),
            (),
        ),
    ]
    for name, factor, obj, extra in back:
        runs.append(Run(name, "ours-paper", factor, objective=obj, extra=extra, group="ours"))
    # The smallest change that makes ours learn (batch norm off: the `ours` preset), over seeds,
    # and the weight forms on it. (--batch-norm off is ours' default; spelt out, as it was run.)
    off = ("--batch-norm", "off")
    runs += [
        Run("ours-bnoff-s1", "ours", "no batch norm, seed 1", extra=off, seed=1, group="fixed"),
        Run("ours-bnoff-s2", "ours", "no batch norm, seed 2", extra=off, seed=2, group="fixed"),
        Run(
            "ours-bnoff-sampson",
            "ours",
            "no batch norm; weight exp(Sampson px), normalised to mean 1 per image",
            objective=("residual=sampson_px", "weight_norm=mean"),
            extra=off,
            group="fixed",
        ),
    ]
    # The comparison on a world of another seed (same generator and sizes).
    runs += [
        Run("w1-spt", spt, "world seed 1: sfmlearner-pytorch", world=1, group="world1"),
        Run("w1-ours", "ours", "world seed 1: ours", world=1, group="world1"),
    ]
    # SfmLearner-Pytorch also mirrors half its training snippets; our trainer did not until then.
    for seed in range(3):
        runs += [
            Run(f"spt-flip-s{seed}", spt, f"with flips, seed {seed}", seed=seed, group="flip", flip=True),
            Run(f"ours-flip-s{seed}", "ours", f"with flips, seed {seed}", seed=seed, group="flip", flip=True),
        ]
    runs += [
        Run("w1-spt-flip", spt, "world seed 1, with flips", world=1, group="world1", flip=True),
        Run("w1-ours-flip", "ours", "world seed 1, with flips", world=1, group="world1", flip=True),
    ]
    return runs


RUNS = _runs()


def data_dir(work: Path, world: int) -> Path:
    return work / ("data" if world == 0 else f"data-w{world}")


def _ensure_data(data: Path, world: int = 0) -> None:
    if not (data / "train.txt").is_file():
        cmd = [*SFMWB, "synth", str(data), "--scenes", "8", "--frames", "40", "--height", "64"]
        cmd += ["--width", "208", "--seed", str(world), "--val-scenes", "2"]
        subprocess.run(cmd, check=True, cwd=ROOT)
    subprocess.run([*SFMWB, "essential", str(data)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)


def _read_metrics(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # a line cut by a kill
    return rows


def _finished(run_dir: Path, steps: int) -> bool:
    return any(
        r.get("event") == "validation_detail" and r.get("step") == steps and "depth_abs_rel" in r
        for r in _read_metrics(run_dir)
    )


def _train(run: Run, data: Path, work: Path, steps: int) -> None:
    run_dir = work / "runs" / run.name
    if _finished(run_dir, steps):
        return
    cmd = [*SFMWB, "train", str(data), "--out", str(run_dir), "--variant", run.variant]
    cmd += ["--steps", str(steps), "--height", "64", "--width", "208", "--batch-size", "4"]
    cmd += ["--val-every", "100", "--checkpoint-every", str(steps), "--val-depth-frames", "100000"]
    cmd += ["--workers", "0", "--seed", str(run.seed), "--no-progress", *run.extra]
    cmd.append("--flip" if run.flip else "--no-flip")
    for item in run.objective:
        cmd += ["--objective", item]
    if (run_dir / "last.pt").is_file():
        cmd.append("--resume")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # two 1-thread runs beat one 2-thread run here
    t0 = time.time()
    with open(work / "runs" / f"{run.name}.log", "a") as log:
        log.write("command: " + shlex.join(cmd) + "\n")
        log.flush()
        rc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT).returncode
    print(f"{run.name}: exit {rc} after {(time.time() - t0) / 60:.1f} min", flush=True)


def summarise(run: Run, work: Path, steps: int) -> dict | None:
    rows = _read_metrics(work / "runs" / run.name)
    curve = sorted(
        {
            r["step"]: r for r in rows if r.get("event") == "validation_detail" and "depth_abs_rel" in r
        }.values(),
        key=lambda r: r["step"],
    )
    if not curve:
        return None
    last = curve[-1]
    tail = [r for r in rows if r.get("event") == "step" and r["step"] > steps - 100]

    def med(key):
        vals = sorted(r[key] for r in tail if isinstance(r.get(key), (int, float)))
        return vals[len(vals) // 2] if vals else None

    return {
        "name": run.name,
        "variant": run.variant,
        "factor": run.factor,
        "objective": list(run.objective),
        "extra": list(run.extra),
        "seed": run.seed,
        "group": run.group,
        "world": run.world,
        "flip": run.flip,
        "step": last["step"],
        "abs_rel": last["depth_abs_rel"],
        "a1": last["depth_a1"],
        "disp_min": last.get("depth_disp_min"),
        "disp_max": last.get("depth_disp_max"),
        "images": last.get("depth_images"),
        "curve": [[r["step"], r["depth_abs_rel"]] for r in curve],
        "weight_stats_last100": {
            k: med(k)
            for k in (
                "epipolar_weight_p50",
                "epipolar_weight_p99",
                "epipolar_weight_max",
                "epipolar_residual_p50",
                "epipolar_residual_p99",
            )
        },
    }


def gradient_ratio(run: Run, data: Path, batches: int = 4) -> dict[str, float]:
    """Why a recipe stalls, at initialisation: the norm of the smoothness term's gradient on the
    depth net against the photometric (+ mask) terms', over the first `batches` training batches
    (the trainer's seed, initialisation and data; no augmentation). The smoothness gradient is
    the difference of the gradients with and without the term."""
    import dataclasses

    import torch

    sys.path.insert(0, str(ROOT))
    from losses.objective import objective_of_tensors
    from models.arch import build_networks
    from workbench.data.dataset import SnippetDataset
    from workbench.geometry import pose_vec_to_mat
    from workbench.training.config import TrainConfig, parse_override
    from workbench.training.trainer import Networks

    extra = dict(zip(run.extra[::2], run.extra[1::2], strict=True))
    # the run's --variant, --objective items and options, as `sfmwb train` reads them
    cfg = TrainConfig.preset(
        run.variant,
        height=64,
        width=208,
        seed=run.seed,
        objective=dict(parse_override(item) for item in run.objective),
        batch_norm=extra.get("--batch-norm", "auto"),
    )
    ocfg = cfg.objective_config
    torch.manual_seed(cfg.seed)
    arch = cfg.arch()
    nets = Networks(*build_networks(arch)).train()
    ds = SnippetDataset(data, "train", 64, 208, augment=False, essential=True)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)

    def grad(c, batch) -> torch.Tensor:
        nets.zero_grad(set_to_none=True)
        disps, pose_vec, masks = nets(batch["tgt_img"], batch["src_imgs"])
        args = (batch["tgt_img"], batch["src_imgs"], disps, pose_vec_to_mat(pose_vec), batch["K"])
        objective_of_tensors(c, *args, batch["E_ts"], batch["E_valid"], masks).total.backward()
        return torch.cat([p.grad.flatten() for p in nets.depth_net.parameters() if p.grad is not None])

    ratios, photo_norms, smooth_norms = [], [], []
    for k, batch in enumerate(loader):
        if k >= batches:
            break
        g_all = grad(ocfg, batch)
        g_photo = grad(dataclasses.replace(ocfg, smooth_weight=0.0), batch)
        g_smooth = g_all - g_photo
        photo_norms.append(float(g_photo.norm()))
        smooth_norms.append(float(g_smooth.norm()))
        ratios.append(smooth_norms[-1] / max(photo_norms[-1], 1e-30))
    ratios.sort()
    return {
        "grad_ratio_smooth_over_photo": ratios[len(ratios) // 2],
        "grad_photo": sorted(photo_norms)[len(photo_norms) // 2],
        "grad_smooth": sorted(smooth_norms)[len(smooth_norms) // 2],
    }


SEED_SETS = {
    "sfmlearner-pytorch": ("spt-s0", "spt-s1", "spt-s2"),
    "ours": ("ours-bnoff", "ours-bnoff-s1", "ours-bnoff-s2"),
}


def plot(results: list[dict], path: Path, constant: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(19, 5), sharey=True)
    for ax, groups, title in (
        (axes[0], ("reference", "study"), "from sfmlearner-pytorch, one factor at a time"),
        (
            axes[1],
            ("reference", "ours", "fixed"),
            "from ours-paper (the paper as written), one factor at a time",
        ),
    ):
        for r in results:
            if r["group"] not in groups or (r["group"] == "reference" and r["seed"] != 0):
                continue
            xs, ys = zip(*r["curve"], strict=True)
            style = "k-" if r["group"] == "reference" else "-"
            ax.plot(
                xs, ys, style, label=f"{r['name']} ({r['abs_rel']:.3f})", linewidth=2 if style == "k-" else 1
            )
        ax.set_title(title)
    by_name = {r["name"]: r for r in results}
    for (label, names), colour in zip(SEED_SETS.items(), ("black", "tab:red"), strict=True):
        curves = [dict(map(tuple, by_name[n]["curve"])) for n in names if n in by_name]
        steps = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
        if not steps:
            continue
        vals = np.array([[c[s] for s in steps] for c in curves])
        axes[2].plot(
            steps, vals.mean(0), color=colour, linewidth=2, label=f"{label}: mean of {len(curves)} seeds"
        )
        axes[2].fill_between(steps, vals.min(0), vals.max(0), color=colour, alpha=0.15)
    for r in results:
        if r["group"] in ("world1", "flip"):
            xs, ys = zip(*r["curve"], strict=True)
            colour = "black" if r["variant"] == "sfmlearner-pytorch" else "tab:red"
            style = ("-." if r["flip"] else "--") if r["group"] == "world1" else ":"
            where = ", another world" if r["group"] == "world1" else ""
            axes[2].plot(xs, ys, style, color=colour, label=f"{r['name']}{where} ({r['abs_rel']:.3f})")
    axes[2].set_title("ours vs sfmlearner-pytorch: seeds (band), flips (dotted), world 1 (dashed)")
    for ax in axes:
        ax.axhline(constant, color="grey", linestyle="--", label=f"constant depth ({constant:.3f})")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("held-out abs rel (median-scaled)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def constant_depth_score(data: Path) -> float:
    sys.path.insert(0, str(ROOT))
    from workbench.data.folders import list_scenes
    from workbench.training import heldout

    return heldout.constant_depth_score(list_scenes(data, "val"))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", required=True, help="folder for data, runs and study.json")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (each one torch thread)")
    p.add_argument("--only", default="", help="comma-separated run names, run in that order (default: all)")
    p.add_argument("--report-only", action="store_true", help="print the table of finished runs")
    p.add_argument("--plot", default=str(ROOT / "docs" / "objective_study.png"))
    args = p.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]), flush=True)
    work = Path(args.work)
    data = work / "data"
    by_name = {r.name: r for r in RUNS}
    wanted = [n for n in args.only.split(",") if n] if args.only else list(by_name)
    unknown = [n for n in wanted if n not in by_name]
    if unknown:
        p.error(f"unknown run(s) {unknown}; known: {', '.join(by_name)}")
    chosen = [by_name[n] for n in wanted]  # in the order given
    if not args.report_only:
        for world in sorted({r.world for r in chosen}):
            _ensure_data(data_dir(work, world), world)
        (work / "runs").mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(lambda r: _train(r, data_dir(work, r.world), work, args.steps), chosen))
    results = [s for s in (summarise(r, work, args.steps) for r in RUNS) if s is not None]
    cache = work / "gradients.json"
    grads = json.loads(cache.read_text()) if cache.is_file() else {}
    for r in results:
        if r["name"] not in grads:
            run = next(x for x in RUNS if x.name == r["name"])
            grads[r["name"]] = gradient_ratio(run, data_dir(work, run.world))
            cache.write_text(json.dumps(grads, indent=1))
        r.update(grads[r["name"]])
    constant = constant_depth_score(data)
    for world in sorted({r["world"] for r in results} - {0}):
        print(f"constant depth on world {world}: abs rel {constant_depth_score(data_dir(work, world)):.4f}")
    (work / "study.json").write_text(json.dumps({"constant_abs_rel": constant, "runs": results}, indent=1))
    print(f"\nconstant depth: abs rel {constant:.4f}\n")
    print(
        "| run | variant | factor changed | step | abs rel | d<1.25 | disp range | w p50 / p99 | r p99 "
        "| smooth/photo gradient at init |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        ws = r["weight_stats_last100"]
        wtxt = (
            f"{ws['epipolar_weight_p50']:.5f} / {ws['epipolar_weight_p99']:.5f}"
            if ws["epipolar_weight_p50"] is not None
            else "-"
        )
        rtxt = f"{ws['epipolar_residual_p99']:.2e}" if ws["epipolar_residual_p99"] is not None else "-"
        print(
            f"| {r['name']} | {r['variant']} | {r['factor']} | {r['step']} | {r['abs_rel']:.3f} | "
            f"{r['a1']:.3f} | {r['disp_min']:.2f}-{r['disp_max']:.2f} | {wtxt} | {rtxt} | "
            f"{r['grad_ratio_smooth_over_photo']:.3g} |"
        )
    if results:
        plot(results, Path(args.plot), constant)
        print(f"\nplot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
