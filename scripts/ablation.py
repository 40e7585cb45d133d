"""The ablation's table with the demo's columns (ATE, ATDE, moving-object AUC), from the study's
evaluation reports in WORK.

The ablation itself is the study docs/results/ablation (every preset under seeds 0 and 1 on the
demo's synthetic world, 6000 steps each), run in parts and reported by `sfmwb study`:

    sfmwb study run docs/results/ablation --work WORK/ablation --budget-min 110   # again until done
    sfmwb study report docs/results/ablation      # report.md and curves.png from the records
    python scripts/ablation.py docs/results/ablation --work WORK/ablation

The run records keep the depth metrics and the snippet ATE; the study's evaluation (`eval depth
--moving`, `eval pose --five-point`, as the demo evaluates) also wrote each run's whole reports
to WORK/runs/NAME/reports/. This script reads those of every recorded run and prints, per
variant, the mean over its seeds and each seed's row of the demo's table (workbench.demo
.results_table: depth, ATE, ATDE of the network and of the five-point step on the same pairs,
the moving-object AUC of the epipolar weight) beside the constant depth; --json writes them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.scripts import exit_status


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


def collect(study_dir: Path, work: Path) -> dict:
    """{"study", "variants": {group: {"mean", "seeds": {seed: entry}}}, "constant_depth_abs_rel"}
    of the recorded runs, each entry read from WORK/runs/NAME/reports (workbench.demo
    .results_entry); WorkbenchError naming a report that is missing."""
    from workbench.demo import results_entry
    from workbench.study.records import finished_runs
    from workbench.study.spec import load_study

    study = load_study(study_dir)
    records = finished_runs(study)
    if not records:
        raise WorkbenchError(f"{study.runs_dir}: no finished runs yet (sfmwb study run first)")
    out: dict = {"study": study.name, "variants": {}, "constant_depth_abs_rel": None}
    for group in study.variants:
        seeds = {}
        for seed in study.seeds:
            name = f"{group}-s{seed}"
            if name not in records:
                continue
            run = work / "runs" / name
            depth, pose = run / "reports" / "depth.json", run / "reports" / "pose.json"
            for report in (depth, pose):
                if not report.is_file():
                    raise WorkbenchError(
                        f"{report}: missing (the evaluation of {name} that --work {work} should hold)"
                    )
            seeds[str(seed)] = results_entry(run / "last.pt", depth, pose)
        if seeds:
            out["variants"][group] = {"mean": mean_entry(list(seeds.values())), "seeds": seeds}
    base = next(iter(records.values())).get("baselines") or {}
    out["constant_depth_abs_rel"] = base.get("constant_abs_rel")
    return out


def ablation_table(results: dict) -> str:
    """results_table with, per variant, a row for the mean over the seeds and one per seed."""
    from workbench.demo import results_table

    rows = {}
    for variant, r in results["variants"].items():
        rows[f"{variant}: mean of {len(r['seeds'])} seeds"] = r["mean"]
        for seed, entry in r["seeds"].items():
            rows[f"{variant}: seed {seed}"] = entry
    return results_table({"variants": rows})


def _report(study: Path, work: Path, json_out: str | None) -> None:
    """Print the table of the study's runs (and write its numbers to `json_out` unless None)."""
    results = collect(study, work)
    print(f"[ablation] {results['study']}: held-out synthetic scenes (depth median-scaled, 80 m cap)")
    print(ablation_table(results))
    constant = results["constant_depth_abs_rel"]
    if constant is not None:
        print(f"\nconstant depth (the score of a model that has learned nothing): abs rel {constant:.4f}")
    if json_out is not None:
        from workbench.atomic import atomic_write_json

        print(f"[ablation] wrote {atomic_write_json(Path(json_out), results)}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("study", help="the study folder (docs/results/ablation)")
    p.add_argument("--work", required=True, help="the --work of its `sfmwb study run`")
    p.add_argument("--json", default=None, help="also write the table's numbers to this JSON file")
    args = p.parse_args(argv)
    return exit_status(lambda: _report(Path(args.study), Path(args.work), args.json))


if __name__ == "__main__":
    sys.exit(main())
