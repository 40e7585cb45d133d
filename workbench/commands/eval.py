"""`sfmwb eval depth` and `sfmwb eval pose`: the protocols of method.md section 6.

    sfmwb eval depth --kitti-raw RAW --predictions depth.npy [--split test_files_eigen.txt]
    sfmwb eval depth --data DATA --checkpoint CKPT [--moving] [--pointclouds] [--ply DIR]
    sfmwb eval pose  --kitti-odometry ROOT [--sequence 09] [--cam 0] (--checkpoint CKPT | --predictions DIR)
                     [--five-point]    (--five-point alone: the five-point column only)
    sfmwb eval pose  --data DATA --checkpoint CKPT [--five-point]

The JSON report (--json OUT) is written atomically once everything is computed: an error midway
leaves no report behind.
"""

from __future__ import annotations

import argparse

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

NAME = "eval"
HELP = "Evaluate depth (Eigen protocol, moving-object AUC, point clouds) or pose (snippet ATE, ATDE)."


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--checkpoint",
        metavar="CKPT",
        type=existing_file,
        default=None,
        help="an sfmwb (or imported) checkpoint",
    )
    p.add_argument(
        "--json",
        metavar="OUT",
        type=output_file(),
        default=None,
        help="write the report as JSON (atomically)",
    )
    p.add_argument(
        "--record",
        metavar="PATH",
        type=recording_target,
        default=None,
        help="record the evaluation to Rerun (.rrd file or grpc:// URL)",
    )
    p.add_argument(
        "--device",
        type=text("a torch device"),
        default=None,
        help="torch device for --checkpoint (default: cuda if available)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress output")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    p = sub.add_parser("depth", help="depth metrics (abs rel, sq rel, RMSE, RMSE log, d<1.25^k)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--kitti-raw",
        metavar="RAW",
        type=existing_dir,
        default=None,
        help="KITTI raw root (GT from velodyne + calib)",
    )
    src.add_argument(
        "--data",
        metavar="DATA",
        type=existing_dir,
        default=None,
        help="sequence folders with depth/ (synthetic, TUM)",
    )
    p.add_argument(
        "--split",
        type=text("an image list or a split name"),
        default=None,
        help="--kitti-raw: the image list (default: shipped test_files_eigen.txt); "
        "--data: test, val, train or all (default test.txt, else val.txt, else all)",
    )
    p.add_argument(
        "--predictions",
        metavar="NPY",
        type=existing_file,
        default=None,
        help="(N, H, W) depth .npy in SfMLearner's format "
        "(rows in split order, or named by frames.txt beside it)",
    )
    p.add_argument(
        "--frames",
        metavar="TXT",
        type=existing_file,
        default=None,
        help="frames.txt naming the rows (default: beside --predictions)",
    )
    p.add_argument(
        "--max-depth",
        type=finite_float(0.0, min_inclusive=False),
        nargs="+",
        default=[80.0, 50.0],
        help="caps in metres; the first is the headline (default 80 50)",
    )
    p.add_argument(
        "--crop",
        choices=("eigen", "none", "auto"),
        default="auto",
        help="valid-pixel crop (default: eigen for --kitti-raw, none for --data)",
    )
    p.add_argument(
        "--gt-pixel-offset",
        type=int_range(0, 1),
        choices=(1, 0),
        default=1,
        help="--kitti-raw: velodyne pixel = round(u) - 1 as the KITTI devkit, SfMLearner and monodepth2 "
        "(1, default), or round(u) (0: exact for integer pixel centres, e.g. synthetic data)",
    )
    p.add_argument(
        "--gt-depth",
        choices=("velodyne-x", "camera-z"),
        default="velodyne-x",
        help="--kitti-raw: the depth of a velodyne point is its forward distance x, as SfMLearner's "
        "eval_depth and monodepth2's export_gt_depth (generate_depth_map vel_depth=True; default), or "
        "the camera z of its projection",
    )
    p.add_argument("--no-median-scaling", action="store_true", help="score the raw predicted scale")
    p.add_argument(
        "--moving",
        action="store_true",
        help="moving objects vs motion/ masks: AUC of each evidence map (network-warp epipolar weight, "
        "inverted explainability, auto-mask, flow-epipolar residual), per motion class where the data "
        "has epipolar/, and depth on moving pixels with the hole rate (needs --data with motion/; "
        "prediction folders get the flow residual and the depth keys)",
    )
    p.add_argument(
        "--pointclouds", action="store_true", help="chamfer distance and ICP RMSE/fitness per frame"
    )
    p.add_argument(
        "--ply",
        metavar="DIR",
        type=output_dir,
        default=None,
        help="export predicted and GT point clouds as PLY",
    )
    p.add_argument("--limit", type=int_range(1), default=None, help="only the first N images (quick checks)")
    _common(p)

    p = sub.add_parser("pose", help="snippet ATE (SfMLearner's formula and true RMSE), ATDE vs five-point")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--kitti-odometry",
        metavar="ROOT",
        type=existing_dir,
        default=None,
        help="odometry root (sequences/, poses/) or one sequence folder (image_2/)",
    )
    src.add_argument(
        "--data",
        metavar="DATA",
        type=existing_dir,
        default=None,
        help="sequence folders with poses.txt (synthetic, TUM)",
    )
    p.add_argument(
        "--sequence",
        type=text("a sequence name"),
        default=None,
        help="--kitti-odometry: sequence name, e.g. 09",
    )
    p.add_argument(
        "--cam",
        type=int_range(0),
        default=None,
        help="--kitti-odometry: camera, e.g. 0 for the left grayscale one (default: 2 where image_2/ "
        "exists, else the only image_N/ folder)",
    )
    p.add_argument(
        "--frames",
        type=text("FIRST-LAST"),
        default=None,
        metavar="FIRST-LAST",
        help="--kitti-odometry: only these frames, e.g. 12-14",
    )
    p.add_argument(
        "--split",
        type=text("a split name"),
        default=None,
        help="--data: test, val, train or all",
    )
    p.add_argument(
        "--predictions",
        metavar="DIR",
        type=existing_dir,
        default=None,
        help="SfMLearner snippet files: DIR/<scene>/%%06d.txt or DIR/%%06d.txt "
        "(or sfmwb predict's OUT, with OUT/poses/)",
    )
    p.add_argument(
        "--five-point",
        action="store_true",
        help="five-point ATDE (the scene's cache, or computed on the fly); alone: five-point only",
    )
    p.add_argument(
        "--length",
        type=int_range(3),
        default=None,
        help="snippet length (default: the model's, the files', or 3); with --checkpoint a longer one "
        "(5 for a 3-frame net) chains the net's windows",
    )
    p.add_argument("--stride", type=int_range(1), default=1, help="frame stride inside a snippet (default 1)")
    _common(p)


