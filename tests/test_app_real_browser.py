"""The app on the real KITTI drive in a real browser (headless Debian Chromium, software WebGL):
the page connects, the scene holds the model's cloud and the LiDAR cloud, the images panel
shows the frame, and no error panel appears.

By default on five frames of the drive with an untrained checkpoint (tests/support/real_drive).
docs/app_kitti0926.png is made with the trained model on the whole drive:

    SFMWB_APP_REAL_DATA=DATA SFMWB_APP_REAL_MODEL=RUN/best.pt [SFMWB_APP_REAL_EVAL=REPORT.json] \
    SFMWB_APP_REAL_FRAME=12 SFMWB_APP_REAL_SCREENSHOT=docs/app_kitti0926.png \
    .venv/bin/python -m pytest -q -p no:cacheprovider tests/test_app_real_browser.py

Several models: SFMWB_APP_REAL_MODEL=ours=A/best.pt,sfmlearner-pytorch=B/best.pt (and
SFMWB_APP_REAL_EVAL the same way); the first is the one the test waits for.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from support.app import wait_idle, wait_rendered
from support.real_drive import prepared_drive

from workbench.app.server import AppConfig, WorkbenchApp, load_inputs

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists() and not shutil.which("chromium"):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _inputs(shared_data, tmp_path) -> tuple[AppConfig, int]:
    """The app's inputs: the environment's (the trained model on the whole drive) or the small
    drive with an untrained checkpoint -> (config, the frame to show: one with a scan)."""
    data, model = os.environ.get("SFMWB_APP_REAL_DATA"), os.environ.get("SFMWB_APP_REAL_MODEL")
    if data and model:
        models = _named_paths(model)
        evals = _named_paths(os.environ.get("SFMWB_APP_REAL_EVAL", ""))
        frame = int(os.environ.get("SFMWB_APP_REAL_FRAME", "12"))
        return AppConfig(data=Path(data), models=models, evals=evals), frame
    data, ckpt = prepared_drive(shared_data, tmp_path, frames=5)
    return AppConfig(data=data, models=(("ours", ckpt),)), 3


def _named_paths(value: str) -> tuple[tuple[str, Path], ...]:
    """ "PATH" (the model `ours`) or "NAME=PATH,NAME=PATH" -> ((name, path), ...); the first is
    the one the test looks for in the scene."""
    out = []
    for item in filter(None, (v.strip() for v in value.split(","))):
        name, _, path = item.rpartition("=")
        out.append((name or "ours", Path(path)))
    return tuple(out)


def _look_from_above(app, T_world_cam: np.ndarray) -> None:
    """Every client's camera above and to the right of the frame's camera, looking ahead: the
    predicted and the LiDAR cloud side by side instead of one hiding the other."""
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    fwd, up, right = R @ np.array([0, 0, 1.0]), R @ np.array([0, -1.0, 0]), R @ np.array([1.0, 0, 0])
    d = app.scene_caches[app.state.view.scene].scale / 0.06  # the median depth
    eye, target = c - 0.2 * d * fwd + 0.9 * d * up + 0.6 * d * right, c + 0.8 * d * fwd
    for client in app.server.get_clients().values():
        with client.atomic():
            client.camera.up_direction = tuple(up)
            client.camera.position = tuple(eye)
            client.camera.look_at = tuple(target)


def test_app_on_the_drive_in_browser(browser, shared_data, tmp_path):
    cfg, frame = _inputs(shared_data, tmp_path)
    inputs = load_inputs(cfg, log=lambda m: None)
    assert not inputs.problems, inputs.problems
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    page = browser.new_page(viewport={"width": 1600, "height": 900})
    try:
        page.goto(app.url)
        first = cfg.models[0][0]
        want = [f"/clouds/{first}", "/clouds/ground_truth", f"/frustums/{first}"]
        page.wait_for_function(
            "(want) => window.__viserMutable && window.__viserMutable.nodeRefFromName && "
            "want.every(k => k in window.__viserMutable.nodeRefFromName)",
            arg=want,
            timeout=60_000,
        )
        if len(cfg.models) > 1:  # the failure cases ranked against the second model
            app.failure.gui_other.value = cfg.models[1][0]
        app.scrub.gui_frame.value = frame
        wait_rendered(app)
        info = app.last_frame_info
        assert info["frame"] == frame and info["ground_truth"]["sparse"], info["ground_truth"]
        for _ in range(40):  # the cloud metrics of the shown frame
            wait_idle(app)
            if app.cloud_metrics.of(info["scene"], frame, first):
                break
        app.view.gui_color.value = "cloud"  # the model's cloud in its colour, the LiDAR's white
        _look_from_above(app, info["T_world_cam"])
        close = page.locator(".mantine-Notification-closeButton")  # the software-WebGL notice
        if close.count():
            close.first.click()
        time.sleep(4.0)  # let the images and clouds arrive and render
        import cv2

        shot = page.screenshot(timeout=90_000)
        img = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_COLOR)
        assert img.std() > 5  # the page shows something
        body = page.inner_text("body").lower()
        assert "traceback" not in body and "render failed" not in body
        assert "chamfer" in body and "no motion masks in this dataset" in body
        out = os.environ.get("SFMWB_APP_REAL_SCREENSHOT")
        if out:  # docs/app_kitti0926.png
            Path(out).write_bytes(shot)
    finally:
        page.close()
        app.stop()
