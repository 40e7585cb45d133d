"""Which part of the objective decides whether depth is learned: the figure and the table of the
objective study (docs/results.md section 1a), from the run records of its three studies.

The runs themselves are studies (`sfmwb study`, each run an `sfmwb train`), written in
docs/results/objective (SfmLearner-Pytorch's recipe changed one factor at a time towards the
paper's, and the paper's back), docs/results/objective_seeds (sfmlearner-pytorch and ours over
three seeds, with and without flips, beside SfmLearner-Pytorch's own train.py) and
docs/results/objective_world1 (the same on the world of seed 1):

    sfmwb study run docs/results/objective --work WORK/objective
    sfmwb study run docs/results/objective_seeds --work WORK/objective_seeds \\
        --reference-checkout WORK/refs/SfmLearner-Pytorch --reference-python WORK/refs/venv/bin/python
    sfmwb study run docs/results/objective_world1 --work WORK/objective_world1 \\
        --reference-checkout WORK/refs/SfmLearner-Pytorch --reference-python WORK/refs/venv/bin/python
    sfmwb study report docs/results/objective          # each study's own table and curves
    python scripts/objective_study.py --work WORK      # this figure and table

What only this script does: the three-panel figure (--plot, default docs/objective_study.png:
the spt-* runs against sfmlearner-pytorch; ours-paper and the ours-* runs; the two recipes over
seeds as a band, their flip runs and world 1), and the table's last column, the gradient ratio
at initialisation (|d smoothness / d depth net| over |d photometric (+ mask) / d depth net|,
median of 4 batches), which needs each run's folder WORK/STUDY/runs/NAME (its config.json and
data); without --work that column is left out. The ratios are kept in WORK/gradients.json.
The table's "held-out abs rel" is the last point of the run's curve (the trainer's own held-out
score, as section 1a reports it); "eval" is the study's `sfmwb eval depth` of the last.pt.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.scripts import exit_status

STUDIES = ("objective", "objective_seeds", "objective_world1")
SEED_SETS = ("sfmlearner-pytorch", "ours")
"""The run groups of objective_seeds drawn as a mean over seeds with their range."""


def load_runs(results: Path) -> tuple[list[dict], float | None]:
    """The records of the three studies under `results` (those that exist), each with ``study``
    and ``train_args`` (its group's own arguments) added -> (records in each study's order, the
    constant depth's held-out score of the seed-0 world)."""
    from workbench.study.records import finished_runs
    from workbench.study.spec import load_study

    out, constant = [], None
    for name in STUDIES:
        if not (results / name / "study.json").is_file():
            continue
        study = load_study(results / name)
        runs = finished_runs(study)
        for run_name in study.run_names():
            rec = runs.get(run_name)
            if rec is None:
                continue
            own = () if rec["group"] == "reference" else study.run_specs[rec["group"]][1]
            out.append({**rec, "study": name, "train_args": list(own)})
            base = rec.get("baselines") or {}
            if name != "objective_world1" and constant is None:
                constant = base.get("curve_constant_abs_rel", base.get("constant_abs_rel"))
    return out, constant


def gradient_ratio(config: Path, batches: int = 4) -> dict[str, float]:
    """Why a recipe stalls, at initialisation: the norm of the smoothness term's gradient on the
    depth net against the photometric (+ mask) terms', over the first `batches` training batches
    of the run whose config.json is `config` (its seed, networks, data; no augmentation). The
    smoothness gradient is the difference of the gradients with and without the term."""
    import dataclasses

    import torch

    from models.arch import build_networks
    from workbench.data.dataset import SnippetDataset
    from workbench.training.config import TrainConfig
    from workbench.training.step import forward, score
    from workbench.training.trainer import Networks

    try:
        cfg = TrainConfig.from_dict(json.loads(config.read_text()))
    except (OSError, ValueError) as e:
        raise WorkbenchError(f"{config}: not a run's config.json ({e})") from None
    ocfg = cfg.objective_config
    torch.manual_seed(cfg.seed)
    nets = Networks(*build_networks(cfg.arch())).train()
    spec = cfg.variant_spec
    ds = SnippetDataset(
        cfg.data, "train", cfg.height, cfg.width, cfg.length, cfg.stride,
        essential=spec.needs_essential, flow=spec.needs_flow,
    )  # fmt: skip
    loader = torch.utils.data.DataLoader(ds, batch_size=cfg.batch_size, shuffle=False)

    def grad(c, batch) -> torch.Tensor:
        nets.zero_grad(set_to_none=True)
        score(c, forward(nets, batch), batch).total.backward()
        return torch.cat([p.grad.flatten() for p in nets.depth_net.parameters() if p.grad is not None])

    ratios, photo, smooth = [], [], []
    for k, batch in enumerate(loader):
        if k >= batches:
            break
        g_all = grad(ocfg, batch)
        g_photo = grad(dataclasses.replace(ocfg, smooth_weight=0.0), batch)
        photo.append(float(g_photo.norm()))
        smooth.append(float((g_all - g_photo).norm()))
        ratios.append(smooth[-1] / max(photo[-1], 1e-30))

    def med(values: list[float]) -> float:
        return sorted(values)[len(values) // 2]

    return {"grad_ratio_smooth_over_photo": med(ratios), "grad_photo": med(photo), "grad_smooth": med(smooth)}


def add_gradient_ratios(runs: list[dict], work: Path) -> None:
    """Each of our runs' gradient ratio (key ``grad_ratio_smooth_over_photo``), from
    WORK/STUDY/runs/NAME/config.json, cached in WORK/gradients.json by STUDY/NAME."""
    from workbench.atomic import atomic_write_json

    cache_path = work / "gradients.json"
    try:
        cache = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    except ValueError as e:
        raise WorkbenchError(
            f"{cache_path}: not readable as JSON ({e}); remove it to compute again"
        ) from None
    for r in runs:
        key = f"{r['study']}/{r['name']}"
        config = work / r["study"] / "runs" / r["name"] / "config.json"
        if r["group"] == "reference" or (key not in cache and not config.is_file()):
            continue
        if key not in cache:
            cache[key] = gradient_ratio(config)
            atomic_write_json(cache_path, cache)
        r.update(cache[key])


def _last(rec: dict) -> tuple[int, float] | None:
    pts = sorted((int(s), v) for s, v in rec.get("curve") or [])
    return pts[-1] if pts else None


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def table(runs: list[dict]) -> str:
    """Markdown, a row per run: its group's arguments, the curve's last point, the evaluation,
    the applied epipolar weight and residual of the last 100 steps, the gradient ratio."""
    lines = [
        "| study | run | variant | train args | step | held-out abs rel | eval abs rel | eval d<1.25 "
        "| w p50 / p99 | r p99 | smooth/photo gradient at init |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        last = _last(r)
        ws = r.get("weight_stats_last100") or {}
        w = (
            f"{ws['epipolar_weight_p50']:.5f} / {ws['epipolar_weight_p99']:.5f}"
            if ws.get("epipolar_weight_p50") is not None
            else "-"
        )
        res = f"{ws['epipolar_residual_p99']:.2e}" if ws.get("epipolar_residual_p99") is not None else "-"
        g = r.get("grad_ratio_smooth_over_photo")
        lines.append(
            f"| {r['study']} | {r['name']} | {r['variant']} | {' '.join(r['train_args']) or '-'} "
            f"| {last[0] if last else '-'} | {f'{last[1]:.3f}' if last else '-'} "
            f"| {_num(r['depth'].get('abs_rel'))} | {_num(r['depth'].get('a1'))} | {w} | {res} "
            f"| {'-' if g is None else f'{g:.3g}'} |"
        )
    return "\n".join(lines)


def plot(runs: list[dict], path: Path, constant: float | None) -> Path:
    """The three panels (module docstring) -> `path` (PNG, written whole)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from workbench.atomic import atomic_write_bytes, figure_png

    def curve(r: dict) -> tuple[list[int], list[float]]:
        pts = sorted((int(s), v) for s, v in r["curve"])
        return [p[0] for p in pts], [p[1] for p in pts]

    def label(r: dict) -> str:
        last = _last(r)
        return f"{r['name']} ({last[1]:.3f})" if last else r["name"]

    fig, axes = plt.subplots(1, 3, figsize=(19, 5), sharey=True)
    objective = [r for r in runs if r["study"] == "objective"]
    seeds = [r for r in runs if r["study"] == "objective_seeds"]
    reference = [r for r in objective if r["group"] == "sfmlearner-pytorch"]
    panels = (
        (
            axes[0],
            [r for r in objective if r["group"].startswith("spt-")],
            "from sfmlearner-pytorch, one factor at a time",
        ),
        (
            axes[1],
            [r for r in objective if r["group"].startswith("ours-")]
            + [r for r in seeds if r["group"] == "ours" and r["seed"] != 0],
            "from ours-paper (the paper as written), one factor at a time; ours = ours-bnoff",
        ),
    )
    for ax, members, title in panels:
        for r in reference:
            ax.plot(*curve(r), "k-", linewidth=2, label=label(r))
        for r in members:
            ax.plot(*curve(r), "-", linewidth=1, label=label(r))
        ax.set_title(title, fontsize=9)
    for group, colour in zip(SEED_SETS, ("black", "tab:red"), strict=True):
        curves = [dict((int(s), v) for s, v in r["curve"]) for r in seeds if r["group"] == group]
        steps = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
        if not steps:
            continue
        vals = np.array([[c[s] for s in steps] for c in curves])
        axes[2].plot(
            steps, vals.mean(0), color=colour, linewidth=2, label=f"{group}: mean of {len(curves)} seeds"
        )
        axes[2].fill_between(steps, vals.min(0), vals.max(0), color=colour, alpha=0.15)
    for r in runs:
        flip = r["group"].endswith("-flip")
        world1 = r["study"] == "objective_world1"
        if r["group"] == "reference" or not (flip or world1) or r["study"] == "objective":
            continue
        colour = "black" if r["variant"] == "sfmlearner-pytorch" else "tab:red"
        style = ("-." if flip else "--") if world1 else ":"
        where = ", another world" if world1 else ""
        axes[2].plot(*curve(r), style, color=colour, label=f"{label(r)}{where}, seed {r['seed']}")
    axes[2].set_title(
        "ours vs sfmlearner-pytorch: seeds (band), flips (dotted), world 1 (dashed)", fontsize=9
    )
    for ax in axes:
        if constant is not None:
            ax.axhline(constant, color="grey", linestyle="--", label=f"constant depth ({constant:.3f})")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("held-out abs rel (median-scaled)")
    fig.tight_layout()
    return atomic_write_bytes(path, figure_png(fig, dpi=100))


def _report(results: str, work: Path | None, plot_path: Path) -> None:
    """Print the table of the three studies' runs (with the gradient ratios where `work` is
    given) and draw the figure at `plot_path`; WorkbenchError where there are no records."""
    runs, constant = load_runs(Path(results))
    if not runs:
        raise WorkbenchError(
            f"{results}: no run records of {', '.join(STUDIES)} (sfmwb study run them first)"
        )
    if work is not None:
        add_gradient_ratios(runs, work)
    if constant is not None:
        print(f"constant depth: held-out abs rel {constant:.4f}\n")
    print(table(runs))
    print(f"\nplot: {plot(runs, plot_path, constant)}")


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[1]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--results", default=str(root / "docs" / "results"), help="the folder holding the three studies"
    )
    p.add_argument(
        "--work", default=None, help="the folder holding each study's --work as WORK/STUDY (gradient ratios)"
    )
    p.add_argument("--plot", default=str(root / "docs" / "objective_study.png"), help="the figure to write")
    args = p.parse_args(argv)
    work = None if args.work is None else Path(args.work)
    return exit_status(lambda: _report(args.results, work, Path(args.plot)))


if __name__ == "__main__":
    sys.exit(main())
