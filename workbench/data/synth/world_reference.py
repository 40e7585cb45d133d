"""A synthetic world's files as arrays, and their comparison with a stored reference within
tolerances that hold across CPUs (scripts/default_world_reference.py writes the reference, the
default world's test compares against it).

What may differ between machines: float rounding in the raycaster and the renderer, which moves
depth and flow by far less than the tolerances below, and, at an object's silhouette, which
surface a ray hits first, which changes a whole pixel. So every map must agree within its
tolerance on all but `MAX_OFF_FRACTION` of its pixels, and the file list, shapes, poses and K
must agree everywhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["arrays_of_world", "save_reference", "load_reference", "compare_worlds"]

SKIP_PARTS = ("epipolar",)  # written since the reference commit
MAX_OFF_FRACTION = 0.005  # at most 0.5% of a map's pixels may differ by more than the tolerance
IMAGE_GREY_LEVELS = 1
DEPTH_RELATIVE = 1e-3
FLOW_PX = 0.02
FLOW_RELATIVE = 1e-3  # float16 storage rounds a 130 px flow by up to 0.03 px
POSE_ABS = 1e-6


def arrays_of_world(root: Path) -> dict[str, np.ndarray]:
    """Every file under `root` (but epipolar/) as an array, keyed by its relative path."""
    from workbench.data.folders import read_image, read_matrix, read_poses_file

    out: dict[str, np.ndarray] = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if not p.is_file() or any(s in rel.parts for s in SKIP_PARTS):
            continue
        key = str(rel)
        if p.suffix == ".npy":
            out[key] = np.load(p)
        elif p.suffix == ".png" and rel.parts[-2] == "motion":
            import cv2

            out[key] = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        elif p.suffix == ".png":
            out[key] = read_image(p)
        elif p.name == "cam.txt":
            out[key] = read_matrix(p, (3, 3))
        elif p.name == "poses.txt":
            out[key] = read_poses_file(p)
        else:  # train.txt, val.txt
            out[key] = np.array(p.read_text().split())
    return out


def save_reference(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Compressed; depth and flow as float16 (their tolerances are far above its rounding)."""
    small = {
        k: (v.astype(np.float16) if k.endswith(".npy") and v.dtype.kind == "f" else v)
        for k, v in arrays.items()
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **small)
    tmp.replace(path)


def load_reference(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _off_fraction(name: str, off: np.ndarray) -> str | None:
    frac = float(off.mean())
    if frac > MAX_OFF_FRACTION:
        return f"{name}: {frac:.2%} of the values outside the tolerance (at most {MAX_OFF_FRACTION:.1%})"
    return None


def compare_worlds(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> list[str]:
    """The differences beyond tolerance, one line each (empty: the worlds agree)."""
    problems = []
    if sorted(got) != sorted(ref):
        missing, extra = sorted(set(ref) - set(got)), sorted(set(got) - set(ref))
        return [f"file list differs: missing {missing[:5]}, extra {extra[:5]}"]
    for name in sorted(ref):
        a, b = got[name], ref[name]
        if a.shape != b.shape:
            problems.append(f"{name}: shape {a.shape} against {b.shape}")
            continue
        if a.dtype.kind in "US":
            if not np.array_equal(a, b):
                problems.append(f"{name}: {a.tolist()} against {b.tolist()}")
            continue
        a64, b64 = a.astype(np.float64), b.astype(np.float64)
        if name.endswith(("cam.txt", "poses.txt")):
            err = float(np.abs(a64 - b64).max())
            if err > POSE_ABS * max(1.0, float(np.abs(b64).max())):
                problems.append(f"{name}: differs by {err:.2e}")
            continue
        if "/motion/" in f"/{name}":
            off = a != b
        elif "/depth/" in f"/{name}":
            off = np.abs(a64 - b64) > DEPTH_RELATIVE * np.abs(b64) + 1e-4  # sky is 0 in both
        elif "/flow/" in f"/{name}":
            off = ~(np.abs(a64 - b64) <= FLOW_PX + FLOW_RELATIVE * np.abs(b64))
            off = off.any(axis=-1) if off.ndim == 3 else off
        else:  # an image
            off = (np.abs(a64 - b64) > IMAGE_GREY_LEVELS).any(axis=-1)
        line = _off_fraction(name, off)
        if line:
            problems.append(line)
    return problems
