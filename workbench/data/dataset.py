"""The torch dataset of training snippets (batch keys in DEVELOPERS.md), with augmentation.

Each item is one snippet of a sequence-folder scene (``workbench.data.snippets``): the target,
its sources in temporal order, K, the five-point E of every (target, source) pair (from the
per-scene cache of ``workbench.fivepoint``) and, where the scenes have them, ground-truth depth,
moving-object ids and relative poses.

Images are resized to the network size (``height x width``) and K with them. With ``augment``
the whole snippet is scaled by one random factor in ``[1, scale_max]`` and cropped back to
``height x width`` at one random offset (SfMLearner's scale-and-crop; with ``scale_per_axis``
one factor for x and one for y, as SfmLearner-Pytorch draws them), K updated with
``scale_intrinsics`` / ``crop_intrinsics``. Normalised coordinates ``K^-1 p`` of a scene point do
not change under that, so a five-point E (and a ground-truth E) stays valid as it is. With
``flip`` as well, half the snippets are mirrored left-right (SfmLearner-Pytorch's augmentation):
the images, depth and motion ids, and the world with them, so K gets ``flip_intrinsics``, the
ground-truth poses ``mirror_pose_x`` and E ``mirror_essential_x`` (the pose net sees a mirrored
video and must predict the mirrored motion). ``flipped`` says which items were.

Randomness: an item is addressed either by its index (no augmentation randomness: the
crop is drawn from ``(seed, index)``) or by ``(index, epoch)`` from :class:`ResumableSampler`;
the augmentation is drawn from ``(seed, epoch, index)``, so it does not depend on worker
processes, their number, or where a resumed run picks up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.utils.data

from workbench.data.caches import E_SOURCES, load_essential_cache, load_flow_cache
from workbench.data.folders import SceneData, check_scene_images, list_scenes, read_image
from workbench.data.resize import resize_image, resize_nearest
from workbench.data.snippets import check_snippet_options, snippet_targets, source_offsets
from workbench.errors import WorkbenchError
from workbench.flow_kernels import flow_epipolar_residual
from workbench.geometry import (
    crop_intrinsics,
    essential_from_pose,
    flip_intrinsics,
    mirror_essential_x,
    mirror_pose_x,
    relative_pose,
    scale_intrinsics,
)

__all__ = ["AugmentParams", "draw_augmentation", "SnippetDataset", "ResumableSampler", "image_size_of"]


def image_size_of(path: Path) -> tuple[int, int]:
    """(H, W) of an image file, read from its header only."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            w, h = im.size
    except Exception as e:  # PIL raises many types for damaged files
        raise WorkbenchError(f"{path}: unreadable image ({e})") from None
    return h, w


@dataclasses.dataclass(frozen=True)
class AugmentParams:
    """Resize the original (H0, W0) image to (scaled_h, scaled_w), then crop (height, width) at (x0, y0)."""

    scaled_h: int
    scaled_w: int
    x0: int
    y0: int
    flip: bool = False  # mirror left-right after the crop


def draw_augmentation(
    rng: np.random.Generator | None,
    height: int,
    width: int,
    scale_max: float,
    flip: bool = False,
    per_axis: bool = False,
) -> AugmentParams:
    """One random scale in [1, scale_max] (with `per_axis`: one for x, then one for y, as
    SfmLearner-Pytorch's RandomScaleCrop draws them, so the aspect ratio changes too) and a crop
    offset, then (with `flip`) a coin for the mirror; rng None: no augmentation. The flip is
    drawn last, and one scale is one draw, so that the crops of a run without them stay what
    they were."""
    if rng is None:
        return AugmentParams(height, width, 0, 0)
    sh, sw, x0, y0 = height, width, 0, 0
    if scale_max > 1.0:
        if per_axis:
            sx, sy = (float(v) for v in rng.uniform(1.0, scale_max, 2))
        else:
            sx = sy = float(rng.uniform(1.0, scale_max))
        sh, sw = int(round(height * sy)), int(round(width * sx))
        x0 = int(rng.integers(0, sw - width + 1))
        y0 = int(rng.integers(0, sh - height + 1))
    mirror = bool(flip and rng.random() < 0.5)
    return AugmentParams(sh, sw, x0, y0, mirror)


def _intrinsics_after(K: np.ndarray, h0: int, w0: int, p: AugmentParams, width: int) -> np.ndarray:
    Kt = torch.as_tensor(K, dtype=torch.float64)
    Kt = crop_intrinsics(scale_intrinsics(Kt, p.scaled_w / w0, p.scaled_h / h0), p.x0, p.y0)
    return (flip_intrinsics(Kt, width) if p.flip else Kt).numpy()


def _apply(img: np.ndarray, p: AugmentParams, height: int, width: int, nearest: bool = False) -> np.ndarray:
    """Resize (half-pixel aligned, as scale_intrinsics assumes), crop, mirror."""
    resize = resize_nearest if nearest else resize_image
    img = resize(img, p.scaled_h, p.scaled_w)
    img = img[p.y0 : p.y0 + height, p.x0 : p.x0 + width]
    return img[:, ::-1] if p.flip else img


