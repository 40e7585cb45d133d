"""ROC curves of the moving-object evidence maps per motion class, from `sfmwb eval depth --moving`
reports (their ``moving.by_class.<class>.<evidence>.roc``), as one PNG.

    .venv/bin/python scripts/moving_roc.py ours=ours.json ours-flow=flow.json --out docs/moving_roc.png

One panel per motion class (across the epipolar lines, along them, with the camera, all movers),
each class's movers against the static pixels; one colour per evidence map (the network warp's
epipolar weight, the flow-epipolar residual, the auto-mask margin, the inverted explainability
mask), one line style per report (the flow residual, which needs no network, drawn once); the
legend gives each curve's pooled AUC (``auc_overall``). A
report without ``moving.by_class`` (no ``epipolar/`` ground truth, or no ``--moving``) is refused
with a message naming it, and nothing is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from workbench.atomic import figure_png
from workbench.evaluation.report_figures import figure_main, read_named_report

ROOT = Path(__file__).resolve().parents[1]

CLASSES = ("across", "along", "with-camera", "all")
TITLES = {
    "across": "across the epipolar lines",
    "along": "along the epipolar lines",
    "with-camera": "moving with the camera",
    "all": "all movers",
}
EVIDENCE = {  # evidence -> (colour, label)
    "epipolar_weight": ("tab:blue", "network warp: epipolar weight"),
    "flow_residual": ("tab:red", "DIS flow: Sampson px to the 5-pt line"),
    "auto_mask": ("tab:green", "auto-mask margin"),
    "explainability_inverted": ("tab:purple", "1 - explainability"),
}
STYLES = ("-", "--", ":", "-.")
NETWORK_FREE = ("flow_residual",)  # evidence that does not depend on the checkpoint


def load_report(spec: str) -> tuple[str, dict]:
    """'NAME=PATH' or 'PATH' -> (name, moving.by_class); ValueError naming the file otherwise."""
    name, p, report = read_named_report(spec)
    by_class = report.get("moving", {}).get("by_class") if isinstance(report, dict) else None
    if not isinstance(by_class, dict):
        raise ValueError(
            f"{p}: no moving.by_class (make it with `sfmwb eval depth --moving --json` "
            "on a world with epipolar/)"
        )
    if not any(
        isinstance(s, dict) and s.get("roc", {}).get("fpr") for c in by_class.values() for s in c.values()
    ):
        raise ValueError(f"{p}: its moving report has no ROC curves (written before they were added?)")
    return name, by_class


def plot(reports: list[tuple[str, dict]]) -> bytes:
    """The PNG of the panels (bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CLASSES), figsize=(5 * len(CLASSES), 5.2), sharey=True)
    for ax, cls in zip(axes, CLASSES, strict=True):
        ax.plot([0, 1], [0, 1], color="0.75", linewidth=0.8)
        drawn = 0
        for k, ((name, by_class), style) in enumerate(zip(reports, STYLES, strict=False)):
            for evidence, (colour, label) in EVIDENCE.items():
                if evidence in NETWORK_FREE and k > 0:
                    continue  # the same pixels and scores in every report: drawn once
                s = by_class.get(cls, {}).get(evidence)
                if not isinstance(s, dict) or not s.get("roc", {}).get("fpr"):
                    continue
                auc = s.get("auc_overall")
                shared = evidence in NETWORK_FREE and len(reports) > 1
                tag = label if len(reports) == 1 or shared else f"{name}: {label}"
                ax.plot(
                    s["roc"]["fpr"],
                    s["roc"]["tpr"],
                    style,
                    color=colour,
                    linewidth=1.4,
                    label=f"{tag} ({auc:.3f})" if auc is not None else tag,
                )
                drawn += 1
        ax.set_title(TITLES[cls])
        ax.set_xlabel("false-positive rate (static pixels)")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        if drawn:
            ax.legend(fontsize=7, loc="lower right")
        else:
            ax.text(0.5, 0.5, "no movers of this class", ha="center", va="center", color="0.4")
    axes[0].set_ylabel("true-positive rate (movers of the class)")
    fig.suptitle("moving-object evidence per motion class (pooled pixels of the held-out frames; AUC)")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return figure_png(fig, dpi=110)


def main(argv: list[str]) -> int:
    return figure_main(
        argv,
        description=__doc__.split("\n\n")[0],
        script="scripts/moving_roc.py",
        default_out=ROOT / "docs" / "moving_roc.png",
        max_reports=len(STYLES),
        load=load_report,
        plot=plot,
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
