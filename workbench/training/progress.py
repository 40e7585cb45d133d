"""Progress bar (tqdm) and a JSON-lines metrics log: the trainer's own observers."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from workbench.training.observers import BaseObserver, ModelOutputs, RunInfo, StepInfo

__all__ = ["ProgressBar", "MetricsLog", "rewind_metrics"]


class ProgressBar(BaseObserver):
    """tqdm bar with loss, step time and samples/s (smoothed)."""

    def __init__(self, every: int = 1):
        self.every = every
        self.bar = None
        self._val = None

    def on_start(self, run_info: RunInfo) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=run_info.total_steps,
            initial=run_info.start_step,
            unit="step",
            dynamic_ncols=True,
            desc=run_info.variant,
        )

    def on_step(self, info: StepInfo, batch: Any, model_out: ModelOutputs, objective: Any) -> None:
        if self.bar is None:
            return
        self.bar.update(1)
        if info.step % self.every == 0:
            post = {
                "loss": f"{info.loss:.4f}" if math.isfinite(info.loss) else "nonfinite",
                "step_s": f"{info.step_time:.3f}",
                "samples/s": f"{info.samples_per_s:.1f}",
            }
            if self._val is not None:
                post["val"] = f"{self._val:.4f}"
            self.bar.set_postfix(post, refresh=False)

    def on_validation(self, step: int, val_loss: float) -> None:
        self._val = val_loss

    def write(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.write(msg)

    def on_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _json_value(v: Any) -> Any:
    """NaN / inf become null: JSON has no such numbers (json.dumps would write a bare NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    return v


def rewind_metrics(path: Path, step: int) -> int:
    """Drop the lines of `path` after `step` (and any line cut off by a kill): a resumed run
    continues from its checkpoint's step, so what a killed run logged beyond it is redone and
    would otherwise appear twice. Returns how many lines were dropped."""
    from workbench.atomic import atomic_write_text

    path = Path(path)
    if not path.is_file():
        return 0
    keep, dropped = [], 0
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            dropped += 1
            continue
        s = rec.get("step") if isinstance(rec, dict) else None
        if isinstance(s, int) and s > step:
            dropped += 1
            continue
        keep.append(line + "\n")
    if dropped:
        atomic_write_text(path, "".join(keep))
    return dropped


class MetricsLog(BaseObserver):
    """Appends one JSON line per `every` steps (default: every step) and every validation /
    skipped step to a file. Non-finite numbers are written as null. A resumed run first drops
    the lines after its start step (:func:`rewind_metrics`)."""

    def __init__(self, path: Path, every: int = 1):
        self.path = Path(path)
        self.every = every
        self.f = None

    def on_start(self, run_info: RunInfo) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if run_info.start_step > 0:
            rewind_metrics(self.path, run_info.start_step)
        self.f = open(self.path, "a", buffering=1)
        self._write(
            {
                "event": "start",
                "step": run_info.start_step,
                "variant": run_info.variant,
                "precision": run_info.precision,
                "channels_last": run_info.channels_last,
            }
        )

    def _write(self, rec: dict) -> None:
        if self.f is not None:
            self.f.write(json.dumps(_json_value(rec), allow_nan=False) + "\n")

    def on_step(self, info: StepInfo, batch: Any, model_out: ModelOutputs, objective: Any) -> None:
        if info.skipped or info.step % self.every == 0:
            rec = {
                "event": "skipped" if info.skipped else "step",
                "step": info.step,
                "loss": info.loss,
                "grad_norm": info.grad_norm,
                "step_time": info.step_time,
                "lr": info.lr,
            }
            terms = getattr(objective, "terms", None) or {}
            for k, v in terms.items():
                try:
                    rec[k] = float(v)
                except (TypeError, ValueError):
                    pass
            self._write(rec)

    def on_validation(self, step: int, val_loss: float) -> None:
        self._write({"event": "validation", "step": step, "val_loss": val_loss})

    def note(self, rec: dict) -> None:
        self._write(rec)

    def on_end(self) -> None:
        if self.f is not None:
            self._write({"event": "end"})
            self.f.close()
            self.f = None