def _progress(args):
    if args.no_progress:
        return None
    import sys

    def show(k, n):
        if k == n or k % 25 == 0:
            print(f"\r  {k}/{n}", end="\n" if k == n else "", file=sys.stderr, flush=True)

    return show


def _open_recorder(args, run_name):
    if not args.record:
        return None
    from workbench.recording.evaluation import EvaluationRecorder  # imports rerun: only with --record

    return EvaluationRecorder.open(args.record, run_name=run_name)


def _load_model(args):
    if not args.checkpoint:
        return None
    from workbench.inference import load_model

    return load_model(args.checkpoint, device=args.device)


def _check_json(args) -> None:
    """--json before the evaluation: a file, not a folder; and neither it nor --record one of the
    files read beside --predictions that the argv does not name (frames.txt, the predictions of
    sfmwb predict's OUT). Those the argv names are checked for every command by sfmwb itself
    (workbench.output_paths.check_command_outputs)."""
    from pathlib import Path

    from workbench.output_paths import refuse_outputs_among_inputs

    if args.json:
        from workbench.atomic import check_file_target

        check_file_target(args.json)  # a folder given as --json fails now, not after the evaluation
    if args.what == "depth" and args.predictions:
        beside = Path(args.predictions).parent
        implicit = {} if args.frames else {"frames.txt beside --predictions": beside / "frames.txt"}
        implicit["the folder of --predictions"] = beside
        refuse_outputs_among_inputs({"--json": args.json, "--record": args.record}, implicit)


