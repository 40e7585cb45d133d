"""`sfmwb prepare {kitti-raw, kitti-odometry, tum, 7scenes, video} SRC --out DATA`: datasets into
sequence folders at one size (default 128x416; TUM and 7-Scenes 192x256, their 4:3 aspect), K
scaled to match. See workbench.data.prepare (a module a dataset) for what each one keeps and
leaves out, and workbench.data.static_frames for --min-parallax."""

from __future__ import annotations

import argparse

from workbench.cli_types import (
    existing_dir,
    existing_file,
    existing_path,
    finite_float,
    int_range,
    output_dir,
    text,
)

_focal = finite_float(0.0, min_inclusive=False)  # pixels at the original size

NAME = "prepare"
HELP = "Prepare KITTI raw / odometry, TUM RGB-D, 7-Scenes or your own frames as sequence folders."


def _common(p: argparse.ArgumentParser, height: int, width: int) -> None:
    from workbench.data.sizes import MIN_SIZE, MULTIPLE

    side = int_range(MIN_SIZE, multiple_of=MULTIPLE)
    p.add_argument(
        "--out", required=True, metavar="DATA", type=output_dir, help="output dataset root (sequence folders)"
    )
    p.add_argument("--height", type=side, default=height, help=f"output height (default {height})")
    p.add_argument("--width", type=side, default=width, help=f"output width (default {width})")
    p.add_argument("--ext", choices=("png", "jpg"), default="png", help="frame format (default png)")
    p.add_argument(
        "--min-run", type=int_range(1), default=3, help="shortest run of consecutive frames kept (default 3)"
    )
    p.add_argument(
        "--force", action="store_true", help="rewrite scenes that already exist (default: keep them)"
    )


def _motion(p: argparse.ArgumentParser, where: str = "") -> None:
    from workbench.data.static_frames import DEFAULT_MIN_PARALLAX, WORK_WIDTH

    p.add_argument(
        "--min-parallax",
        type=finite_float(0.0),
        default=DEFAULT_MIN_PARALLAX,
        metavar="PX",
        help="drop static and slow frames, measured from the images: keep a frame once the flow "
        f"left after removing the camera's rotation, since the last kept frame, reaches PX pixels at "
        f"{WORK_WIDTH} px wide (default {DEFAULT_MIN_PARALLAX:g}: a car under ~10 km/h or a standing "
        "camera is thinned, normal driving kept; a slow stretch keeps frames that far apart instead "
        "of being cut; 0 = keep every frame, e.g. for a pose evaluation on the prepared folders)" + where,
    )


