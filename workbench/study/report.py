"""report.md and curves.png of a study, from its committed run records alone (STUDY/runs/*.json).

The table gives, per run group (and the reference), the mean over its finished seeds and their
range: abs rel and d<1.25 of the study's depth evaluation, each depth column's abs rel, the
snippet ATE, the mean of the last held-out curve points, the applied epipolar weight and residual
of the last 100 steps, steps and wall time; then the baseline rows (constant depth, the untrained
network, the predictions rows). The curves: held-out abs rel against step, the mean over seeds
(line) and each seed (faint).
"""

from __future__ import annotations

import math
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.records import finished_runs
from workbench.study.spec import REFERENCE, Study, load_study, split_name

__all__ = ["LAST_VALIDATIONS", "last_validations_mean", "report_table", "write_curves", "write_report"]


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
        # ten colours: past ten groups the line and marker tell apart two groups of one colour
        marker, line = (("o", "-"), ("s", "--"), ("^", ":"))[(k // 10) % 3]
        curves = [dict((int(s), v) for s, v in r["curve"]) for r in recs]
        for c in curves:
            pts = sorted(c.items())
            ax.plot([p[0] for p in pts], [p[1] for p in pts], line, color=colour, alpha=0.25, linewidth=0.8)
        common = sorted(set.intersection(*(set(c) for c in curves)))
        mean = [sum(c[s] for c in curves) / len(curves) for s in common]
        label = ("SfmLearner-Pytorch" if g == REFERENCE else g) + (f" ({mean[-1]:.3f})" if mean else "")
        ax.plot(common, mean, marker + line, color=colour, markersize=2, label=label)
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
    from workbench.atomic import atomic_write_bytes, figure_png

    return atomic_write_bytes(study.folder / "curves.png", figure_png(fig, dpi=110))


def write_report(folder: str | Path) -> tuple[Study, str, list[str]]:
    """STUDY/report.md and STUDY/curves.png from the run records -> (the study, the table, the
    runs not yet recorded). WorkbenchError when no run is recorded yet."""
    from workbench.atomic import atomic_write_text

    study = load_study(folder)
    runs = finished_runs(study)
    if not runs:
        raise WorkbenchError(f"{study.runs_dir}: no finished runs yet (sfmwb study run first)")
    table = report_table(study, runs)
    missing = [n for n in study.run_names() if n not in runs]
    text = (
        f"# {study.name}\n\n{study.description}\n\n{table}\n\n"
        + (WALL_NOTE + "\n\n" if study.reference_seeds else "")
        + (f"Not yet run: {', '.join(missing)}.\n\n" if missing else "")
        + "![held-out curves](curves.png)\n\n"
        + f"Built by `sfmwb study report {_shown(study.folder)}` from {len(runs)} run records.\n"
    )
    write_curves(study, runs)
    atomic_write_text(study.folder / "report.md", text)
    return study, table, missing


WALL_NOTE = (
    "wall: for our runs, the training with its validations and the evaluation; for the reference, "
    "its train.py alone (its curve and evaluation are scored after it ends)."
)


def _shown(folder: Path) -> str:
    """The study folder as the committed report names it: relative to the working folder when
    inside it (docs/results/NAME from the checkout), else its name: never this machine's path."""
    import os

    absolute = Path(folder).absolute()
    here = Path.cwd()
    return os.path.relpath(absolute, here) if absolute.is_relative_to(here) else f"STUDY ({absolute.name})"