class SnippetDataset(torch.utils.data.Dataset):
    """Snippets of the scenes of `root`'s `split` (train.txt / val.txt; None: every scene folder).

    essential: join the five-point cache (the epipolar variants); a missing cache raises a
        WorkbenchError telling the user to run `sfmwb essential`. False: E_ts zeros, E_valid False.
    flow: join the DIS flow cache (`sfmwb flow`) as ``flow_residual`` (S, 1, H, W) (ours-flow).
    essential_from_poses: without the cache, E_ts from the ground-truth poses where the scenes
        have them, for the diagnostics of a recording (a variant whose loss uses E has the cache).
        ``E_source`` (an index into workbench.data.caches.E_SOURCES) says where E came from.
    ground_truth: add gt_depth / gt_motion / gt_T_src_tgt where every scene has them (depth: a
        scene has it when any frame has a depth file; a target frame without one gets an all-zero
        gt_depth, 0 being "no reading" as on disk).
    """

    def __init__(
        self,
        root: str | Path,
        split: str | None,
        height: int,
        width: int,
        length: int = 3,
        stride: int = 1,
        augment: bool = False,
        scale_max: float = 1.15,
        scale_per_axis: bool = False,
        flip: bool = False,
        essential: bool = False,
        ground_truth: bool = True,
        seed: int = 0,
        scenes: Sequence[SceneData] | None = None,
        essential_from_poses: bool = False,
        flow: bool = False,
    ):
        check_snippet_options(length, stride)
        self.root = Path(root)
        self.split = split
        self.height, self.width = int(height), int(width)
        self.length, self.stride = length, stride
        self.offsets = source_offsets(length, stride)
        self.augment, self.scale_max, self.flip = augment, float(scale_max), bool(flip)
        self.scale_per_axis = bool(scale_per_axis)
        self.seed = int(seed)
        self.scenes: list[SceneData] = list(scenes) if scenes is not None else list_scenes(self.root, split)
        self.sizes: list[tuple[int, int]] = []
        for scene in self.scenes:
            self.sizes.append(self._scene_size(scene))
        self.items: list[tuple[int, int]] = [
            (si, t) for si, sc in enumerate(self.scenes) for t in snippet_targets(len(sc), length, stride)
        ]
        if not self.items:
            counts = ", ".join(f"{sc.name}: {len(sc)}" for sc in self.scenes[:5])
            where = f"{self.root}" + (f" ({split}.txt)" if split else "")
            raise WorkbenchError(
                f"{where}: no snippets of length {length} and stride {stride} "
                f"(each needs {(length - 1) * stride + 1} frames; frames per scene: {counts})"
            )
        self.caches = None
        if essential:
            self.caches = [load_essential_cache(sc, length, stride) for sc in self.scenes]
        self.has_depth = ground_truth and all(sc.has_depth for sc in self.scenes)
        self.has_motion = ground_truth and all(sc.has_motion for sc in self.scenes)
        self.has_poses = ground_truth and all(sc.poses is not None for sc in self.scenes)
        self.E_from_poses = self.caches is None and essential_from_poses
        self.flow_caches = None
        if flow:
            if self.caches is None:
                raise ValueError("flow=True needs essential=True: the flow residual is measured against E")
            self.flow_caches = [load_flow_cache(sc, length, stride) for sc in self.scenes]

    @staticmethod
    def _scene_size(scene: SceneData) -> tuple[int, int]:
        """The one image size of a scene (its K holds for it). Every frame is checked (whole
        file, one size) so that a damaged or odd one is named before training starts."""
        return check_scene_images(scene)

    def __len__(self) -> int:
        return len(self.items)

    def describe(self, i: int) -> tuple[str, str]:
        """(scene name, target frame stem) of item i."""
        si, t = self.items[i]
        return self.scenes[si].name, self.scenes[si].frame_stem(t)

    def _read(self, scene: SceneData, i: int, size: tuple[int, int]) -> np.ndarray:
        img = read_image(scene.image_paths[i])
        if img.shape[:2] != size:
            raise WorkbenchError(
                f"{scene.image_paths[i]}: image size {img.shape[1]}x{img.shape[0]} differs "
                f"from the scene's {size[1]}x{size[0]}"
            )
        return img

    def _flow_residual(self, si: int, t: int, sources: list[int], E, valid, p: AugmentParams) -> torch.Tensor:
        """(S, 1, H, W) Sampson px of each pixel's DIS flow correspondence to the five-point line of
        its pair (0 where the pair has no E), in the augmented frame: resized and cropped like the
        images, its pixels scaled with them; a distance, so the mirror leaves it as it is."""
        scene = self.scenes[si]
        h0, w0 = self.sizes[si]
        maps = []
        for k, s in enumerate(sources):
            if valid[k]:
                r = flow_epipolar_residual(self.flow_caches[si].for_pair(t, s), E[k].numpy(), scene.K)
                r = np.nan_to_num(r, nan=0.0) * (p.scaled_w / w0)
            else:
                r = np.zeros((h0, w0), np.float32)
            maps.append(np.ascontiguousarray(_apply(r, p, self.height, self.width), dtype=np.float32))
        return torch.from_numpy(np.stack(maps))[:, None]

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        if isinstance(key, (tuple, list)):
            index, epoch = int(key[0]), int(key[1])
        else:
            index, epoch = int(key), 0
        si, t = self.items[index]
        scene = self.scenes[si]
        h0, w0 = self.sizes[si]
        rng = np.random.default_rng([self.seed, epoch, index]) if self.augment else None
        p = draw_augmentation(rng, self.height, self.width, self.scale_max, self.flip, self.scale_per_axis)
        sources = [t + o for o in self.offsets]

        def image(i: int) -> torch.Tensor:
            img = _apply(self._read(scene, i, (h0, w0)), p, self.height, self.width)
            return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 127.5 - 1.0

        K = _intrinsics_after(scene.K, h0, w0, p, self.width)
        out: dict[str, Any] = {
            "tgt_img": image(t),
            "src_imgs": torch.stack([image(s) for s in sources]),
            "K": torch.from_numpy(K).float(),
        }
        S = len(sources)
        if self.caches is not None:
            E, valid = self.caches[si].for_snippet(t, sources)
            E = torch.from_numpy(np.ascontiguousarray(E, dtype=np.float32))
            out["E_ts"] = mirror_essential_x(E) if p.flip else E
            out["E_valid"] = torch.from_numpy(np.asarray(valid, dtype=bool))
            out["E_source"] = torch.tensor(E_SOURCES.index("five-point cache"))
            if self.flow_caches is not None:
                out["flow_residual"] = self._flow_residual(si, t, sources, E, valid, p)
        elif self.E_from_poses and scene.poses is not None:
            P = torch.from_numpy(scene.poses)
            T = relative_pose(P[t].expand(S, 4, 4), P[sources]).float()
            E = essential_from_pose(mirror_pose_x(T) if p.flip else T)
            out["E_ts"] = E
            out["E_valid"] = E.flatten(1).abs().sum(1) > 0  # no translation: no epipolar constraint
            out["E_source"] = torch.tensor(E_SOURCES.index("ground-truth poses"))
        else:
            out["E_ts"] = torch.zeros(S, 3, 3)
            out["E_valid"] = torch.zeros(S, dtype=torch.bool)
            out["E_source"] = torch.tensor(E_SOURCES.index("none"))
        if self.has_depth:
            # a target without a depth file (sensors that read a subset of frames) gets zeros,
            # the "no reading" value, so every batch has the same keys
            raw = scene.read_depth(t) if scene.has_depth_at(t) else np.zeros((h0, w0), np.float32)
            d = _apply(raw, p, self.height, self.width, nearest=True)
            out["gt_depth"] = torch.from_numpy(np.ascontiguousarray(d, dtype=np.float32))[None]
        if self.has_motion:
            m = _apply(scene.read_motion(t).astype(np.int32), p, self.height, self.width, nearest=True)
            out["gt_motion"] = torch.from_numpy(np.ascontiguousarray(m, dtype=np.int64))[None]
        if self.has_poses:
            P = torch.from_numpy(scene.poses)
            T = relative_pose(P[t].expand(S, 4, 4), P[sources]).float()
            out["gt_T_src_tgt"] = mirror_pose_x(T) if p.flip else T
        out["flipped"] = torch.tensor(p.flip)
        out["scene_index"] = torch.tensor(si, dtype=torch.int64)
        out["tgt_index"] = torch.tensor(t, dtype=torch.int64)
        return out


