"""`sfmwb eval depth` and `sfmwb eval pose`: the protocols of method.md section 6.

    sfmwb eval depth --kitti-raw RAW --predictions depth.npy [--split test_files_eigen.txt]
    sfmwb eval depth --data DATA --checkpoint CKPT [--moving] [--pointclouds] [--ply DIR]
    sfmwb eval pose  --kitti-odometry ROOT [--sequence 09] [--cam 0] (--checkpoint CKPT | --predictions DIR)
                     [--five-point]    (--five-point alone: the five-point column only)
    sfmwb eval pose  --data DATA --checkpoint CKPT [--five-point]

The JSON report (--json OUT) is written atomically once everything is computed: an error midway
leaves no report behind.

The options make one typed config (workbench.evaluation.config: ``EvalDepthConfig``,
``EvalPoseConfig``), handed whole to ``run_depth`` / ``run_pose``. ``--config FILE`` (TOML or
JSON: the config's fields, named as the options' dests, ``median_scaling`` and ``progress``
for the negated switches) gives its values; the options typed on the command line replace
them (a switch typed on the command line wins over the file, e.g. --no-progress over
``progress = true``; a file's ``moving = true`` has no command-line switch that clears it).
``--print-config`` writes the resolved config as TOML and evaluates nothing; given back to
``--config`` it makes the same config. Relative paths in a file are taken from the current
folder, as on the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing

from workbench.cli_types import (
    existing_dir,
    existing_file,
    finite_float,
    int_range,
    output_dir,
    output_file,
    recording_target,
    text,
)
from workbench.config_files import Store, StoreTrue

if typing.TYPE_CHECKING:
    from workbench.evaluation.config import EvalConfig

NAME = "eval"
HELP = "Evaluate depth (Eigen protocol, moving-object AUC, point clouds) or pose (snippet ATE, ATDE)."


def _option(p, flag: str, help: str, type=None, *, metavar: str | None = None, default=None, **more) -> None:
    """Add the option `flag` taking a value (``config_files.Store``: it notes that the option was
    typed, so that it replaces --config's value); `more` are argparse's other keywords (``nargs``,
    ``choices``)."""
    p.add_argument(flag, action=Store, metavar=metavar, type=type, default=default, help=help, **more)


def _sources(p: argparse.ArgumentParser, flag: str, metavar: str, help: str, data_help: str) -> None:
    """The two mutually exclusive sources of both subcommands: a KITTI root `flag` or --data."""
    src = p.add_mutually_exclusive_group()  # one of them: the config checks it (or --config has it)
    _option(src, flag, help, existing_dir, metavar=metavar)
    _option(src, "--data", data_help, existing_dir, metavar="DATA")


def _common(p: argparse.ArgumentParser) -> None:
    """The options that end both subcommands: the model, the outputs, the device and the config."""
    _option(p, "--checkpoint", "an sfmwb (or imported) checkpoint", existing_file, metavar="CKPT")
    _option(p, "--json", "write the report as JSON (atomically)", output_file(), metavar="OUT")
    _option(
        p,
        "--record",
        "record the evaluation to Rerun (.rrd file or grpc:// URL)",
        recording_target,
        metavar="PATH",
    )
    _option(
        p, "--device", "torch device for --checkpoint (default: cuda if available)", text("a torch device")
    )
    p.add_argument("--no-progress", action=StoreTrue, help="no progress output")
    _option(
        p,
        "--config",
        "this evaluation's settings from a TOML (.toml) or JSON (.json) file, as --print-config "
        "prints them; the options given here replace its values",
        existing_file,
        metavar="FILE",
    )
    p.add_argument(
        "--print-config",
        action=StoreTrue,
        help="write the resolved config (--config's file, then the options) as TOML to stdout and exit "
        "without evaluating",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    p = sub.add_parser("depth", help="depth metrics (abs rel, sq rel, RMSE, RMSE log, d<1.25^k)")
    _sources(
        p,
        "--kitti-raw",
        "RAW",
        "KITTI raw root (GT from velodyne + calib)",
        "sequence folders with depth/ (synthetic, TUM)",
    )
    _option(
        p,
        "--split",
        "--kitti-raw: the image list (default: shipped test_files_eigen.txt); "
        "--data: test, val, train or all (default test.txt, else val.txt, else all)",
        text("an image list or a split name"),
    )
    _option(
        p,
        "--predictions",
        "(N, H, W) depth .npy in SfMLearner's format (rows in split order, or named by frames.txt beside it)",
        existing_file,
        metavar="NPY",
    )
    _option(
        p,
        "--frames",
        "frames.txt naming the rows (default: beside --predictions)",
        existing_file,
        metavar="TXT",
    )
    _option(
        p,
        "--max-depth",
        "caps in metres; the first is the headline (default 80 50)",
        finite_float(0.0, min_inclusive=False),
        nargs="+",
        default=[80.0, 50.0],
    )
    _option(
        p,
        "--crop",
        "valid-pixel crop (default: eigen for --kitti-raw, none for --data)",
        choices=("eigen", "none", "auto"),
        default="auto",
    )
    _option(
        p,
        "--gt-pixel-offset",
        "--kitti-raw: velodyne pixel = round(u) - 1 as the KITTI devkit, SfMLearner and monodepth2 "
        "(1, default), or round(u) (0: exact for integer pixel centres, e.g. synthetic data)",
        int_range(0, 1),
        choices=(1, 0),
        default=1,
    )
    _option(
        p,
        "--gt-depth",
        "--kitti-raw: the depth of a velodyne point is its forward distance x, as SfMLearner's "
        "eval_depth and monodepth2's export_gt_depth (generate_depth_map vel_depth=True; default), or "
        "the camera z of its projection",
        choices=("velodyne-x", "camera-z"),
        default="velodyne-x",
    )
    p.add_argument("--no-median-scaling", action=StoreTrue, help="score the raw predicted scale")
    p.add_argument(
        "--moving",
        action=StoreTrue,
        help="moving objects vs motion/ masks: AUC of each evidence map (network-warp epipolar weight, "
        "inverted explainability, auto-mask, flow-epipolar residual), per motion class where the data "
        "has epipolar/, and depth on moving pixels with the hole rate (needs --data with motion/; "
        "prediction folders get the flow residual and the depth keys)",
    )
    p.add_argument("--pointclouds", action=StoreTrue, help="chamfer distance and ICP RMSE/fitness per frame")
    _option(p, "--ply", "export predicted and GT point clouds as PLY", output_dir, metavar="DIR")
    _option(p, "--limit", "only the first N images (quick checks)", int_range(1))
    _common(p)

    p = sub.add_parser("pose", help="snippet ATE (SfMLearner's formula and true RMSE), ATDE vs five-point")
    _sources(
        p,
        "--kitti-odometry",
        "ROOT",
        "odometry root (sequences/, poses/) or one sequence folder (image_2/)",
        "sequence folders with poses.txt (synthetic, TUM)",
    )
    _option(p, "--sequence", "--kitti-odometry: sequence name, e.g. 09", text("a sequence name"))
    _option(
        p,
        "--cam",
        "--kitti-odometry: camera, e.g. 0 for the left grayscale one (default: 2 where image_2/ "
        "exists, else the only image_N/ folder)",
        int_range(0),
    )
    _option(
        p,
        "--frames",
        "--kitti-odometry: only these frames, e.g. 12-14",
        text("FIRST-LAST"),
        metavar="FIRST-LAST",
    )
    _option(p, "--split", "--data: test, val, train or all", text("a split name"))
    _option(
        p,
        "--predictions",
        "SfMLearner snippet files: DIR/<scene>/%%06d.txt or DIR/%%06d.txt "
        "(or sfmwb predict's OUT, with OUT/poses/)",
        existing_dir,
        metavar="DIR",
    )
    p.add_argument(
        "--five-point",
        action=StoreTrue,
        help="five-point ATDE (the scene's cache, or computed on the fly); alone: five-point only",
    )
    _option(
        p,
        "--length",
        "snippet length (default: the model's, the files', or 3); with --checkpoint a longer one "
        "(5 for a 3-frame net) chains the net's windows",
        int_range(3),
    )
    _option(p, "--stride", "frame stride inside a snippet (default 1)", int_range(1), default=1)
    _common(p)


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    """The typed config of the parsed options (workbench.evaluation.config): each field from its
    option, ``median_scaling`` and ``progress`` from the switches that turn them off. With
    --config, the file's values where the command line does not type the option (typing one of
    ``EXCLUSIVE``'s fields, e.g. --predictions, replaces the file's others, e.g. its checkpoint).
    Raises WorkbenchError ``FILE: field NAME: ...`` for a config file that does not load."""
    from workbench.config_files import check_fields, given_options, read_config_file
    from workbench.evaluation.config import EXCLUSIVE, NEGATED_SWITCHES, EvalDepthConfig, EvalPoseConfig

    cls = EvalDepthConfig if args.what == "depth" else EvalPoseConfig
    typed = given_options(args)
    from_file = check_fields(cls, read_config_file(args.config), args.config) if args.config else {}
    for group in EXCLUSIVE[cls]:
        if typed & set(group):
            for name in group:
                from_file.pop(name, None)
    values = {}
    for f in dataclasses.fields(cls):
        dest = NEGATED_SWITCHES.get(f.name, f.name)
        if f.name in from_file and dest not in typed:
            values[f.name] = from_file[f.name]
        elif f.name in NEGATED_SWITCHES:
            values[f.name] = not getattr(args, dest)
        else:
            values[f.name] = getattr(args, dest)
    if "max_depth" in values:
        values["max_depth"] = tuple(values["max_depth"])
    return cls(**values)


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if args.print_config:
        from workbench.config_files import to_toml

        header = f"sfmwb eval {args.what} config (workbench.evaluation.config.{type(cfg).__name__})"
        print(to_toml(dataclasses.asdict(cfg), header=header), end="")
        return 0
    if args.what == "depth":
        return _run_depth(cfg)
    return _run_pose(cfg)


def _run_depth(cfg) -> int:
    from workbench.evaluation import report as R
    from workbench.evaluation.run_depth import run_depth

    rep = run_depth(cfg)
    print(R.depth_summary(rep))
    if rep.get("n_skipped"):
        print(f"note: {rep['n_skipped']} images had no valid ground truth and were skipped")
    moving = rep.get("moving")
    if moving:
        print(R.moving_table({k: v for k, v in moving.items() if isinstance(v, dict) and "auc_overall" in v}))
        by_class = {
            f"{cls}: {name}": v
            for cls, d in moving.get("by_class", {}).items()
            if cls != "all"
            for name, v in d.items()
            if "auc_overall" in v
        }
        if by_class:
            print(R.moving_table(by_class))
        if "depth" in moving:
            d = moving["depth"]
            print(
                f"moving pixels: abs rel {d['abs_rel_moving']:.4f} (static {d['abs_rel_static']:.4f}), "
                f"hole rate {d['hole_rate']:.4f} ({d['n_holes']} of {d['n_moving']})"
            )
    if cfg.pointclouds:
        print(R.pointcloud_table(rep["pointclouds"]))
    if cfg.json:
        R.write_report(cfg.json, rep)
        print(f"wrote {cfg.json}")
    return 0


def _run_pose(cfg) -> int:
    from workbench.evaluation import report as R
    from workbench.evaluation.run_pose import run_pose

    rep = run_pose(cfg)
    if rep.get("n_missing_files"):
        _warn_missing(rep)
    print(R.pose_summary(rep))
    if cfg.json:
        R.write_report(cfg.json, rep)
        print(f"wrote {cfg.json}")
    return 0


def _warn_missing(rep) -> None:
    """Say on stderr which snippet files were missing (the score covers the others only)."""
    import sys

    n, names = rep["n_missing_files"], rep.get("missing_files", [])
    total = n + rep["n_snippets"]
    shown = ", ".join(names[:3]) + (f" and {n - 3} more" if n > 3 else "")
    print(
        f"warning: {n} of {total} snippet pose files missing ({shown}); the scores cover the other "
        f"{rep['n_snippets']} only (n_missing_files in the report)",
        file=sys.stderr,
    )
