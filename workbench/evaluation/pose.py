"""Pose evaluation: snippet ATE and ATDE (method.md section 6).

Snippet ATE. Every pose of an n-frame snippet is expressed relative to the snippet's first
frame; the predicted positions are shifted so that the first ones coincide, one scale
``s = sum(gt . pred) / sum(pred . pred)`` is fitted over the snippet, and

- ``ate`` (SfMLearner's number, reported for comparability): ``sqrt(sum_i ||s pred_i - gt_i||^2) / n``
  (not an RMSE: the square root is of the sum, and the first pose always has zero error),
- ``ate_rmse`` (the true RMSE): ``sqrt(sum_i ||s pred_i - gt_i||^2 / n)``.

ATDE. For each (target, source) pair, the angle in radians between the predicted and the true
translation direction of ``T_src_tgt``, with no scale; the same for the five-point algorithm.

Baseline. Beside each pair's ATDE, how far the camera truly moved between the two frames: the
length in metres of the true ``T_src_tgt`` translation (``baseline_m``) and the angle of its
rotation (``rotation_rad``). A direction from a short baseline rests on little parallax, so the
five-point ATDE of a slow start is large while that of driving at speed is small: the binned
summaries (:func:`binned_atde`, edges :data:`BASELINE_EDGES_M` and :data:`ROTATION_EDGES_RAD`)
say where each method's error comes from.

Reference predictors (:func:`reference_snippet`): what a snippet ATE or ATDE is worth against
poses that look at no image: ``zero_motion`` (every pose the identity; no direction, so no ATDE)
and ``constant_forward`` (no rotation, one unit along +z, the camera's optical axis, per frame:
a car driving straight ahead).

Predicted snippets come as SfMLearner's ``T_first_i`` (camera i to the snippet's first camera);
their files are read and written by :mod:`workbench.evaluation.predictions`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from workbench.geometry_np import invert_pose, least_squares_scale, src_tgt_from_snippet

__all__ = [
    "snippet_positions",
    "snippet_ate",
    "translation_angle",
    "rotation_angle",
    "pair_motion",
    "BASELINE_EDGES_M",
    "ROTATION_EDGES_RAD",
    "binned_atde",
    "reference_snippet",
    "REFERENCE_PREDICTORS",
    "SnippetResult",
    "evaluate_snippet",
    "summarize",
    "summarize_pairs",
    "pair_rows",
    "chain_snippets",
]

# Bin edges of the baseline summaries: a 1-2-5 series covering a handheld camera at a frame
# stride (centimetres) to a car at speed over two frames (metres); the last bin is open.
BASELINE_EDGES_M = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, float("inf"))
ROTATION_EDGES_RAD = tuple(np.radians([0.0, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0])) + (float("inf"),)
REFERENCE_PREDICTORS = ("zero_motion", "constant_forward")


def snippet_positions(T_world_cam: np.ndarray) -> np.ndarray:
    """Positions of a snippet's cameras in the first camera's frame.

    T_world_cam: (n, 4, 4) camera-to-world (or camera-to-anything) -> (n, 3); row 0 is zero.
    """
    T_first = invert_pose(T_world_cam[0])[None] @ T_world_cam
    xyz = T_first[:, :3, 3].copy()
    xyz[0] = 0.0  # exactly: T^-1 T leaves ~1e-15 there, which a zero prediction would fit a scale to
    return xyz


def snippet_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> tuple[float, float, float]:
    """gt_xyz, pred_xyz: (n, 3) positions relative to the first frame -> (ate, ate_rmse, scale).

    The predicted first position is moved onto the true one, one least-squares scale is fitted,
    then ``ate = sqrt(sum e^2) / n`` (SfMLearner) and ``ate_rmse = sqrt(sum e^2 / n)``.
    """
    gt = np.asarray(gt_xyz, dtype=np.float64)
    pred = np.asarray(pred_xyz, dtype=np.float64)
    if gt.shape != pred.shape or gt.ndim != 2 or gt.shape[1] != 3:
        raise ValueError(f"gt and pred must both be (n, 3), got {gt.shape} and {pred.shape}")
    pred = pred + (gt[0] - pred[0])[None]
    # a prediction of no motion (rounding-level positions) has no scale to fit: 0, not 1e12
    tiny = 1e-20 * max(float(np.sum(gt**2)), 1e-300)
    scale = least_squares_scale(pred, gt, min_denominator=tiny)
    scale = 0.0 if scale is None else scale
    sq = float(np.sum((scale * pred - gt) ** 2))
    n = gt.shape[0]
    return float(np.sqrt(sq) / n), float(np.sqrt(sq / n)), scale


def translation_angle(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) between translation directions. t_pred, t_gt: (..., 3) -> (...).
    NaN where either vector is zero (no direction)."""
    a = np.asarray(t_pred, dtype=np.float64)
    b = np.asarray(t_gt, dtype=np.float64)
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(a * b, -1) / (na * nb)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where((na > 0) & (nb > 0), ang, np.nan)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) of rotation matrices, each first replaced by its nearest
    rotation. R: (..., 3, 3) -> (...)."""
    R = np.asarray(R, dtype=np.float64)
    # the nearest rotation first: recorded poses drift off orthonormal (7-Scenes' by ~3e-4, which
    # moves a trace-based angle by about a degree)
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    # atan2(sin, cos) rather than arccos(cos): arccos loses the small angles of neighbouring frames
    # (cos within 1e-7 of 1 leaves ~5e-4 rad of noise)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    axis = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    return np.arctan2(np.linalg.norm(axis, axis=-1) / 2.0, cos)


def pair_motion(T_world_gt: np.ndarray, target_index: int) -> tuple[np.ndarray, np.ndarray]:
    """The true motion of each (target, source) pair of a snippet.

    T_world_gt: (n, 4, 4) camera-to-world poses -> (baseline_m (n-1,), rotation_rad (n-1,)): the
    length of the translation of T_src_tgt (the distance between the two camera centres) and the
    angle of its rotation, sources in temporal order without the target.
    """
    T_src_tgt = src_tgt_from_snippet(invert_pose(T_world_gt[0])[None] @ T_world_gt, target_index)
    return np.linalg.norm(T_src_tgt[:, :3, 3], axis=-1), rotation_angle(T_src_tgt[:, :3, :3])


def reference_snippet(name: str, n: int) -> np.ndarray:
    """(n, 4, 4) T_first_i of a reference predictor that looks at no image (REFERENCE_PREDICTORS):
    'zero_motion' (identities) or 'constant_forward' (camera i at (0, 0, i), no rotation)."""
    if name not in REFERENCE_PREDICTORS:
        raise ValueError(f"unknown reference predictor {name!r}; one of {', '.join(REFERENCE_PREDICTORS)}")
    T = np.tile(np.eye(4), (n, 1, 1))
    if name == "constant_forward":
        T[:, 2, 3] = np.arange(n, dtype=np.float64)
    return T


@dataclasses.dataclass(frozen=True)
class SnippetResult:
    """One snippet: its scene and frames (first..last), the target's position in it, and the numbers.

    atde: per source (n-1,) radians for the network (NaN where not predicted);
    atde_five_point: per source, NaN where the five-point algorithm gave nothing usable;
    baseline_m, rotation_rad: per source, the true motion of the pair (:func:`pair_motion`).
    """

    scene: str
    frames: tuple[int, ...]
    target_index: int
    ate: float
    ate_rmse: float
    scale: float
    atde: tuple[float, ...]
    atde_five_point: tuple[float, ...]
    baseline_m: tuple[float, ...] = ()
    rotation_rad: tuple[float, ...] = ()

    @property
    def pairs(self) -> list[tuple[int, int]]:
        """(target frame, source frame) per source, in the order of atde."""
        tgt = self.frames[self.target_index]
        return [(tgt, f) for k, f in enumerate(self.frames) if k != self.target_index]

    def to_json(self) -> dict:
        def clean(v):
            return None if not np.isfinite(v) else float(v)

        return {
            "scene": self.scene,
            "frames": list(self.frames),
            "target_index": self.target_index,
            "ate": clean(self.ate),
            "ate_rmse": clean(self.ate_rmse),
            "scale": clean(self.scale),
            "atde": [clean(v) for v in self.atde],
            "atde_five_point": [clean(v) for v in self.atde_five_point],
            "baseline_m": [clean(v) for v in self.baseline_m],
            "rotation_rad": [clean(v) for v in self.rotation_rad],
        }


def evaluate_snippet(
    scene: str,
    frames: Sequence[int],
    T_world_gt: np.ndarray,
    T_first_pred: np.ndarray | None,
    target_index: int,
    five_point_t: np.ndarray | None = None,
) -> SnippetResult:
    """Score one snippet.

    T_world_gt: (n, 4, 4) true camera-to-world poses; T_first_pred: (n, 4, 4) predicted poses
    relative to the first frame, or None (five-point only); five_point_t: (n-1, 3) the five-point
    T_src_tgt translations per source (NaN rows where unusable), or None.
    """
    n = len(frames)
    if T_world_gt.shape != (n, 4, 4):
        raise ValueError(f"T_world_gt must be ({n}, 4, 4), got {T_world_gt.shape}")
    gt_src_tgt = src_tgt_from_snippet(invert_pose(T_world_gt[0])[None] @ T_world_gt, target_index)
    nan = np.full(n - 1, np.nan)
    if T_first_pred is not None:
        if T_first_pred.shape != (n, 4, 4):
            raise ValueError(f"T_first_pred must be ({n}, 4, 4), got {T_first_pred.shape}")
        ate, rmse, scale = snippet_ate(snippet_positions(T_world_gt), T_first_pred[:, :3, 3])
        pred_src_tgt = src_tgt_from_snippet(T_first_pred, target_index)
        atde = translation_angle(pred_src_tgt[:, :3, 3], gt_src_tgt[:, :3, 3])
    else:
        ate = rmse = scale = float("nan")
        atde = nan
    fp = nan if five_point_t is None else translation_angle(five_point_t, gt_src_tgt[:, :3, 3])
    baseline, rotation = pair_motion(T_world_gt, target_index)
    return SnippetResult(
        scene=scene,
        frames=tuple(int(f) for f in frames),
        target_index=target_index,
        ate=ate,
        ate_rmse=rmse,
        scale=scale,
        atde=tuple(float(v) for v in atde),
        atde_five_point=tuple(float(v) for v in fp),
        baseline_m=tuple(float(v) for v in baseline),
        rotation_rad=tuple(float(v) for v in rotation),
    )


def _nanmean(values: list[float]) -> float | None:
    v = np.array(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _nanstd(values: list[float]) -> float | None:
    v = np.array(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.std()) if v.size else None


def summarize(results: Sequence[SnippetResult]) -> dict:
    """Means over snippets (ATE, its std, true RMSE) and over pairs (ATDE of network and five-point).
    A mean with nothing to average is None. ``atde_mean`` / ``atde_five_point_mean`` average every
    pair each one has (the five-point algorithm has only its ok pairs); ``atde_common_mean`` /
    ``atde_five_point_common_mean`` average the same pairs, those both have (``n_pairs_common``):
    the comparison to report."""
    atde = [a for r in results for a in r.atde]
    atde_fp = [a for r in results for a in r.atde_five_point]
    both = [(a, b) for a, b in zip(atde, atde_fp, strict=True) if np.isfinite(a) and np.isfinite(b)]
    return {
        "ate_mean": _nanmean([r.ate for r in results]),
        "ate_std": _nanstd([r.ate for r in results]),
        "ate_rmse_mean": _nanmean([r.ate_rmse for r in results]),
        "ate_rmse_std": _nanstd([r.ate_rmse for r in results]),
        "atde_mean": _nanmean(atde),
        "atde_std": _nanstd(atde),
        "atde_five_point_mean": _nanmean(atde_fp),
        "atde_five_point_std": _nanstd(atde_fp),
        "n_snippets": len(results),
        # what the ATE means average (a five-point-only snippet, or a non-finite ATE, is not in them)
        "n_snippets_ate": int(np.isfinite(np.array([r.ate for r in results], dtype=float)).sum())
        if results
        else 0,
        "n_snippets_unscored": int((~np.isfinite(np.array([r.ate for r in results], dtype=float))).sum())
        if results
        else 0,
        "n_pairs": int(np.isfinite(np.array(atde, dtype=float)).sum()) if atde else 0,
        "n_pairs_five_point": int(np.isfinite(np.array(atde_fp, dtype=float)).sum()) if atde_fp else 0,
        "atde_common_mean": _nanmean([a for a, _ in both]),
        "atde_five_point_common_mean": _nanmean([b for _, b in both]),
        "n_pairs_common": len(both),
    }


def _nanmedian(values) -> float | None:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def pair_rows(
    results: Sequence[SnippetResult], references: Mapping[str, Sequence[SnippetResult]] | None = None
) -> list[dict]:
    """One row per (target, source) pair of the snippets: ``scene``, ``target``, ``source`` (frame
    numbers), ``offset`` (source - target, frames), ``baseline_m``, ``rotation_rad``, ``atde``,
    ``atde_five_point`` (None where absent) and ``atde_<name>`` per reference predictor.
    references: {name: results of that predictor on the same snippets, in the same order}."""
    references = references or {}
    for name, refs in references.items():
        if len(refs) != len(results):
            raise ValueError(f"reference {name!r}: {len(refs)} snippets, expected {len(results)}")

    def clean(v):
        return float(v) if np.isfinite(v) else None

    rows = []
    for i, r in enumerate(results):
        for k, (tgt, src) in enumerate(r.pairs):
            row = {
                "scene": r.scene,
                "target": tgt,
                "source": src,
                "offset": src - tgt,
                "baseline_m": clean(r.baseline_m[k]) if r.baseline_m else None,
                "rotation_rad": clean(r.rotation_rad[k]) if r.rotation_rad else None,
                "atde": clean(r.atde[k]),
                "atde_five_point": clean(r.atde_five_point[k]),
            }
            for name, refs in references.items():
                row[f"atde_{name}"] = clean(refs[i].atde[k])
            rows.append(row)
    return rows


def binned_atde(motion: np.ndarray, columns: Mapping[str, np.ndarray], edges: Sequence[float]) -> list[dict]:
    """ATDE per bin of the true motion of the pairs.

    motion: (P,) baseline (m) or rotation (rad) per pair; columns: {name: (P,) ATDE per pair, NaN
    where absent}, e.g. ``atde``, ``atde_five_point``; edges: (B+1,) increasing, bin b holds
    edges[b] <= motion < edges[b+1] -> one dict per non-empty bin: ``lo``, ``hi`` (None: open),
    ``n_pairs``, ``motion_median``, and per column (the other motion quantity may be one)
    ``n_<name>``, ``<name>_median``, ``<name>_mean`` over its finite values; where both ``atde``
    and ``atde_five_point`` are columns also ``n_common``, ``atde_common_mean`` and
    ``atde_five_point_common_mean`` (the pairs both have).
    """
    motion = np.asarray(motion, dtype=np.float64)
    cols = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
    for k, v in cols.items():
        if v.shape != motion.shape:
            raise ValueError(f"column {k!r} has shape {v.shape}, motion {motion.shape}")
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"edges must be increasing, got {edges.tolist()}")
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        inside = np.isfinite(motion) & (motion >= lo) & (motion < hi)
        if not inside.any():
            continue
        b = {
            "lo": float(lo),
            "hi": float(hi) if np.isfinite(hi) else None,
            "n_pairs": int(inside.sum()),
            "motion_median": float(np.median(motion[inside])),
        }
        for name, v in cols.items():
            vi = v[inside]
            b[f"n_{name}"] = int(np.isfinite(vi).sum())
            b[f"{name}_median"] = _nanmedian(vi)
            b[f"{name}_mean"] = _nanmean(vi)
        if "atde" in cols and "atde_five_point" in cols:
            both = inside & np.isfinite(cols["atde"]) & np.isfinite(cols["atde_five_point"])
            b["n_common"] = int(both.sum())
            b["atde_common_mean"] = _nanmean(cols["atde"][both])
            b["atde_five_point_common_mean"] = _nanmean(cols["atde_five_point"][both])
        out.append(b)
    return out


def summarize_pairs(
    results: Sequence[SnippetResult], references: Mapping[str, Sequence[SnippetResult]] | None = None
) -> dict:
    """The per-pair view of a run: ``pairs`` (:func:`pair_rows`), ``by_baseline`` and
    ``by_rotation`` (``{"quantity", "unit", "edges", "bins"}``, bins of :func:`binned_atde`; the
    open last edge is None in JSON), and ``reference_predictors``: per name its ``ate_mean``,
    ``ate_std``, ``ate_rmse_mean``, ``atde_mean``, ``atde_median`` over the same snippets."""
    references = references or {}
    rows = pair_rows(results, references)

    def col(key):
        return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=np.float64)

    columns = {k: col(k) for k in ("atde", "atde_five_point", *(f"atde_{n}" for n in references))}
    out: dict = {"pairs": rows}
    for key, quantity, other, unit, edges in (
        ("by_baseline", "baseline_m", "rotation_rad", "m", BASELINE_EDGES_M),
        ("by_rotation", "rotation_rad", "baseline_m", "rad", ROTATION_EDGES_RAD),
    ):
        out[key] = {
            "quantity": quantity,
            "unit": unit,
            "edges": [float(e) if np.isfinite(e) else None for e in edges],
            # the other motion rides along (its median per bin): a slow pair also turns little
            "bins": binned_atde(col(quantity), {**columns, other: col(other)}, edges),
        }
    out["reference_predictors"] = {}
    for name, refs in references.items():
        s = summarize(refs)
        out["reference_predictors"][name] = {
            "ate_mean": s["ate_mean"],
            "ate_std": s["ate_std"],
            "ate_rmse_mean": s["ate_rmse_mean"],
            "atde_mean": s["atde_mean"],
            "atde_median": _nanmedian([a for r in refs for a in r.atde]),
        }
    return out


def chain_snippets(
    T_first_pred: Sequence[np.ndarray], scales: Sequence[float], T_world_gt0: np.ndarray | None = None
) -> np.ndarray:
    """Chain consecutive snippets (each starting one frame after the previous) into a trajectory.

    T_first_pred: per snippet (n, 4, 4) poses relative to its first frame; scales: each snippet's
    ATE scale (aligns it to the ground truth's metric scale); T_world_gt0: (4, 4) where the chain
    starts (identity if None) -> camera centres (len + 1, 3): the first frame of every snippet,
    then the second frame of the last.
    """
    T = np.eye(4) if T_world_gt0 is None else np.asarray(T_world_gt0, dtype=np.float64).copy()
    out = [T[:3, 3].copy()]
    for Tp, s in zip(T_first_pred, scales, strict=True):
        step = np.array(Tp[1], dtype=np.float64)  # the snippet's second camera in its first camera's frame
        step[:3, 3] *= s if np.isfinite(s) else 1.0
        T = T @ step
        out.append(T[:3, 3].copy())
    return np.stack(out)
