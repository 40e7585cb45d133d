"""`sfmwb synth OUT`: generate the synthetic driving world."""

from __future__ import annotations

import argparse

NAME = "synth"
HELP = "generate the synthetic driving world (frames, depth, motion masks, flow, LiDAR, poses)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from workbench.cli_types import finite_float, int_range, output_dir, text
    from workbench.data.sizes import MIN_SIZE, MULTIPLE
    from workbench.data.synth.config import MAX_EGO_TURN_DEG, MAX_FRAMES, MAX_SIDE

    side = int_range(MIN_SIZE, MAX_SIDE, multiple_of=MULTIPLE)
    p.add_argument(
        "out",
        metavar="OUT",
        type=output_dir,
        help="output folder (must be empty or absent unless --overwrite)",
    )
    p.add_argument("--scenes", type=int_range(1, 9999), default=4, help="number of scenes (default 4)")
    p.add_argument(
        "--frames",
        type=int_range(3, MAX_FRAMES),
        default=100,
        help="frames per scene, 10 per second (default 100)",
    )
    p.add_argument("--height", type=side, default=128, help="image height, divisible by 8 (default 128)")
    p.add_argument("--width", type=side, default=416, help="image width, divisible by 8 (default 416)")
    p.add_argument(
        "--moving",
        type=int_range(0, 50),
        default=None,
        help="independently moving objects per scene, cars along and against the ego direction and "
        "people crossing in rotation (default 3; with --motion-mix: its total, or leave it out)",
    )
    p.add_argument(
        "--motion-mix",
        type=text("KIND=N,..."),
        metavar="KIND=N,...",
        default=None,
        help="moving objects by kind instead of the default rotation, e.g. "
        "crossing=2,pedestrian=1,lane-change=1,along=1. Kinds: along (same direction, outer lane), "
        "ahead (ego lane ahead: moves with the camera), oncoming, pedestrian (every second a "
        "cyclist, crossing the road), crossing (a car crossing at an intersection), lane-change. "
        "The last three move across their epipolar lines much of the time (epipolar/ holds the "
        "class per frame). Deterministic per seed",
    )
    p.add_argument(
        "--ego-turn",
        type=finite_float(0.0, MAX_EGO_TURN_DEG),
        default=0.0,
        metavar="DEG",
        help="stretches 10-40 m apart where the ego camera swerves inside its lane (1.25 m) and turns "
        "by up to DEG degrees of yaw, 0 to 30 (default 0: the camera follows the road)",
    )
    p.add_argument(
        "--seed",
        type=int_range(0),
        default=0,
        help="random seed; the same seed gives the same bytes (default 0)",
    )
    p.add_argument(
        "--layout",
        choices=["folders", "kitti-raw", "kitti-odometry"],
        default="folders",
        help="sequence folders with ground truth (default), KITTI raw, or KITTI odometry",
    )
    p.add_argument(
        "--val-scenes",
        type=int_range(0),
        default=None,
        help="scenes held out in val.txt (default 1, 0 for a single scene)",
    )
    p.add_argument("--no-lidar", action="store_true", help="skip the LiDAR scans of the KITTI layouts")
    p.add_argument("--overwrite", action="store_true", help="replace the scenes of an existing output folder")


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from workbench.data.synth import SynthConfig, generate
    from workbench.data.synth.config import parse_motion_mix
    from workbench.errors import WorkbenchError

    mix = parse_motion_mix(args.motion_mix) if args.motion_mix is not None else None
    total = sum(n for _, n in mix) if mix is not None else None
    if mix is not None and args.moving is not None and args.moving != total:
        raise WorkbenchError(
            f"sfmwb synth: --moving {args.moving} differs from the --motion-mix total ({total}); "
            "leave --moving out with a mix"
        )
    cfg = SynthConfig(
        scenes=args.scenes,
        frames=args.frames,
        height=args.height,
        width=args.width,
        moving=args.moving if args.moving is not None else (total if total is not None else 3),
        motion_mix=mix,
        ego_turn_deg=args.ego_turn,
        seed=args.seed,
        layout=args.layout,
        val_scenes=args.val_scenes,
        lidar=False if args.no_lidar else None,
    )
    cfg.validate("sfmwb synth")
    start = time.perf_counter()

    def progress(done: int, total: int) -> None:
        print(f"scene {done}/{total} written", flush=True)

    paths = generate(Path(args.out), cfg, overwrite=args.overwrite, progress=progress)
    seconds = time.perf_counter() - start
    frames = cfg.scenes * cfg.frames
    print(
        f"wrote {len(paths)} scenes x {cfg.frames} frames ({cfg.width}x{cfg.height}, layout {cfg.layout}) "
        f"to {args.out} in {seconds:.1f} s ({frames / seconds:.1f} frames/s)"
    )
    return 0