def _intrinsics(p: argparse.ArgumentParser, required: bool) -> None:
    what = "" if required else " (default: from the dataset)"
    p.add_argument(
        "--fx", type=_focal, default=None, help=f"focal length in pixels at the original size{what}"
    )
    p.add_argument("--fy", type=_focal, default=None, help="vertical focal length (default fx)")
    p.add_argument("--cx", type=finite_float(), default=None, help="principal point x (default image centre)")
    p.add_argument("--cy", type=finite_float(), default=None, help="principal point y (default image centre)")
    p.add_argument(
        "--intrinsics",
        type=existing_file,
        default=None,
        metavar="FILE",
        help="3x3 K file (like cam.txt) instead of --fx ...",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="dataset", metavar="DATASET")
    sub.required = True
    formatter = parser.formatter_class
    p = sub.add_parser(
        "kitti-raw",
        formatter_class=formatter,
        help="KITTI raw: the Eigen training split (or --split test: the Eigen test images)",
    )
    p.add_argument(
        "src", metavar="RAW", type=existing_dir, help="KITTI raw root (holds <date>/<date>_drive_<nnnn>_sync)"
    )
    _common(p, 128, 416)
    p.add_argument(
        "--split",
        choices=("train", "test"),
        default="train",
        help="train: all drives but the Eigen test scenes, static frames removed (default); "
        "test: the images of test_files_eigen.txt, named by KITTI frame number",
    )
    p.add_argument(
        "--cams",
        type=text("comma-separated camera numbers"),
        default="2,3",
        help="cameras, comma separated (default 2,3)",
    )
    p.add_argument(
        "--test-scenes",
        type=existing_file,
        default=None,
        help="drives to exclude (default: shipped test_scenes_eigen.txt)",
    )
    p.add_argument(
        "--keep-test-drives",
        action="store_true",
        help="prepare the Eigen test drives too, on purpose (no drive excluded; not with "
        "--test-scenes; static frames are still removed): their frames are then in the training "
        "data, so an Eigen score on such a drive is test-time training, not a held-out result",
    )
    p.add_argument(
        "--static-frames",
        type=existing_file,
        default=None,
        help="frames to remove (default: shipped static_frames.txt)",
    )
    p.add_argument(
        "--test-files",
        type=existing_file,
        default=None,
        help="--split test list (default: shipped test_files_eigen.txt)",
    )
    _motion(p, "; --split train only, after static_frames.txt, both cameras alike")
    p.add_argument(
        "--gt-depth",
        choices=("velodyne-x", "camera-z"),
        default="velodyne-x",
        help="depth/ of the frames with a velodyne scan, projected at the output size: the point's "
        "forward distance x as the Eigen protocol (default, as sfmwb eval depth --gt-depth), or the "
        "camera z",
    )

    p = sub.add_parser(
        "kitti-odometry",
        formatter_class=formatter,
        help="KITTI odometry sequences, with their ground-truth poses",
    )
    p.add_argument(
        "src",
        metavar="ROOT",
        type=existing_dir,
        help="odometry root (sequences/, poses/) or one sequence folder",
    )
    _common(p, 128, 416)
    p.add_argument(
        "--sequences",
        type=text("comma-separated sequence names"),
        default=None,
        help="comma-separated sequence names (default all)",
    )
    p.add_argument(
        "--val",
        type=text("comma-separated sequence names"),
        default=None,
        help="comma-separated sequences listed in val.txt",
    )
    p.add_argument("--cam", type=int_range(0), default=2, help="camera (default 2, the left colour camera)")
    _motion(p)

    p = sub.add_parser(
        "tum",
        formatter_class=formatter,
        help="TUM RGB-D: frames with ground truth, depth/ and poses.txt kept",
    )
    p.add_argument(
        "src",
        metavar="SEQ",
        type=existing_dir,
        help="TUM sequence folder (rgb.txt, depth.txt, groundtruth.txt)",
    )
    _common(p, 192, 256)
    p.add_argument(
        "--stride",
        type=int_range(1),
        default=1,
        help="keep every N-th frame (default 1; 30 Hz is slow motion)",
    )
    p.add_argument(
        "--name", type=text("a scene name"), default=None, help="scene name (default the folder name)"
    )
    _intrinsics(p, required=False)

    p = sub.add_parser(
        "7scenes",
        formatter_class=formatter,
        help="Microsoft 7-Scenes: one sequence (seq-NN), poses.txt and depth/ kept",
        description="A 7-Scenes sequence folder (frame-NNNNNN.color.jpg, .pose.txt camera to world, "
        ".depth.png uint16 mm) into one sequence folder. The Kinect's depth and colour are NOT "
        "registered: depth/ is the depth camera's view, a few pixels off the colour at depth edges. "
        "Default size 192x256: the frames' 4:3 aspect at 0.4 scale (K scales alike on both axes), "
        "both sides multiples of 64 so the networks' coarsest features are whole (3x4), and twice "
        "the pixels of parallax that 96x128 would give a baseline.",
    )
    p.add_argument(
        "src",
        metavar="SEQ",
        type=existing_dir,
        help="sequence folder, e.g. kitchen/seq-01 (camera-intrinsics.txt one level up)",
    )
    _common(p, 192, 256)
    p.add_argument(
        "--stride",
        type=int_range(1),
        default=8,
        help="keep every N-th frame (default 8: at 30 Hz a handheld frame moves ~7 mm and ~0.4 deg, "
        "so 8 gives ~5.6 cm and ~2.7 deg a step, about 7 px of parallax at 256 wide at the kitchen's "
        "~1.8 m, while neighbours still overlap; a multiple of 4, so every kept frame has the depth "
        "PNG the samples keep every fourth frame)",
    )
    p.add_argument(
        "--name",
        type=text("a scene name"),
        default=None,
        help="scene name (default <scene>_<seq>, e.g. kitchen_seq-01)",
    )
    p.add_argument(
        "--first",
        type=int_range(0),
        default=None,
        help="first frame number to use (default the sequence's first)",
    )
    p.add_argument(
        "--last",
        type=int_range(0),
        default=None,
        help="last frame number to use, kept (default the sequence's last)",
    )
    p.add_argument(
        "--phases",
        action="store_true",
        help="one scene per phase of the stride (NAME_p0 from --first, NAME_p1 from --first + 1, ...): "
        "every frame used once, each scene still stepping --stride frames",
    )
    _intrinsics(p, required=False)
    _motion(p)

    p = sub.add_parser(
        "video", formatter_class=formatter, help="your own frames (a folder of images or a video file)"
    )
    p.add_argument(
        "src", metavar="FRAMES", type=existing_path, help="folder of frames (sorted by name) or a video file"
    )
    _common(p, 128, 416)
    p.add_argument("--stride", type=int_range(1), default=1, help="keep every N-th frame (default 1)")
    p.add_argument(
        "--name", type=text("a scene name"), default=None, help="scene name (default the folder/file name)"
    )
    _intrinsics(p, required=True)
    _motion(p)


