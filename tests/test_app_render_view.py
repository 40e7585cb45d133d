"""The app's renderer reads a typed view of the app (workbench.app.frame_renderer.RenderView), and a
frame's motion mask is the frame's own ``motion/`` file or none (workbench.diagnostics.evidence)."""

from __future__ import annotations

import dataclasses
import shutil
import socket

import numpy as np
import pytest
from support.app import wait_rendered

from workbench.app.frame_renderer import FrameRenderer, RenderView
from workbench.app.server import AppConfig, WorkbenchApp, load_inputs
from workbench.data.folders import list_scenes
from workbench.diagnostics import diagnose_scene_snippet
from workbench.diagnostics.evidence import has_motion_at, motion_or_none


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def holed(synth_root, tmp_path):
    """A copy of the synthetic dataset whose first scene lacks the motion file of frame 4."""
    root = tmp_path / "data"
    shutil.copytree(synth_root, root)
    scene = list_scenes(root)[0]
    scene.motion_path(4).unlink()
    return root, scene


def test_motion_or_none_follows_each_frames_file(holed):
    _, scene = holed
    assert scene.has_motion  # the scene has motion/, frame 4 has no file
    assert not has_motion_at(scene, 4) and motion_or_none(scene, 4) is None
    assert has_motion_at(scene, 3)
    np.testing.assert_array_equal(motion_or_none(scene, 3), scene.read_motion(3))
    # the evidence reads the same: no mask (and no AUC) on frame 4, the file's on frame 3
    ev4 = diagnose_scene_snippet(scene, 4, [-1, 1])
    assert ev4.motion is None and np.isnan(ev4.aucs("flow_residual")[0])
    ev3 = diagnose_scene_snippet(scene, 3, [-1, 1])
    np.testing.assert_array_equal(ev3.motion, scene.read_motion(3))


def test_renderer_reads_its_view_only(holed):
    """A render through a hand-made RenderView (its own pick receiver) shows what the app's render
    shows; the view is frozen; a frame without a motion file says so."""
    root, scene = holed
    cfg = AppConfig(data=root, port=_free_port())
    app = WorkbenchApp(load_inputs(cfg, log=lambda m: None), port=cfg.port, log=lambda m: None).start()
    try:
        wait_rendered(app)  # the render loop is idle: this test's renders run alone
        view = app.render_view
        assert isinstance(view, RenderView) and view.dataset is app.dataset
        with pytest.raises(dataclasses.FrozenInstanceError):
            view.models = ()
        picks = []
        mine = dataclasses.replace(view, set_pick=picks.append)
        for frame, note in ((3, ""), (4, "no motion mask for this frame")):
            state = dataclasses.replace(app.state.view, scene=scene.name, frame=frame)
            info = FrameRenderer(mine, state).run()
            assert info["frame"] == frame and info["motion_note"] == note
            app.render(state, force=True)
            assert app.last_frame_info["motion_note"] == note
            np.testing.assert_array_equal(app.last_frame_info["montage"], info["montage"])
            # the pick handed to the view is the one the app keeps after its own render
            assert len(picks) == 1
            pts, pix = picks.pop()
            assert pts.ndim == 2 and pts.shape[1] == 3 and pix.shape == (len(pts), 2) and len(pts) > 0
            np.testing.assert_array_equal(app.pick[0], pts)
            np.testing.assert_array_equal(app.pick[1], pix)
    finally:
        app.stop()
