"""Learning curves from a training run's log: the held-out score at each validation.

`RUN/metrics.jsonl` (workbench.training.progress.MetricsLog) holds a ``validation_detail`` line
per validation with the validation ``loss`` and, where the val scenes have depth, the trainer's
held-out depth score (``depth_abs_rel`` ..., workbench.training.heldout). A resumed run drops
the lines after its start step, so each step appears once per uninterrupted history; the last
line of a step wins.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["curve_from_metrics"]


def curve_from_metrics(path: Path) -> list[tuple[int, float, float]]:
    """(step, abs rel, val loss) of every validation in RUN/metrics.jsonl (last one per step)."""
    rows = {}
    for line in Path(path).read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("event") == "validation_detail" and "depth_abs_rel" in r:
            rows[r["step"]] = (r["step"], r["depth_abs_rel"], r["loss"])
    return [rows[k] for k in sorted(rows)]