def _csv(text):
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def run(args: argparse.Namespace) -> int:
    """Prepare the dataset; a run that fails (bad input, Ctrl-C, SIGTERM) leaves no empty --out
    folder that it made itself (complete scenes it wrote stay: a rerun keeps them)."""
    from pathlib import Path

    from workbench.atomic import removed_if_left_empty

    with removed_if_left_empty(Path(args.out)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from workbench.data import prepare as P
    from workbench.data.folders import check_image_file
    from workbench.errors import WorkbenchError

    cfg = P.PrepareConfig(
        height=args.height, width=args.width, image_ext=args.ext, min_run=args.min_run, overwrite=args.force
    )
    src, out = Path(args.src), Path(args.out)
    motion = None
    if getattr(args, "min_parallax", None) is not None:
        from workbench.data.static_frames import MotionConfig

        motion = MotionConfig(min_parallax=args.min_parallax)
    if args.dataset == "kitti-raw":
        if args.split == "test":
            report = P.prepare_kitti_raw_test(
                src, out, cfg, Path(args.test_files) if args.test_files else None
            )
        else:
            try:
                cams = [int(c) for c in _csv(args.cams)]
            except (TypeError, ValueError):
                raise WorkbenchError(
                    f"--cams: expected comma-separated camera numbers, got {args.cams!r}"
                ) from None
            report = P.prepare_kitti_raw(
                src,
                out,
                cfg,
                cams=cams,
                test_scenes=Path(args.test_scenes) if args.test_scenes else None,
                static_frames=Path(args.static_frames) if args.static_frames else None,
                progress=lambda name: print(f"  {name}", flush=True),
                depth_kind=args.gt_depth.replace("-", "_"),
                motion=motion,
                keep_test_drives=args.keep_test_drives,
            )
    elif args.dataset == "kitti-odometry":
        report = P.prepare_kitti_odometry(
            src,
            out,
            cfg,
            sequences=_csv(args.sequences),
            cam=args.cam,
            val_sequences=_csv(args.val),
            motion=motion,
        )
    elif args.dataset == "tum":
        K = None
        if args.fx is not None or args.intrinsics:
            from workbench.data.folders import read_image
            from workbench.data.tum import read_image_list

            _, files = read_image_list(src / "rgb.txt")
            size = read_image(files[0]).shape[:2] if files else (480, 640)
            K = P.intrinsics_from_values(
                size, args.fx, args.fy, args.cx, args.cy, Path(args.intrinsics) if args.intrinsics else None
            )
        report = P.prepare_tum(src, out, cfg, stride=args.stride, K=K, name=args.name)
    elif args.dataset == "7scenes":
        K = None
        if args.fx is not None or args.intrinsics:
            from workbench.data import sevenscenes

            seq = sevenscenes.load_sevenscenes(src)
            size = check_image_file(seq.color_paths[0])
            K = P.intrinsics_from_values(
                size, args.fx, args.fy, args.cx, args.cy, Path(args.intrinsics) if args.intrinsics else None
            )
        report = P.prepare_sevenscenes(
            src,
            out,
            cfg,
            stride=args.stride,
            K=K,
            name=args.name,
            motion=motion,
            first=args.first,
            last=args.last,
            phases=args.phases,
        )
    else:
        report = P.prepare_video(
            src,
            out,
            cfg,
            fx=args.fx,
            fy=args.fy,
            cx=args.cx,
            cy=args.cy,
            intrinsics_file=Path(args.intrinsics) if args.intrinsics else None,
            stride=args.stride,
            name=args.name,
            motion=motion,
        )
    for note in report.notes:
        print(f"note: {note}")
    print(report.summary())
    return 0