def run(args: argparse.Namespace) -> int:
    if args.what == "depth":
        return _run_depth(args)
    return _run_pose(args)


def _run_depth(args) -> int:
    from pathlib import Path

    from workbench.data.kitti import splits_dir
    from workbench.depth_metrics import DepthEvalConfig
    from workbench.errors import WorkbenchError
    from workbench.evaluation import report as R
    from workbench.evaluation.items import folder_items, kitti_raw_items
    from workbench.evaluation.predictions import array_predictions, model_predictions
    from workbench.evaluation.run_depth import run_depth
    from workbench.evaluation.run_moving import run_moving

    _check_json(args)
    if (args.checkpoint is None) == (args.predictions is None):
        raise WorkbenchError("eval depth: give exactly one of --checkpoint and --predictions")
    if args.moving and args.data is None:
        raise WorkbenchError("eval depth --moving: needs --data (sequence folders with motion/)")
    if args.kitti_raw:
        split_file = Path(args.split) if args.split else splits_dir() / "test_files_eigen.txt"
        items = kitti_raw_items(
            Path(args.kitti_raw), split_file, args.gt_pixel_offset, args.gt_depth.replace("-", "_")
        )
        split_name = str(split_file)
        crop = "eigen" if args.crop == "auto" else args.crop
    else:
        items = folder_items(Path(args.data), args.split)
        split_name = f"{args.data} ({args.split or 'default split'})"
        crop = "none" if args.crop == "auto" else args.crop
    model = _load_model(args)
    if model is not None:
        preds = model_predictions(model, items)
    else:
        preds = array_predictions(
            Path(args.predictions),
            items,
            split_name,
            kitti_raw=bool(args.kitti_raw),
            frames_file=Path(args.frames) if args.frames else None,
        )
    if args.limit is not None:
        items = items[: args.limit]
    pose_dir, length = None, 3
    if args.moving and args.predictions and (Path(args.predictions).parent / "poses").is_dir():
        from workbench.evaluation.predictions import snippet_length

        pose_dir = Path(args.predictions).parent / "poses"  # sfmwb predict's OUT/poses
        length = snippet_length(pose_dir)
    recorder = _open_recorder(args, "eval depth")
    try:
        moving_maps: dict = {}
        moving = (
            run_moving(
                model,
                items,
                maps_out=moving_maps if recorder is not None else None,
                preds=preds,
                length=length,
                pose_dir=pose_dir,
                depth_cfg=DepthEvalConfig(
                    max_depth=float(args.max_depth[0]), crop=crop, median_scaling=not args.no_median_scaling
                ),
            )
            if args.moving
            else None
        )
        rep = run_depth(
            items,
            preds,
            caps=args.max_depth,
            crop=crop,
            median_scaling=not args.no_median_scaling,
            pointclouds=args.pointclouds,
            ply_dir=Path(args.ply) if args.ply else None,
            recorder=recorder,
            moving=moving,
            moving_maps=moving_maps,
            progress=_progress(args),
        )
        rep["split"] = split_name
        if args.kitti_raw:
            rep["protocol"]["gt_pixel_offset"] = args.gt_pixel_offset
            rep["protocol"]["gt_depth"] = args.gt_depth
        table = R.depth_table({f"cap {k} m": v for k, v in rep["caps"].items() if v})
        if recorder is not None:
            recorder.log_summary(table)
    except BaseException:
        if recorder is not None:
            recorder.close(complete=False)  # the recording already at --record stays as it was
        raise
    else:
        if recorder is not None:
            recorder.close()
    print(table)
    if rep.get("n_skipped"):
        print(f"note: {rep['n_skipped']} images had no valid ground truth and were skipped")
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
    if args.pointclouds:
        print(R.pointcloud_table(rep["pointclouds"]))
    if args.json:
        R.write_report(args.json, rep)
        print(f"wrote {args.json}")
    return 0


