"""The app in a real browser: headless Debian Chromium through playwright, software WebGL.

On a small synthetic dataset with two models: the page connects; the scene graph holds each
model's point cloud and the frustums; moving the frame slider (keyboard, in the page) changes the
images; clicking a failure case moves the slider. With SFMWB_APP_SCREENSHOT=FILE the final page
is also saved there. docs/app.png: see test_demo_models_in_browser.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from support.fake import write_predictions_from_gt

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


def _wait(cond, timeout=15.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def _png(page) -> np.ndarray:
    import cv2

    buf = page.screenshot(timeout=90_000)  # software WebGL on 2 busy cores can be slow
    return cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_COLOR)


def test_app_in_browser(browser, synth_root, tmp_path):
    a = write_predictions_from_gt(synth_root, tmp_path / "ours", depth_noise=0.05, seed=1)
    b = write_predictions_from_gt(synth_root, tmp_path / "sfmlearner", depth_noise=0.2, seed=2)
    inputs = load_inputs(
        AppConfig(data=synth_root, models=(("ours", a), ("sfmlearner", b))), log=lambda m: None
    )
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    page = browser.new_page(viewport={"width": 1600, "height": 900})
    try:
        page.goto(app.url)
        want = [
            "/clouds/ours",
            "/clouds/sfmlearner",
            "/clouds/ground_truth",
            "/frustums/ground_truth/target",
            "/frustums/ours",
            "/frustums/sfmlearner",
        ]
        page.wait_for_function(
            "(want) => window.__viserMutable && window.__viserMutable.nodeRefFromName && "
            "want.every(k => k in window.__viserMutable.nodeRefFromName)",
            arg=want,
            timeout=60_000,
        )
        names = page.evaluate("() => Object.keys(window.__viserMutable.nodeRefFromName)")
        assert set(want) <= set(names)
        time.sleep(2.0)  # let the images arrive and render
        before = _png(page)

        # the frame slider, moved in the page with the keyboard
        slider = page.get_by_role("slider").first
        slider.focus()
        page.keyboard.press("ArrowRight")
        page.keyboard.press("ArrowRight")
        assert _wait(lambda: app.state.view.frame == 2), app.state.view.frame
        time.sleep(1.5)
        after = _png(page)
        assert np.abs(after.astype(int) - before.astype(int)).mean() > 0.5, "the images did not change"

        # a failure case, clicked: the slider jumps there
        target = app.ranked[0].frame
        assert target != 2 or app.ranked[1:]
        if target == 2:
            button, target = page.get_by_role("button", name="#2"), app.ranked[1].frame
        else:
            button = page.get_by_role("button", name="#1")
        button.first.click()
        assert _wait(lambda: app.state.view.frame == target), (app.state.view.frame, target)
        assert _wait(lambda: slider.get_attribute("aria-valuenow") == str(target)), slider.get_attribute(
            "aria-valuenow"
        )

        shot = os.environ.get("SFMWB_APP_SCREENSHOT")
        if shot:
            app.epi.gui_u.value, app.epi.gui_v.value = 150, 40
            close = page.locator(".mantine-Notification-closeButton")  # the software-WebGL notice
            if close.count():
                close.first.click()
            time.sleep(2.0)
            page.screenshot(path=shot)
    finally:
        page.close()
        app.stop()


def test_demo_models_in_browser(browser, make_synth, tmp_path):
    """The demo's two models (`ours` and the baseline `sfmlearner-pytorch`) as checkpoints: both
    show the residual their warp would see as a real map (ours also its applied weight, the
    baseline its explainability mask), and the lowest-moving-AUC ranking orders the frames
    differently for each. With SFMWB_APP_DEMO_OUT=DIR (an `sfmwb demo --out DIR` folder) the
    demo's trained models, data and eval reports are used instead of untrained checkpoints, and
    with SFMWB_APP_SCREENSHOT_DEMO=FILE the page is saved there (docs/app.png is made that way)."""
    from test_diagnostics import _checkpoint

    from workbench.cli import main
    from workbench.demo import DEMO_VARIANTS

    demo = os.environ.get("SFMWB_APP_DEMO_OUT")  # an `sfmwb demo --out DIR` folder: its trained models
    if demo:
        data = Path(demo) / "data"
        models = tuple((v, Path(demo) / "runs" / v / "last.pt") for v in DEMO_VARIANTS)
        evals = tuple((v, Path(demo) / "reports" / f"{v}-depth.json") for v in DEMO_VARIANTS)
    else:
        data = make_synth(tmp_path / "data", scenes=1, frames=10, moving=3, seed=3)
        assert main(["essential", str(data), "--workers", "1", "--no-progress"]) == 0
        models = tuple(
            (v, _checkpoint(tmp_path / v / "best.pt", v, seed=k)) for k, v in enumerate(DEMO_VARIANTS)
        )
        evals = ()
    assert [n for n, _ in models] == ["ours", "sfmlearner-pytorch"]
    inputs = load_inputs(AppConfig(data=data, models=models, evals=evals), log=lambda m: None)
    assert not inputs.problems
    app = WorkbenchApp(inputs, port=_free_port(), log=lambda m: None).start()
    page = browser.new_page(viewport={"width": 1600, "height": 900})
    try:
        page.goto(app.url)
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodeRefFromName && "
            "'/clouds/sfmlearner-pytorch' in window.__viserMutable.nodeRefFromName",
            timeout=60_000,
        )
        if demo:  # a held-out scene (the eval reports cover those)
            app.scrub.gui_scene.value = os.environ.get("SFMWB_APP_SCREENSHOT_SCENE", app.dataset.names[-1])
        app.scrub.gui_frame.value = 4
        assert _wait(
            lambda: app.last_frame_info.get("frame") == 4 and app.rendered_version == app.state.version
        )
        info = app.last_frame_info["models"]
        for name in ("ours", "sfmlearner-pytorch"):
            seen = info[name]["maps"]["would_see"]
            assert np.isfinite(seen).mean() > 0.5 and np.nanmax(seen) > np.nanmin(seen) + 1e-5, name
            assert info[name]["e_source"] == "five-point cache"
        assert "applied" not in info["sfmlearner-pytorch"]["maps"]
        assert "applied" in info["ours"]["maps"]
        assert "five-point cache" in app.images.gui_metrics.content

        orders = {}
        app.failure.gui_ranking.value = "lowest moving-object AUC"
        for name in ("ours", "sfmlearner-pytorch"):
            app.failure.gui_model.value = name
            assert _wait(lambda: len(app.ranked) >= 4)
            values = [r.value for r in app.ranked]
            assert max(values) - min(values) > 1e-3 and max(abs(v - 0.5) for v in values) > 1e-3
            orders[name] = [r.frame for r in app.ranked]
        assert orders["ours"] != orders["sfmlearner-pytorch"], orders

        path = os.environ.get("SFMWB_APP_SCREENSHOT_DEMO")
        if path:  # docs/app.png: a frame with the pixel inspection open
            app.scrub.gui_frame.value = int(os.environ.get("SFMWB_APP_SCREENSHOT_FRAME", "4"))
            app.epi.gui_u.value, app.epi.gui_v.value = (
                int(x) for x in os.environ.get("SFMWB_APP_SCREENSHOT_PIXEL", "150,40").split(",")
            )
            close = page.locator(".mantine-Notification-closeButton")  # the software-WebGL notice
            if close.count():
                close.first.click()
        time.sleep(3.0)  # let the images arrive and render
        shot = _png(page)
        assert shot.std() > 5  # the page shows something
        if path:
            page.screenshot(path=path)
    finally:
        page.close()
        app.stop()
