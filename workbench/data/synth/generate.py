"""Generate a synthetic dataset: draw each scene, render its frames, write them in a layout."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from workbench.data.synth.config import SynthConfig
from workbench.errors import WorkbenchError
from workbench.geometry_np import relative_pose

__all__ = ["FrameData", "SceneRender", "render_scene", "generate"]


@dataclasses.dataclass
class FrameData:
    """Everything written for one frame.

    rgb (H, W, 3) uint8; depth (H, W) float32 z-depth metres, 0 = sky; motion (H, W) uint16 ids;
    flow_next / flow_prev (H, W, 2) float32 or None at the ends; pose (4, 4) T_world_cam with the
    world frame = camera at frame 0; lidar (P, 4) float32 velodyne-frame x, y, z, reflectance or None;
    epipolar_next / epipolar_prev: the pair's workbench.data.epipolar_truth.EpipolarTruth (with
    the flows; None where they are).
    """

    rgb: np.ndarray
    depth: np.ndarray
    motion: np.ndarray
    flow_next: np.ndarray | None
    flow_prev: np.ndarray | None
    pose: np.ndarray
    lidar: np.ndarray | None
    epipolar_next: object | None = None
    epipolar_prev: object | None = None


@dataclasses.dataclass
class SceneRender:
    """One scene ready to render: its layout, renderer and K (3, 3)."""

    layout: object
    renderer: object
    K: np.ndarray
    cfg: SynthConfig

    def frame(self, i: int, lidar_dirs: np.ndarray | None = None, flow: bool = True) -> FrameData:
        """Render frame i with its flows (unless `flow` is False) and a LiDAR scan when
        `lidar_dirs` is given."""
        from workbench.data.epipolar_truth import compute_epipolar_truth
        from workbench.data.synth.lidar import scan

        r = self.renderer
        T = self.layout.T_world_cam
        n = len(T)
        f = r.render(i)
        flow_next = r.flow(i, i + 1, f.depth, f.motion) if flow and i + 1 < n else None
        flow_prev = r.flow(i, i - 1, f.depth, f.motion) if flow and i > 0 else None

        def truth(fl, j):
            return (
                None
                if fl is None
                else compute_epipolar_truth(fl, f.motion, relative_pose(T[i], T[j]), self.K)
            )

        return FrameData(
            rgb=f.rgb,
            depth=f.depth,
            motion=f.motion,
            flow_next=flow_next,
            flow_prev=flow_prev,
            pose=relative_pose(T[i], T[0]),  # T_first_i
            lidar=scan(r, i, lidar_dirs) if lidar_dirs is not None else None,
            epipolar_next=truth(flow_next, i + 1),
            epipolar_prev=truth(flow_prev, i - 1),
        )

    def frames(self, workers: int = 2, flow: bool = True) -> Iterator[FrameData]:
        """All frames in order. Up to `workers` frames ahead are rendered in worker threads while
        the caller writes the current one (ray casting, numpy and the image encoders release the
        GIL). Every frame is computed independently, so the output is the same as rendering in
        sequence. `flow` False skips the flows (the KITTI layouts do not write them)."""
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        from workbench.data.synth.lidar import beam_directions

        dirs = beam_directions(self.cfg.lidar_azimuths) if self.cfg.use_lidar else None
        n = len(self.layout.T_world_cam)
        with ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="synth-render") as pool:
            pending: deque = deque()
            for i in range(n):
                while len(pending) < max(1, workers) and i + len(pending) < n:
                    pending.append(pool.submit(self.frame, i + len(pending), dirs, flow))
                yield pending.popleft().result()


def render_scene(cfg: SynthConfig, index: int, atlas=None) -> SceneRender:
    """Build scene `index` of `cfg` (drawn from the seed sequence [seed, index]) and its renderer."""
    from workbench.data.synth.render import Renderer, intrinsics
    from workbench.data.synth.textures import build_atlas
    from workbench.data.synth.world import build_scene

    atlas = atlas if atlas is not None else build_atlas(cfg.seed)
    layout = build_scene(
        np.random.default_rng([cfg.seed, index]), cfg.frames, cfg.moving, cfg.mix_dict, cfg.ego_turn_deg
    )
    K = intrinsics(cfg.height, cfg.width)
    return SceneRender(layout, Renderer(layout, K, cfg.height, cfg.width, atlas), K, cfg)


SPLIT_FILES = ("train.txt", "val.txt", "test_files.txt")


def _own_name(name: str) -> bool:
    """The names synth writes into a dataset root (its build folder, its scenes)."""
    import re

    return name == "synth" or re.fullmatch(r"synth_\d{3,}", name) is not None


def generate(
    out: str | Path,
    cfg: SynthConfig,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write `cfg.scenes` scenes under `out` in `cfg.layout`; return the scene folders.

    Refuses a non-empty `out` unless `overwrite` (then scenes of the same names are replaced
    and those of an earlier, larger dataset removed). The whole dataset is built in a hidden
    temporary folder inside `out` (``.synth.PID.XXXX.partial``) and moved into place only once
    complete, the split files last: an error (a full disk) or Ctrl-C leaves `out` as it was, and
    what a killed run left behind is removed by the next one. `progress(scene, scenes)` is
    called after each scene.
    """
    import os
    import shutil
    import tempfile

    from workbench.atomic import remove_stale_temporaries, write_error
    from workbench.data.synth.textures import build_atlas
    from workbench.data.synth.writers import LAYOUT_CLASSES

    cfg.validate()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError(f"{out}: exists and is not a folder")
    if out.is_dir():
        remove_stale_temporaries(out, _own_name)  # the build folder of a killed run
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise WorkbenchError(
            f"{out}: folder exists and is not empty (pass --overwrite to replace its scenes)"
        )
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        build = Path(tempfile.mkdtemp(prefix=f".synth.{os.getpid()}.", suffix=".partial", dir=out))
    except OSError as e:
        raise write_error(out, e) from None
    try:
        atlas = build_atlas(cfg.seed)
        writer = None
        paths = []
        for k in range(cfg.scenes):
            scene = render_scene(cfg, k, atlas)
            if writer is None:
                writer = LAYOUT_CLASSES[cfg.layout](build, scene.K, cfg.height, cfg.width, False)
            path = writer.write_scene(k, scene.frames(flow=cfg.layout == "folders"))
            paths.append(out / path.relative_to(build))
            if progress is not None:
                progress(k + 1, cfg.scenes)
        writer.finish(cfg.num_val)
        _move_into(build, out)
        if overwrite:
            writer.remove_stale(out)
    except BaseException as e:
        shutil.rmtree(build, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # absent before, absent again (unless something else appeared)
        if isinstance(e, OSError):
            raise write_error(out, e) from None
        if isinstance(e, WorkbenchError) and str(build) in str(e):
            raise WorkbenchError(str(e).replace(str(build), str(out))) from None
        raise
    shutil.rmtree(build, ignore_errors=True)
    return paths


def _move_into(build: Path, out: Path) -> None:
    """Move every entry of `build` into `out` (replacing entries of the same name), the split
    files last, so that a dataset with split files is always complete."""
    import os
    import shutil

    entries = sorted(build.iterdir(), key=lambda p: (p.name in SPLIT_FILES, p.name))
    for src in entries:
        dest = out / src.name
        if dest.exists():
            old = out / f".{src.name}.{os.getpid()}.old.partial"
            os.replace(dest, old)
            os.replace(src, dest)
            if old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink(missing_ok=True)
        else:
            os.replace(src, dest)
