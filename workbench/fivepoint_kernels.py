"""The five-point step (method.md section 4): SIFT, ratio test, Nister's five-point algorithm in
RANSAC, per (target, source) pair.

Per pair: SIFT on both images, Lowe's ratio test, ``cv2.findEssentialMat`` (RANSAC, Nister's
five-point solver), ``cv2.recoverPose`` (the solution with most points in front of both cameras
when several are stacked), then a least-squares polish of (R, t) on the Sampson errors of the
inliers (``refine_rounds``), and the degeneracy checks below.

Conventions (method.md section 2): ``E = [t]x R`` with ``p~_s^T E p~_t = 0``, so OpenCV's
``findEssentialMat(points1, points2, K)`` (which returns E with ``points2^T E points1 = 0``) gets
the TARGET points first and the SOURCE points second. ``recoverPose`` then returns R, t with
``X_s = R X_t + t``: the pose ``T_src_tgt`` up to the scale of t (|t| = 1). Every E is scaled to
singular values (1, 1, 0), Frobenius norm sqrt(2); its sign is arbitrary (only |residual| is used).

Status per pair (``STATUS_*``):

- 0 ok: E, R, t are usable.
- 1 too few matches: fewer than ``min_matches`` ratio-test matches (textureless, blurred, or the
  views do not overlap).
- 2 degenerate: the camera translation is not observable, so E is undefined and any E RANSAC
  returns would be a confident wrong answer. Flagged when the median match displacement is
  under ``min_motion_px`` (no camera motion), when RANSAC keeps fewer than ``min_inliers``, or
  when the median parallax left after removing the recovered rotation (``|p_s - K R K^-1 p_t|``)
  is under ``min_parallax_px`` (pure rotation: the points move, but not along epipolar lines).
- 3 unreadable: one of the two images could not be read.

Any status other than 0 means "no usable E": the cache stores E = 0 there and training gives the
pair an epipolar weight of 1 (``EssentialCache.for_snippet`` returns ``E_valid = False``).

The per-scene cache of these estimates is written by ``workbench.fivepoint``; its format and
reader live in ``workbench.data.caches``. This module imports only numpy and OpenCV (no torch,
no data or cache code), so the worker processes of ``sfmwb essential`` start fast.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from workbench.errors import WorkbenchError
from workbench.geometry_np import rotvec_to_rotation, sampson_error, skew, to_normalized

__all__ = [
    "STATUS_OK",
    "STATUS_TOO_FEW_MATCHES",
    "STATUS_DEGENERATE",
    "STATUS_UNREADABLE",
    "STATUS_NAMES",
    "FivePointConfig",
    "Features",
    "EssentialEstimate",
    "detect_features",
    "estimate_from_features",
    "estimate_essential",
    "project_to_essential",
    "refine_pose",
]

STATUS_OK = 0
STATUS_TOO_FEW_MATCHES = 1
STATUS_DEGENERATE = 2
STATUS_UNREADABLE = 3
STATUS_NAMES = {0: "ok", 1: "too few matches", 2: "degenerate", 3: "unreadable"}
"""The status of a five-point pair (meanings: the module docstring); the cache stores it as is."""


@dataclasses.dataclass(frozen=True)
class FivePointConfig:
    """Settings of the five-point step (all distances in pixels of the frames it reads: the
    originals by default, see ``sfmwb essential --size``)."""

    ratio: float = 0.8
    """Lowe's ratio test: keep a match if its distance is below ratio x the second best."""
    max_features: int = 0
    """Cap on SIFT keypoints per image (0 = no cap)."""
    ransac_threshold_px: float = 1.0
    """RANSAC inlier threshold of findEssentialMat (pixels)."""
    ransac_prob: float = 0.999
    """RANSAC confidence."""
    min_matches: int = 20
    """Fewer ratio-test matches than this: status 1 (too few matches)."""
    min_inliers: int = 15
    """Fewer RANSAC inliers than this: status 2 (degenerate)."""
    min_motion_px: float = 0.75
    """Median match displacement below this: no camera motion, status 2 (degenerate)."""
    min_parallax_px: float = 0.5
    """Median rotation-compensated displacement of the inliers below this: the translation is
    not observable (pure rotation), status 2 (degenerate)."""
    refine_rounds: int = 2
    """Rounds of least-squares polishing of (R, t) on the Sampson error of the inliers after
    RANSAC (each: Levenberg-Marquardt, then inliers re-selected at the RANSAC threshold).
    OpenCV's RANSAC returns the best minimal-sample model unpolished; with the ~150 matches of a
    128x416 frame that leaves translation errors of several degrees. 0 = no polishing."""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Features:
    """SIFT keypoints of one image: xy (N, 2) float32 pixel coordinates, desc (N, 128) float32."""

    xy: np.ndarray
    desc: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


