"""Configuration of the synthetic driving world (`sfmwb synth`)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from workbench.data.sizes import check_image_size
from workbench.errors import WorkbenchError

__all__ = [
    "LAYOUTS",
    "MAX_SIDE",
    "MAX_PIXELS",
    "MAX_FRAMES",
    "MAX_EGO_TURN_DEG",
    "SynthConfig",
    "parse_motion_mix",
]

LAYOUTS = ("folders", "kitti-raw", "kitti-odometry")
MAX_SIDE = 4096  # pixels: KITTI's frames are 1242x375
MAX_PIXELS = 4 * 10**6  # a frame's float buffers stay in the hundreds of megabytes
MAX_FRAMES = 100_000  # a scene's trajectory is drawn for every frame up front
MAX_EGO_TURN_DEG = 30.0  # a swerve inside the lane: sharper turns would leave it


def parse_motion_mix(text: str, what: str = "--motion-mix") -> tuple[tuple[str, int], ...]:
    """``"crossing=2,pedestrian=1"`` -> (("crossing", 2), ("pedestrian", 1)), kinds checked
    against world.MOTION_KINDS; WorkbenchError naming the bad entry."""
    from workbench.data.synth.world import MOTION_KINDS

    out: dict[str, int] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        kind, eq, count = part.partition("=")
        kind = kind.strip()
        if not eq or kind not in MOTION_KINDS:
            raise WorkbenchError(
                f"{what}: {part!r} is not KIND=COUNT with KIND one of {', '.join(MOTION_KINDS)}"
            )
        try:
            n = int(count)
        except ValueError:
            raise WorkbenchError(f"{what}: count of {kind} must be an integer, got {count!r}") from None
        if kind in out:
            raise WorkbenchError(f"{what}: {kind} given twice")
        out[kind] = n
    if not out:
        raise WorkbenchError(f"{what}: empty (give KIND=COUNT,..., kinds {', '.join(MOTION_KINDS)})")
    return tuple(out.items())


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """What to generate. Every scene is drawn from ``(seed, scene index)``: same config, same bytes."""

    scenes: int = 4
    """Number of scenes (sequences, drives)."""
    frames: int = 100
    """Frames per scene (10 frames per second, as KITTI)."""
    height: int = 128
    """Image height in pixels (divisible by 8, at least 32)."""
    width: int = 416
    """Image width in pixels (divisible by 8, at least 32)."""
    moving: int = 3
    """Independently moving objects per scene (cars along and against the ego direction, people
    crossing the road, in that rotation)."""
    motion_mix: tuple[tuple[str, int], ...] | None = None
    """Moving objects by kind, ((kind, count), ...), kinds in world.MOTION_KINDS (along, ahead,
    oncoming, pedestrian, crossing, lane-change); replaces `moving` (the total is the sum).
    None: the default rotation of `moving` objects, the world of every earlier version."""
    ego_turn_deg: float = 0.0
    """Stretches where the ego camera swerves and turns (yaw) by up to this many degrees (0 = a
    camera that only follows the road, the default world)."""
    seed: int = 0
    """Seed of everything random."""
    layout: Literal["folders", "kitti-raw", "kitti-odometry"] = "folders"
    """On-disk layout: sequence folders with ground truth, KITTI raw, or KITTI odometry."""
    val_scenes: int | None = None
    """Scenes held out for validation (the last ones; val.txt). None: 1 when there are at least
    two scenes, else 0."""
    lidar: bool | None = None
    """Simulate the 64-beam LiDAR. None: only for the KITTI layouts (folders has no place for it)."""
    lidar_azimuths: int = 1024
    """LiDAR columns per revolution (points per scan = 64 x this, before misses)."""

    @property
    def num_val(self) -> int:
        if self.val_scenes is None:
            return 1 if self.scenes >= 2 else 0
        return self.val_scenes

    @property
    def num_moving(self) -> int:
        """Moving objects per scene: the mix's total, else `moving`."""
        return sum(n for _, n in self.motion_mix) if self.motion_mix is not None else self.moving

    @property
    def mix_dict(self) -> dict[str, int] | None:
        return None if self.motion_mix is None else dict(self.motion_mix)

    @property
    def use_lidar(self) -> bool:
        return self.layout != "folders" if self.lidar is None else bool(self.lidar)

    def validate(self, what: str = "synth") -> None:
        """Raise WorkbenchError naming the bad field; nothing is written before this passes."""

        def need_int(name: str, value, low: int, high: int | None = None) -> None:
            if isinstance(value, bool) or not isinstance(value, int):
                raise WorkbenchError(f"{what}: {name} must be an integer, got {value!r}")
            if value < low or (high is not None and value > high):
                bound = f"at least {low}" if high is None else f"between {low} and {high}"
                raise WorkbenchError(f"{what}: {name} must be {bound}, got {value}")

        need_int("scenes", self.scenes, 1, 100 if self.layout == "kitti-odometry" else 9999)
        need_int("frames", self.frames, 3, MAX_FRAMES)
        need_int("moving", self.moving, 0, 50)
        need_int("seed", self.seed, 0)
        if self.motion_mix is not None:
            from workbench.data.synth.world import MOTION_KINDS

            kinds = [k for k, _ in self.motion_mix]
            for kind, count in self.motion_mix:
                if kind not in MOTION_KINDS:
                    raise WorkbenchError(
                        f"{what}: motion mix kind {kind!r} unknown (one of {', '.join(MOTION_KINDS)})"
                    )
                need_int(f"motion mix count of {kind}", count, 0, 50)
            if len(set(kinds)) != len(kinds):
                raise WorkbenchError(f"{what}: motion mix names a kind twice ({', '.join(kinds)})")
            need_int("motion mix total", self.num_moving, 0, 50)
        if isinstance(self.ego_turn_deg, bool) or not isinstance(self.ego_turn_deg, int | float):
            raise WorkbenchError(f"{what}: ego_turn_deg must be a number, got {self.ego_turn_deg!r}")
        if not 0.0 <= self.ego_turn_deg <= MAX_EGO_TURN_DEG:
            raise WorkbenchError(
                f"{what}: ego turn must be between 0 and {MAX_EGO_TURN_DEG:g} degrees, "
                f"got {self.ego_turn_deg}"
            )
        need_int("lidar_azimuths", self.lidar_azimuths, 16)
        if self.layout not in LAYOUTS:
            raise WorkbenchError(f"{what}: layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        check_image_size(self.height, self.width, what)
        if max(self.height, self.width) > MAX_SIDE or self.height * self.width > MAX_PIXELS:
            raise WorkbenchError(
                f"{what}: image size {self.width}x{self.height} is too large (at most {MAX_SIDE} a side "
                f"and {MAX_PIXELS // 10**6} megapixels; the renderer holds several float arrays "
                "of that size a frame)"
            )
        if self.lidar and self.layout == "folders":
            raise WorkbenchError(
                f"{what}: lidar needs a KITTI layout (sequence folders have no place for scans)"
            )
        if self.val_scenes is not None:
            need_int("val_scenes", self.val_scenes, 0)
            if self.val_scenes >= self.scenes:
                raise WorkbenchError(
                    f"{what}: val_scenes ({self.val_scenes}) must be less than scenes ({self.scenes}), "
                    "so that some scenes are left for training"
                )
