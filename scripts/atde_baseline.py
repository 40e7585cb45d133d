"""ATDE against the true baseline of each pair, from `sfmwb eval pose --json` reports (their
``pairs`` and ``by_baseline`` keys), as one PNG.

    .venv/bin/python scripts/atde_baseline.py k07=k07.json kitchen=kitchen.json --out docs/atde_baseline.png

x: the distance the camera truly moved between target and source (metres, log scale); y: the
angle between the estimated and the true translation direction (radians, log scale). Per report
one colour: its pairs as dots (five-point: circles, network: crosses) and the median of each
baseline bin as a line (five-point solid, network dashed, the constant-forward reference that
looks at no image dotted, paler); a series equal to an earlier report's to 1e-3 rad (the same
network evaluated at two image sizes, the references on the same frames) is drawn once. The
horizontal line is the paper's five-point ATDE, 0.0204 rad, a mean over KITTI odometry sequence 09
(method.md section 5): another sequence, a reference and not the same pairs. A report without
``pairs`` / ``by_baseline`` (written before the baseline breakdown, or not a pose report) is
refused with one line naming it, and nothing is written.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from workbench.atomic import figure_png
from workbench.evaluation.report_figures import figure_main, read_named_report

ROOT = Path(__file__).resolve().parents[1]

PAPER_FIVE_POINT_ATDE = 0.0204  # rad, KITTI odometry 09 (method.md section 5, the paper's Table 1)
COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
FLOOR = 1e-4  # an ATDE of 0 has no place on a log axis: drawn at the floor
METHODS = (  # pair key, label, dot marker, median line style
    ("atde_five_point", "five-point", "o", "-"),
    ("atde", "network", "x", "--"),
    ("atde_constant_forward", "constant forward (no image)", None, ":"),
)


def load_report(spec: str) -> tuple[str, dict]:
    """'NAME=PATH' or 'PATH' -> (name, report); ValueError with one line naming the file otherwise."""
    name, p, report = read_named_report(spec)
    if not isinstance(report, dict):
        raise ValueError(f"{p}: not a pose report (a JSON object with pairs and by_baseline)")
    pairs = report.get("pairs")
    bins = report.get("by_baseline", {}).get("bins") if isinstance(report.get("by_baseline"), dict) else None
    if not isinstance(pairs, list) or not isinstance(bins, list):
        raise ValueError(
            f"{p}: no pairs / by_baseline (make it with `sfmwb eval pose --json`; "
            "reports written before the baseline breakdown lack them)"
        )
    if not pairs or not all(isinstance(r, dict) and "baseline_m" in r for r in pairs):
        raise ValueError(f"{p}: its pairs have no baseline_m")
    if not any(r.get(k) is not None for r in pairs for k, *_ in METHODS[:2]):
        raise ValueError(f"{p}: no pair has an ATDE (neither five-point nor network)")
    return name, report


def _same_series(key: str, pts: list, seen: tuple) -> bool:
    """Whether (baseline, ATDE) points equal an earlier series of the same method: the same
    baselines, ATDE within 1e-3 rad (the same network on resized copies of the same frames
    differs by ~1e-4)."""
    seen_key, seen_pts = seen
    if seen_key != key or len(seen_pts) != len(pts):
        return False
    return all(
        abs(b0 - b1) < 1e-6 and abs(a0 - a1) < 1e-3 for (b0, a0), (b1, a1) in zip(pts, seen_pts, strict=True)
    )


def plot(reports: list[tuple[str, dict]]) -> bytes:
    """The PNG (bytes) of ATDE against baseline for the reports."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401 (matplotlib.ticker below)

    fig, ax = plt.subplots(figsize=(9, 7))
    drawn: list = []
    for (name, rep), colour in zip(reports, COLOURS, strict=False):
        pairs = [r for r in rep["pairs"] if r.get("baseline_m") is not None and r["baseline_m"] > 0]
        bins = rep["by_baseline"]["bins"]
        for key, label, marker, style in METHODS:
            pts = [(r["baseline_m"], max(r[key], FLOOR)) for r in pairs if r.get(key) is not None]
            if not pts or any(_same_series(key, pts, seen) for seen in drawn):
                continue  # nothing, or an earlier report's series (same net or references)
            drawn.append((key, pts))
            if marker is not None:
                ax.scatter(
                    *zip(*pts, strict=True), s=9, marker=marker, color=colour, alpha=0.35, linewidths=0.8
                )
            med = [
                (b["motion_median"], b.get(f"{key}_median"))
                for b in bins
                if b.get(f"{key}_median") is not None
            ]
            if med:
                n = sum(b.get(f"n_{key}", 0) for b in bins)
                ax.plot(
                    [m for m, _ in med],
                    [max(v, FLOOR) for _, v in med],
                    style,
                    color=colour,
                    alpha=1.0 if marker is not None else 0.6,
                    marker="s" if marker is not None else None,
                    markersize=4,
                    linewidth=1.6,
                    label=f"{name}: {label}, bin median ({n} pairs)",
                )
    ax.axhline(PAPER_FIVE_POINT_ATDE, color="black", linewidth=1.0, linestyle="-.")
    ax.text(
        0.01,
        PAPER_FIVE_POINT_ATDE * 1.08,
        "paper: five-point ATDE 0.0204 rad, mean over KITTI 09 (another sequence)",
        transform=ax.get_yaxis_transform(),
        ha="left",
        va="bottom",
        fontsize=8,
    )
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    # label the 2s and 5s between the decades too: a plot of one sequence spans about one decade
    ax.xaxis.set_minor_formatter(
        matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}" if f"{v:.0e}"[0] in "25" else "")
    )
    ax.set_yscale("log")
    ax.set_ylim(FLOOR * 0.8, math.pi)
    ax.set_xlabel("true baseline between target and source (m, log)")
    ax.set_ylabel("ATDE: translation direction error (rad, log)")
    ax.set_title("ATDE against baseline (dots: pairs; lines: median per baseline bin)")
    ax.grid(True, which="both", color="0.9", linewidth=0.6)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout()
    return figure_png(fig, dpi=100)


def main(argv: list[str]) -> int:
    return figure_main(
        argv,
        description=__doc__.split("\n\n")[0],
        script="scripts/atde_baseline.py",
        default_out=ROOT / "docs" / "atde_baseline.png",
        max_reports=len(COLOURS),
        load=load_report,
        plot=plot,
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