class ResumableSampler(torch.utils.data.Sampler):
    """Shuffled data order that a resumed run continues exactly, split across processes.

    Each epoch's order is torch's DistributedSampler permutation for (seed, epoch) (one process:
    num_replicas=1), so every process sees its own share. :meth:`set_epoch` with `start_batch`
    skips the batches a run already consumed. Yields ``(index, epoch)`` keys for
    :class:`SnippetDataset` (the epoch seeds the augmentation).
    """

    def __init__(self, n: int, batch_size: int, seed: int = 0, rank: int = 0, world_size: int = 1):
        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.rank, self.world_size = rank, world_size
        self.epoch, self.start_batch = 0, 0
        per_rank = -(-n // world_size)
        self.batches_per_epoch = per_rank // batch_size
        if self.batches_per_epoch == 0:
            raise WorkbenchError(
                f"{n} training snippets are fewer than one batch of {batch_size} per process "
                f"({world_size} process{'es' if world_size > 1 else ''}); lower --batch-size or add data"
            )

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        self.epoch, self.start_batch = int(epoch), int(start_batch)

    def _order(self) -> list[int]:
        ds = torch.utils.data.distributed.DistributedSampler(
            range(self.n), num_replicas=self.world_size, rank=self.rank, shuffle=True, seed=self.seed
        )
        ds.set_epoch(self.epoch)
        return list(ds)[: self.batches_per_epoch * self.batch_size]

    def __iter__(self) -> Iterator[tuple[int, int]]:
        order = self._order()[self.start_batch * self.batch_size :]
        return iter([(i, self.epoch) for i in order])

    def __len__(self) -> int:
        return (self.batches_per_epoch - self.start_batch) * self.batch_size
