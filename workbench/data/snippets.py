"""Snippets: a target frame and its sources (method.md section 1).

A snippet of odd length L with frame stride s around target i holds frames
``i + k s`` for ``k = -(L-1)/2 .. (L-1)/2``; the middle one is the target, the others are the
sources, in temporal order. Only targets whose whole snippet lies inside the sequence are used,
so a snippet never runs off the edge of a sequence.
"""

from __future__ import annotations

from workbench.errors import WorkbenchError

__all__ = ["source_offsets", "snippet_targets", "snippet_pairs", "check_snippet_options"]


def check_snippet_options(length: int, stride: int) -> None:
    if length < 3 or length % 2 == 0:
        raise WorkbenchError(f"snippet length must be odd and at least 3, got {length}")
    if stride < 1:
        raise WorkbenchError(f"frame stride must be at least 1, got {stride}")


def source_offsets(length: int, stride: int) -> list[int]:
    """Frame offsets of the sources relative to the target, e.g. (3, 1) -> [-1, 1]."""
    check_snippet_options(length, stride)
    half = (length - 1) // 2
    return [k * stride for k in range(-half, half + 1) if k != 0]


def snippet_targets(n_frames: int, length: int, stride: int) -> list[int]:
    """Target indices whose full snippet lies inside a sequence of `n_frames`."""
    half = (length - 1) // 2 * stride
    check_snippet_options(length, stride)
    return list(range(half, n_frames - half))


def snippet_pairs(n_frames: int, length: int, stride: int) -> list[tuple[int, int]]:
    """All (target, source) index pairs of all snippets, in snippet order."""
    offsets = source_offsets(length, stride)
    return [(t, t + o) for t in snippet_targets(n_frames, length, stride) for o in offsets]
