"""Image-size rule shared by everything that feeds the depth network.

The depth network predicts at four scales, each an exact half of the one above (method.md
section 3), so an image must halve cleanly three times: height and width divisible by 8, and
large enough that the coarsest scale (size / 8) still has a few pixels: at least 32.
"""

from __future__ import annotations

from workbench.errors import WorkbenchError

__all__ = ["MIN_SIZE", "MULTIPLE", "check_image_size"]

MIN_SIZE = 32
MULTIPLE = 8  # 2 ** (4 scales - 1)


def check_image_size(height: int, width: int, what: str) -> None:
    """Raise WorkbenchError unless (height, width) suits the depth network's four scales.

    `what` names the thing being checked (a file, a command option) so that the message says
    where the bad size came from, e.g. ``check_image_size(h, w, "sfmwb synth --height/--width")``.
    """
    for name, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise WorkbenchError(f"{what}: {name} must be an integer, got {value!r}")
        if value < MIN_SIZE:
            raise WorkbenchError(
                f"{what}: {name} {value} is too small "
                f"(the depth network's four scales need at least {MIN_SIZE})"
            )
        if value % MULTIPLE:
            raise WorkbenchError(
                f"{what}: {name} {value} is not divisible by {MULTIPLE} (four scales of exact halves)"
            )
