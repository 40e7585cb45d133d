"""A committed study spec at a toy size: the same stages, run groups, arguments and evaluation, on
a smaller world with a schedule of a few steps (`sfmwb study run` has no schedule override, so a
test runs a copy of the spec instead of the spec itself)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

TOY_SCHEDULE = {"steps": 2, "batch_size": 2, "height": 32, "width": 96, "val_every": 1, "checkpoint_every": 1}
TOY_WORLD = {
    "--scenes": "2",
    "--val-scenes": "1",
    "--frames": "6",
    "--height": "32",
    "--width": "96",
    "--moving": "1",
}
"""The values a toy copy gives the options of the spec's `sfmwb synth` stage (the others stay)."""


def _toy_stage(stage: list[str]) -> list[str]:
    if stage[:1] != ["synth"]:
        return list(stage)
    out = list(stage)
    for i, arg in enumerate(out[:-1]):
        if arg in TOY_WORLD:
            out[i + 1] = TOY_WORLD[arg]
    return out


def toy_copy(spec_folder: Path, out: Path, groups: Iterable[str], seeds: int = 1) -> dict:
    """OUT/study.json: SPEC_FOLDER/study.json with the toy world and schedule, only the run groups
    `groups` (preset names of "variants" and names of "runs"), its first `seeds` seeds -> the spec."""
    spec = json.loads((Path(spec_folder) / "study.json").read_text())
    keep = set(groups)
    missing = keep - set(spec.get("variants", ())) - {r["name"] for r in spec.get("runs", ())}
    assert not missing, f"{spec_folder}: no run groups {sorted(missing)}"
    spec["data"]["stages"] = [_toy_stage(st) for st in spec["data"]["stages"]]
    spec["schedule"] = {**TOY_SCHEDULE, "precision": spec["schedule"].get("precision", "fp32")}
    spec["variants"] = [v for v in spec.get("variants", ()) if v in keep]
    spec["runs"] = [r for r in spec.get("runs", ()) if r["name"] in keep]
    spec["seeds"] = spec["seeds"][:seeds]
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps(spec, indent=2))
    return spec
