"""`sfmwb study run|status|report STUDY`: learning studies in parts (workbench.study).

    sfmwb study run docs/results/kitchen --work WORK/kitchen --budget-min 100 \\
        --reference-checkout WORK/refs/SfmLearner-Pytorch --reference-python WORK/refs/venv/bin/python
    sfmwb study run docs/results/kitti0009 --work WORK/kitti0009 --input raw=WORK/kitti_raw
    sfmwb study status docs/results/kitchen
    sfmwb study report docs/results/kitchen    # -> report.md, curves.png, from the records alone

STUDY holds study.json (the format: the docstring of workbench.study); `run` adds a record per
finished run to STUDY/runs/, `report` rebuilds STUDY/report.md and STUDY/curves.png. --work is the
command's output (data, checkpoints, logs), never committed.
"""

from __future__ import annotations

import argparse
import os
import sys

from workbench.cli_types import (
    existing_dir,
    existing_file,
    existing_path,
    finite_float,
    int_range,
    named_path,
    output_dir,
    text,
)

NAME = "study"
HELP = (
    "learning studies in parts: train and record the runs of STUDY/study.json under a time budget, "
    "on any machine until done; the report from the records alone"
)


def _study_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "study",
        metavar="STUDY",
        type=existing_dir,
        help="the study folder: study.json, its runs/ and report (committed)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    formatter = parser.formatter_class
    p = sub.add_parser(
        "run", formatter_class=formatter, help="train and evaluate the runs not yet recorded (resumable)"
    )
    _study_arg(p)
    p.add_argument(
        "--work",
        dest="out",  # an output folder (workbench.output_paths.OUTPUT_DESTS): never among the inputs
        metavar="WORK",
        required=True,
        type=output_dir,
        help="folder for the data, checkpoints and logs (not committed)",
    )
    p.add_argument(
        "--data",
        metavar="DATA",
        type=existing_dir,
        default=None,
        help="use this prepared dataset instead of making WORK/data",
    )
    p.add_argument(
        "--shared",
        metavar="DIR",
        type=existing_dir,
        default=None,
        help="what {shared} in study.json means (default: the folder 'shared' beside the checkout)",
    )
    p.add_argument(
        "--budget-min",
        type=finite_float(0.0),
        default=None,
        help="start no run after this many minutes, stop the running ones (an `sfmwb train` run resumes "
        "at the next call; 0: make the data and baselines only)",
    )
    p.add_argument(
        "--jobs",
        type=int_range(1),
        default=os.cpu_count() or 1,
        help="runs at a time, each with one torch thread (default: one per core)",
    )
    p.add_argument(
        "--only",
        nargs="+",
        type=text("run names"),
        default=None,
        metavar="RUN",
        help="run only these, in this order (e.g. ours-s0 reference-s0)",
    )
    p.add_argument(
        "--input",
        action="append",
        type=named_path(existing_path),
        default=[],
        metavar="NAME=PATH",
        help="fill {NAME} in study.json with PATH (data a study names but cannot ship, e.g. a fetched "
        "KITTI raw tree); repeat for more",
    )
    p.add_argument(
        "--reference-checkout",
        metavar="DIR",
        type=existing_dir,
        default=None,
        help="SfmLearner-Pytorch's checkout (its train.py); without it the reference runs are left out",
    )
    p.add_argument(
        "--reference-python",
        metavar="PYTHON",
        type=existing_file,
        default=sys.executable,
        help="the Python that runs the reference (default: this one)",
    )
    p = sub.add_parser("status", formatter_class=formatter, help="which runs are recorded")
    _study_arg(p)
    p = sub.add_parser(
        "report",
        formatter_class=formatter,
        help="STUDY/report.md and STUDY/curves.png from the run records alone",
    )
    _study_arg(p)


def run(args: argparse.Namespace) -> int:
    if args.what == "run":
        from pathlib import Path

        from workbench.study.run import RunOptions, run_study

        opts = RunOptions(
            work=Path(args.out),
            data=None if args.data is None else Path(args.data),
            shared=None if args.shared is None else Path(args.shared),
            budget_min=args.budget_min,
            jobs=args.jobs,
            only=None if args.only is None else tuple(args.only),
            inputs=tuple(args.input),
            reference_checkout=None if args.reference_checkout is None else Path(args.reference_checkout),
            reference_python=args.reference_python,
        )
        return run_study(args.study, opts)
    if args.what == "status":
        from workbench.study.records import status_lines
        from workbench.study.spec import load_study

        for line in status_lines(load_study(args.study)):
            print(line)
        return 0
    from workbench.study.report import write_report

    study, table, missing = write_report(args.study)
    print(table)
    if missing:
        print(f"\nnot yet run: {' '.join(missing)}")
    print(f"\n[study] wrote {study.folder / 'report.md'} and {study.folder / 'curves.png'}")
    return 0