def _run_pose(args) -> int:
    from pathlib import Path

    from workbench.errors import WorkbenchError
    from workbench.evaluation import report as R
    from workbench.evaluation.items import folder_pose_sequences, odometry_pose_sequence, parse_frame_range
    from workbench.evaluation.pose import baseline_table, reference_table
    from workbench.evaluation.run_pose import run_pose

    _check_json(args)
    if args.checkpoint and args.predictions:
        raise WorkbenchError("eval pose: give --checkpoint or --predictions, not both")
    if args.kitti_odometry:
        root = Path(args.kitti_odometry)
        cam = args.cam if args.cam is not None else _odometry_cam(root, args.sequence)
        seqs = [odometry_pose_sequence(root, args.sequence, parse_frame_range(args.frames), cam=cam)]
    else:
        if args.frames or args.cam is not None:
            raise WorkbenchError("--frames and --cam work with --kitti-odometry only")
        seqs = folder_pose_sequences(Path(args.data), args.split)
    model = _load_model(args)
    recorder = _open_recorder(args, "eval pose")
    try:
        traj: list = []
        rep = run_pose(
            seqs,
            model=model,
            pred_dir=Path(args.predictions) if args.predictions else None,
            length=args.length,
            stride=args.stride,
            five_point="on" if args.five_point else "auto",
            progress=_progress(args),
            trajectory_out=traj if recorder is not None else None,
        )
        if rep.get("n_missing_files"):
            _warn_missing(rep)
        table = "\n\n".join(
            [
                R.pose_table(rep, rep["length"]),
                "ATDE by baseline (rad)\n" + baseline_table(rep),
                "Against poses that look at no image, same snippets\n" + reference_table(rep),
            ]
        )
        if recorder is not None:
            _record_trajectory(recorder, traj, args.stride)
            recorder.log_summary(table)
    except BaseException:
        if recorder is not None:
            recorder.close(complete=False)  # the recording already at --record stays as it was
        raise
    else:
        if recorder is not None:
            recorder.close()
    print(table)
    if args.json:
        R.write_report(args.json, rep)
        print(f"wrote {args.json}")
    return 0


def _odometry_cam(root, sequence) -> int:
    """The camera of an odometry sequence when --cam is not given: 2 (the left colour camera, the
    benchmark's) where its folder exists, else the one image_N/ folder there (e.g. a grayscale-only
    copy); several without image_2 ask for --cam."""
    import re

    from workbench.errors import WorkbenchError

    seq_dir = root / "sequences" / sequence if (root / "sequences").is_dir() and sequence else root
    if (seq_dir / "image_2").is_dir() or not seq_dir.is_dir():
        return 2  # the loader says what is missing
    cams = sorted(int(m.group(1)) for p in seq_dir.iterdir() if (m := re.fullmatch(r"image_(\d)", p.name)))
    if len(cams) == 1:
        return cams[0]
    if cams:
        raise WorkbenchError(
            f"{seq_dir}: no image_2/; name the camera, one of --cam {', '.join(map(str, cams))}"
        )
    return 2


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


def _record_trajectory(recorder, traj, stride: int) -> None:
    """The first scene's snippets chained (each scaled by its ATE scale) against the ground truth."""
    import numpy as np

    from workbench.evaluation.pose import chain_snippets

    if not traj:
        return
    scene = traj[0][0]
    run = [t for t in traj if t[0] == scene]
    # consecutive snippets only: each starts `stride` frames after the previous one
    keep = [run[0]]
    for t in run[1:]:
        if t[1][0] != keep[-1][1][0] + stride:
            break
        keep.append(t)
    T0 = keep[0][2][0]
    pred = chain_snippets([t[3] for t in keep], [t[4] for t in keep], T0)
    gt = np.stack([t[2][0][:3, 3] for t in keep] + [keep[-1][2][1][:3, 3]])
    recorder.log_trajectories(pred, gt)
