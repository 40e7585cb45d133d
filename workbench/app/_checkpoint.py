"""Predictions of a checkpoint for the app: depth for every frame, poses for every snippet, and
the objective's own maps (epipolar weight, explainability) at each snippet target.

Runs the networks through ``workbench.inference`` and the maps through
``losses.objective.compute_objective`` with the checkpoint's variant, so what the app shows is
what the loss saw. Images go in at the model's input size; outputs are resized (bilinear) to the
dataset's image size for display.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from workbench.data.folders import SceneData
from workbench.errors import WorkbenchError

__all__ = ["predict_scene_with_checkpoint"]

BATCH = 4


@functools.lru_cache(maxsize=4)
def _model(path: str, mtime_ns: int):
    from workbench.inference import load_model

    return load_model(path, device="cpu")


def _resize(x: np.ndarray, H: int, W: int) -> np.ndarray:
    """(h, w) -> (H, W) bilinear."""
    if x.shape == (H, W):
        return x.astype(np.float32)
    return cv2.resize(x.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)


def predict_scene_with_checkpoint(path: Path, scene: SceneData, offsets: Sequence[int], progress):
    import torch

    from losses.objective import compute_objective
    from losses.variants import variant_config
    from workbench.app.sources import RawPredictions, essential_for_scene
    from workbench.evaluation.moving import source_mean
    from workbench.geometry import scale_intrinsics
    from workbench.inference import images_to_tensor

    model = _model(str(path), Path(path).stat().st_mtime_ns)
    if model.num_views != len(offsets) + 1:
        raise WorkbenchError(
            f"{path}: the pose net takes snippets of {model.num_views} frames; the app was started with "
            f"{len(offsets) + 1} (use --snippet-length {model.num_views})"
        )
    try:
        cfg = variant_config(model.variant)
    except WorkbenchError:
        cfg = None  # an imported checkpoint of an unknown variant: no objective maps
    n = len(scene)
    imgs = [scene.read_image(i) for i in range(n)]
    H, W = imgs[0].shape[:2]
    h, w = model.height, model.width
    S = len(offsets)
    depth = np.full((n, H, W), np.nan, np.float32)
    T_all = np.full((n, S, 4, 4), np.nan)
    weight = np.full((n, H, W), np.nan, np.float32) if cfg is not None else None
    expl = np.full((n, H, W), np.nan, np.float32) if model.has_explainability else None

    bar = progress(f"depth {scene.name}", n)
    for i0 in range(0, n, BATCH):
        d = model.predict_depth(imgs[i0 : i0 + BATCH], batch_size=BATCH)
        for k in range(len(d)):
            depth[i0 + k] = _resize(d[k], H, W)
        bar.update(len(d))
    bar.close()

    E_scene, _ = essential_for_scene(scene, offsets)
    K = torch.as_tensor(scale_intrinsics(torch.as_tensor(scene.K), w / W, h / H), dtype=torch.float32)
    targets = [t for t in range(n) if 0 <= t + min(offsets) and t + max(offsets) < n]
    bar = progress(f"poses and maps {scene.name}", len(targets))
    with torch.no_grad():
        for t in targets:
            frames = [t + o for o in offsets]
            mid = S // 2
            snippet = [imgs[f] for f in frames[:mid]] + [imgs[t]] + [imgs[f] for f in frames[mid:]]
            x = images_to_tensor(snippet, h, w)  # (L, 3, h, w)
            tgt = x[mid : mid + 1]
            srcs = torch.cat([x[:mid], x[mid + 1 :]]).unsqueeze(0)  # (1, S, 3, h, w)
            out = model.pose_net(tgt, srcs)
            pose, masks = (out[0], out[1]) if isinstance(out, tuple) else (out, None)
            from workbench.geometry import pose_vec_to_mat

            T = pose_vec_to_mat(pose.double())[0]  # (S, 4, 4)
            T_all[t] = T.numpy()
            if masks is not None and expl is not None:
                expl[t] = _resize(masks[0][0].mean(0).numpy(), H, W)
            if cfg is not None:
                disps = model.depth_net(tgt)
                if E_scene is not None:
                    E = np.nan_to_num(E_scene[t])
                    ok = np.isfinite(E_scene[t]).all((1, 2))
                else:
                    E, ok = np.zeros((S, 3, 3)), np.zeros(S, bool)
                use_masks = masks if cfg.weighting == "explainability" else None
                if cfg.weighting == "explainability" and masks is None:
                    cfg_t = variant_config("sfmlearner-noexp")
                else:
                    cfg_t = cfg
                obj = compute_objective(
                    cfg_t,
                    tgt,
                    srcs,
                    disps,
                    T.float()[None],
                    K[None],
                    torch.as_tensor(E, dtype=torch.float32)[None],
                    torch.as_tensor(ok)[None],
                    use_masks,
                )
                wmap = obj.maps["epipolar_weight"][0, :, 0].numpy()  # (S, h, w)
                valid = obj.maps["valid"][0, :, 0].numpy()
                mean, any_valid = source_mean(wmap, valid)
                weight[t] = _resize(np.where(any_valid, mean, np.nan), H, W)
            bar.update(1)
    bar.close()
    return RawPredictions(depth=depth, T_src_tgt=T_all, epi_weight=weight, explainability=expl)