@dataclasses.dataclass(frozen=True)
class EssentialEstimate:
    """The five-point result of one (target, source) pair.

    E: (3, 3) float64, singular values (1, 1, 0), ``p~_s^T E p~_t = 0``; zeros unless status is 0
    R: (3, 3), t: (3,) unit vector: ``T_src_tgt`` up to scale (identity / zeros unless status 0)
    inliers: final inliers: with polishing, matches whose Sampson error under the polished E is
    below the RANSAC threshold; without, RANSAC inliers passing recoverPose's cheirality check
    matches: ratio-test matches; median_motion_px: median match displacement;
    parallax_px: median rotation-compensated displacement of the inliers (NaN if not estimated)
    """

    status: int
    E: np.ndarray
    R: np.ndarray
    t: np.ndarray
    inliers: int = 0
    matches: int = 0
    median_motion_px: float = float("nan")
    parallax_px: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def status_name(self) -> str:
        return STATUS_NAMES[self.status]

    @property
    def T_src_tgt(self) -> np.ndarray:
        """(4, 4) target-to-source pose with |t| = 1 (the five-point pose has no scale)."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @classmethod
    def failed(
        cls,
        status: int,
        matches: int = 0,
        motion: float = float("nan"),
        inliers: int = 0,
        parallax: float = float("nan"),
    ) -> EssentialEstimate:
        """A pair without a usable E (status other than ok): E zero, R identity, t zero."""
        return cls(status, np.zeros((3, 3)), np.eye(3), np.zeros(3), inliers, matches, motion, parallax)


def project_to_essential(E: np.ndarray) -> np.ndarray:
    """Scale E (3, 3) to singular values (1, 1, 0): project onto the essential manifold by SVD.
    A (near) zero matrix stays zero."""
    E = np.asarray(E, dtype=np.float64)
    if not np.all(np.isfinite(E)) or np.linalg.norm(E) < 1e-12:
        return np.zeros((3, 3))
    U, _, Vt = np.linalg.svd(E)
    return U @ np.diag([1.0, 1.0, 0.0]) @ Vt


def _check_image(name: str, img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise WorkbenchError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    return img


def _check_K(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise WorkbenchError(
            f"K: expected a finite (3, 3) intrinsics matrix with fx, fy > 0, got {K.tolist()}"
        )
    return K


@functools.lru_cache(maxsize=4)
def _sift(max_features: int) -> cv2.SIFT:
    """One detector per feature count (creating one costs more than a small image's detection);
    bounded, as an app's long life may see several counts."""
    return cv2.SIFT_create(nfeatures=max_features)


def detect_features(img: np.ndarray, config: FivePointConfig = FivePointConfig()) -> Features:
    """SIFT keypoints and descriptors of an (H, W, 3) uint8 RGB (or (H, W) grey) image."""
    gray = _check_image("image", img)
    kps, desc = _sift(config.max_features).detectAndCompute(gray, None)
    if desc is None or not kps:
        return Features(np.zeros((0, 2), np.float32), np.zeros((0, 128), np.float32))
    xy = np.array([k.pt for k in kps], dtype=np.float32)
    return Features(xy, desc.astype(np.float32, copy=False))


_MATCHER = None
_DISTANCE_THRESH = 1000.0


def _match(f_t: Features, f_s: Features, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Ratio-test matches -> (pts_t (M, 2), pts_s (M, 2)) float64."""
    global _MATCHER
    if len(f_t) < 2 or len(f_s) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    if _MATCHER is None:
        _MATCHER = cv2.BFMatcher(cv2.NORM_L2)
    knn = _MATCHER.knnMatch(f_t.desc, f_s.desc, k=2)
    it, is_ = [], []
    for m in knn:
        if len(m) == 2 and m[0].distance < ratio * m[1].distance:
            it.append(m[0].queryIdx)
            is_.append(m[0].trainIdx)
    return f_t.xy[it].astype(np.float64), f_s.xy[is_].astype(np.float64)


def refine_pose(
    R: np.ndarray, t: np.ndarray, x_t: np.ndarray, x_s: np.ndarray, iterations: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on the 5 degrees of freedom of (R, t/|t|), minimising the Sampson
    errors of the correspondences x_t, x_s (M, 3) under E = [t]x R. Returns (R, unit t)."""
    t = t / np.linalg.norm(t)

    def residuals(R_, t_):
        return sampson_error(skew(t_) @ R_, x_s, x_t)

    r = residuals(R, t)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        b1 = np.cross(t, a)
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(t, b1)

        def step(p, R=R, t=t, b1=b1, b2=b2):
            t2 = t + p[3] * b1 + p[4] * b2
            return rotvec_to_rotation(p[:3]) @ R, t2 / np.linalg.norm(t2)

        J = np.empty((len(r), 5))
        for k in range(5):  # forward differences: 5 parameters, cheap
            p = np.zeros(5)
            p[k] = 1e-7
            J[:, k] = (residuals(*step(p)) - r) / 1e-7
        A, g = J.T @ J, J.T @ r
        while True:
            p = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            R2, t2 = step(p)
            r2 = residuals(R2, t2)
            new_cost = float(r2 @ r2)
            if new_cost < cost:
                converged = cost - new_cost < 1e-9 * cost  # relative decrease: converged
                R, t, r, cost = R2, t2, r2, new_cost
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
            if lam > 1e6:
                return R, t
        if converged or np.linalg.norm(p) < 1e-10:
            break
    return R, t


def estimate_from_features(
    f_t: Features, f_s: Features, K: np.ndarray, config: FivePointConfig = FivePointConfig()
) -> EssentialEstimate:
    """The five-point step on precomputed features of the target and the source."""
    K = _check_K(K)
    pts_t, pts_s = _match(f_t, f_s, config.ratio)
    n = len(pts_t)
    if n < max(config.min_matches, 5):
        return EssentialEstimate.failed(STATUS_TOO_FEW_MATCHES, n)
    motion = float(np.median(np.linalg.norm(pts_s - pts_t, axis=1)))
    if motion < config.min_motion_px:
        # No camera motion: every E fits points that do not move; RANSAC would return noise.
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion)
    # Target points FIRST: OpenCV's E satisfies points2^T E points1 = 0 = p~_s^T E p~_t.
    try:
        E_all, mask = cv2.findEssentialMat(
            pts_t, pts_s, K, method=cv2.RANSAC, prob=config.ransac_prob, threshold=config.ransac_threshold_px
        )
    except cv2.error:  # e.g. all matches on a line: no E can be estimated
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion)
    if E_all is None or mask is None or E_all.shape[0] < 3 or int(mask.sum()) < config.min_inliers:
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion, 0 if mask is None else int(mask.sum()))
    best = None
    for k in range(E_all.shape[0] // 3):  # several solutions may come stacked: keep recoverPose's best
        E_k = E_all[3 * k : 3 * k + 3]
        # distanceThresh: points beyond this many baselines count as at infinity. OpenCV's default
        # (50) rejects most points of a small baseline (TUM at 30 Hz); 1000 keeps them.
        try:
            good, R, t, pose_mask, _ = cv2.recoverPose(
                E_k, pts_t, pts_s, K, distanceThresh=_DISTANCE_THRESH, mask=mask.copy()
            )
        except cv2.error:
            continue
        if best is None or good > best[0]:
            best = (int(good), E_k, R, t.reshape(3), pose_mask)
    if best is None:
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion)
    good, E, R, t, pose_mask = best
    if good < config.min_inliers:
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion, good)
    t = t.astype(np.float64).reshape(3)
    inl = pose_mask.ravel() > 0
    if config.refine_rounds > 0:
        x_t, x_s = to_normalized(pts_t, K), to_normalized(pts_s, K)  # (n, 3) each
        thresh = config.ransac_threshold_px / np.sqrt(K[0, 0] * K[1, 1])  # pixels -> normalised
        ransac_inl = mask.ravel() > 0
        for _ in range(config.refine_rounds):
            R, t = refine_pose(R, t, x_t[ransac_inl], x_s[ransac_inl])
            ransac_inl = np.abs(sampson_error(skew(t) @ R, x_s, x_t)) < thresh
            if ransac_inl.sum() < config.min_inliers:
                return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion, int(ransac_inl.sum()))
        E = skew(t) @ R
        inl = ransac_inl
        good = int(inl.sum())
    # Parallax left after removing the rotation: zero for pure rotation (t unobservable).
    H = K @ R @ np.linalg.inv(K)
    ph = np.c_[pts_t[inl], np.ones(int(inl.sum()))] @ H.T
    rotated = ph[:, :2] / ph[:, 2:3]
    parallax = float(np.median(np.linalg.norm(pts_s[inl] - rotated, axis=1)))
    if not np.isfinite(parallax) or parallax < config.min_parallax_px:
        return EssentialEstimate.failed(STATUS_DEGENERATE, n, motion, good, parallax)
    t = t / max(float(np.linalg.norm(t)), 1e-12)
    return EssentialEstimate(
        STATUS_OK,
        project_to_essential(E),
        R.astype(np.float64),
        t.astype(np.float64),
        good,
        n,
        motion,
        parallax,
    )


def estimate_essential(
    img_tgt: np.ndarray, img_src: np.ndarray, K: np.ndarray, config: FivePointConfig = FivePointConfig()
) -> EssentialEstimate:
    """SIFT + ratio test + five-point RANSAC + recoverPose on two images.

    img_tgt, img_src: (H, W, 3) uint8 RGB, K: (3, 3) intrinsics of those images.
    -> EssentialEstimate (E with p~_s^T E p~_t = 0, R, t = T_src_tgt up to scale, status).
    """
    return estimate_from_features(
        detect_features(img_tgt, config), detect_features(img_src, config), K, config
    )
