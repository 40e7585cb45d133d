"""Recordings in the app: a real training recording (TrainingRecorder, read back through the
reader) is scrubbed step by step; one from another dataset is refused while the app runs on."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.app.server import AppConfig, WorkbenchApp, load_inputs

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _record(path: Path, scene_names: tuple[str, ...], steps: int = 4) -> Path:
    from test_recording_training import make_step

    from workbench.recording.training import TrainingRecorder
    from workbench.training.observers import RunInfo

    rec = TrainingRecorder.open(path, run_name="app-test", log_images_every=2)
    rec.on_start(
        RunInfo(
            config={"variant": "ours"},
            out=str(path.parent),
            start_step=1,
            total_steps=steps,
            variant="ours",
            scene_names=scene_names,
        )
    )
    for step in range(1, steps + 1):
        rec.on_step(*make_step(step))
    rec.on_end()
    return path


@pytest.fixture(scope="module")
def recordings(synth_root, module_tmp):
    from workbench.data.folders import list_scenes

    base = module_tmp.mktemp("app_rec")
    names = tuple(s.name for s in list_scenes(synth_root, "train"))
    good = _record(base / "good.rrd", names)
    other = _record(base / "other.rrd", ("kitti_2011_09_26_drive_0001",))
    return good, other


def test_recording_steps_images_points_and_plot(synth_root, recordings):
    good, other = recordings
    cfg = AppConfig(data=synth_root, recordings=(good, other))
    said = []
    inputs = load_inputs(cfg, log=said.append)
    assert [r.name for r in inputs.recordings] == ["good.rrd"]
    assert any("other.rrd" in p and "another dataset" in p for p in inputs.problems), inputs.problems
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    try:
        view = app.recording_view
        r = view.current
        assert list(r.steps) == [1, 2, 4]  # images every 2 steps, and the first
        assert any("loss" in e for e in r.scalars) and r.points and r.images
        first = view.montage.copy()
        assert view.shown_step == 1
        view.gui_step.value = 2
        assert view.shown_step == 4
        assert view.montage.shape == first.shape and not np.array_equal(view.montage, first)
        assert "train/loss/total" in view.gui_info.content and "step 4" in view.gui_info.content
        assert len(view.fig.data) >= 1 and len(view.fig.data[0].x) == 4  # loss at every step
        cloud = view.clouds[r.points[0]]
        np.testing.assert_allclose(np.asarray(cloud.points), r.rec.at(r.points[0], 4, "step"), atol=1e-4)
        # the dataset part of the app still runs
        app.scrub.gui_frame.value = 3
        assert app.state.view.frame == 3
    finally:
        app.stop()


def test_not_a_recording_is_refused(synth_root, tmp_path):
    bad = tmp_path / "junk.rrd"
    bad.write_bytes(b"not a recording at all")
    inputs = load_inputs(AppConfig(data=synth_root, recordings=(bad,)), log=lambda m: None)
    assert not inputs.recordings and "junk.rrd" in inputs.problems[0]
