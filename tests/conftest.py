"""Shared fixtures: small synthetic datasets (workbench.data.synth) and the real data samples.

- ``synth_root``: a sequence-folder dataset, 3 scenes x 12 frames at 64x208, 2 moving objects per
  scene, 1 val scene, seed 0 (built once per session, a second or two). Treat it as read-only.
- ``make_synth(path=None, **fields)``: build another dataset; `fields` are SynthConfig fields
  over small defaults (2 scenes x 12 frames, 64x208, 2 moving, seed 0, folders). `path` None
  makes a fresh temporary folder. Returns the dataset root.
- ``shared_data``: /work/shared/data (the real samples), skipped where absent.
- ``tiny_train_argv(data, out, *extra)``: `sfmwb train` arguments for a seconds-long run
  (32x96, batch 2, no DataLoader workers, no progress bar) followed by `extra`.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SMALL = dict(scenes=2, frames=12, height=64, width=208, moving=2, seed=0, layout="folders")


@pytest.fixture(scope="session")
def make_synth(tmp_path_factory):
    from workbench.data.synth import SynthConfig, generate

    def make(path: str | Path | None = None, **fields) -> Path:
        root = Path(path) if path is not None else tmp_path_factory.mktemp("synth")
        generate(root, SynthConfig(**{**SMALL, **fields}))
        return root

    return make


@pytest.fixture(scope="session")
def synth_root(make_synth, tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("synth_root"), scenes=3, frames=12, val_scenes=1)


@pytest.fixture(scope="session")
def tiny_train_argv():
    def argv(data: str | Path, out: str | Path, *extra: str) -> list[str]:
        tiny = "--height 32 --width 96 --batch-size 2 --workers 0 --no-progress".split()
        return ["train", str(data), "--out", str(out), *tiny, *extra]

    return argv


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = Path(__file__).resolve().parents[2] / "shared" / "data"
    if not path.is_dir():
        pytest.skip(f"real data samples not present at {path}")
    return path
