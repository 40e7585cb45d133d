"""The ablation on the synthetic world with moving objects: every preset (method.md's five
variants, ours-paper, sfmlearner-pytorch, ours-flow) unless --variants says otherwise.

    .venv/bin/python scripts/ablation.py --steps 600 --out ablation-out

Same data, schedule and seed for every variant; evaluation on the held-out (val) scenes:
the seven depth metrics (median-scaled, 80 m cap), snippet ATE (both formulas), ATDE of the
network and of the five-point algorithm, moving-object AUC. Prints a table (Markdown) and
writes OUT/results.json. It is the demo's pipeline with all the variants (trained side by side,
one per core).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

from workbench.demo import PRESETS, results_table, run_demo
from workbench.errors import WorkbenchError
from workbench.training.config import VARIANT_NAMES

ALL_VARIANTS = VARIANT_NAMES


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="ablation-out")
    ap.add_argument("--recordings", default="recordings")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--val-scenes", type=int, default=2)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", default=list(ALL_VARIANTS), choices=ALL_VARIANTS)
    ap.add_argument(
        "--report-only", action="store_true", help="print the table of an earlier OUT/results.json"
    )
    args = ap.parse_args(argv)
    if args.report_only:
        results = json.loads((Path(args.out) / "results.json").read_text())
        print(results_table(results))
        print(f"\ntimings (s): {results['timings_s']}; total {results['total_s']} s")
        return 0
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]), flush=True)
    cfg = dataclasses.replace(
        PRESETS["full"],
        steps=args.steps,
        scenes=args.scenes,
        val_scenes=args.val_scenes,
        frames=args.frames,
        seed=args.seed,
        log_images_every=max(args.steps // 4, 1),
    )
    t0 = time.perf_counter()
    try:
        results = run_demo(
            cfg, Path(args.out), Path(args.recordings), tag="ablation", variants=tuple(args.variants)
        )
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        f"\nablation: {len(args.variants)} variants x {args.steps} steps in {time.perf_counter() - t0:.0f} s"
    )
    print(results_table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
