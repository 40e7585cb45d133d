"""`sfmwb view` in a real browser: headless Chromium (Debian's) through playwright, per tooling.md.

The page must show the recording: the Rerun UI itself is almost grey, the recording's images,
depth maps and point cloud are colourful, so the share of saturated pixels in a screenshot tells
a rendered recording from a blank page, the welcome screen or the crash page.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.recording.training import TrainingRecorder

CHROMIUM = "/usr/bin/chromium"
SFMWB = Path(sys.executable).with_name("sfmwb")

pytestmark = pytest.mark.browser


def _require_browser():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")


def saturated_fraction(png_bytes: bytes) -> float:
    """Share of pixels whose channels differ by more than 80 grey levels (colourful content)."""
    import cv2

    img = cv2.imdecode(np.frombuffer(png_bytes, np.uint8), cv2.IMREAD_COLOR).astype(np.int16)
    spread = img.max(2) - img.min(2)
    return float((spread > 80).mean())


def make_recording(path: Path, height: int = 64, width: int = 208) -> Path:
    sys.path.insert(0, str(Path(__file__).parent))
    import test_recording_training as T

    rec = TrainingRecorder.open(path, run_name="browser test", log_images_every=2)
    rec.on_start({"variant": "ours"})
    for step in range(1, 6):
        rec.on_step(*T.make_step(step, H=height, W=width))
    rec.on_end()
    return path


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_web_viewer_shows_the_recording(tmp_path):
    _require_browser()
    from playwright.sync_api import sync_playwright

    # SFMWB_VIEW_RRD=FILE.rrd: that recording instead (docs/recording_kitti0926.png is the
    # drive's training recording, saved with SFMWB_SCREENSHOT=PATH)
    rrd = Path(os.environ.get("SFMWB_VIEW_RRD") or make_recording(tmp_path / "train.rrd"))
    proc = subprocess.Popen(
        [str(SFMWB), "view", str(rrd), "--renderer", "webgl"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        url = None
        deadline = time.monotonic() + 30
        lines = []
        while time.monotonic() < deadline and url is None:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.strip().startswith("http://127.0.0.1:"):
                url = line.strip()
        assert url, f"sfmwb view printed no URL: {''.join(lines)}"
        assert "renderer=webgl" in url
        web_port = int(url.split(":")[2].split("/")[0])

        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"],
            )
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(url)
            frac, shot = 0.0, b""
            # a real drive's recording has more white space (sparse LiDAR, empty moving-map views)
            want = 0.02 if os.environ.get("SFMWB_VIEW_RRD") else 0.08
            # software WebGL on 2 busy cores can take most of a minute for one frame: a screenshot
            # waits for it (playwright's default of 30 s timed the test out in a full run)
            shot_timeout_ms = 90_000
            deadline = time.monotonic() + 150
            while time.monotonic() < deadline:
                time.sleep(3)
                shot = page.screenshot(timeout=shot_timeout_ms)
                frac = saturated_fraction(shot)
                if frac > want:
                    # let the remaining views finish loading; a long recording streams in for
                    # longer (SFMWB_VIEW_SETTLE_S, for a docs screenshot of its last step)
                    time.sleep(float(os.environ.get("SFMWB_VIEW_SETTLE_S", "2")))
                    shot = page.screenshot(timeout=shot_timeout_ms)
                    frac = saturated_fraction(shot)
                    break
            body = page.inner_text("body").lower()
            out = os.environ.get("SFMWB_SCREENSHOT")
            if out:
                Path(out).write_bytes(shot)
            (tmp_path / "viewer.png").write_bytes(shot)
            browser.close()
        assert "panic" not in body and "crash" not in body, body[:500]
        assert frac > want, (
            f"the page does not show the recording (saturated share {frac:.3f}); see {tmp_path}/viewer.png"
        )

        # Ctrl-C stops it cleanly, and frees the port
        proc.send_signal(signal.SIGINT)
        assert proc.wait(15) == 0
        time.sleep(0.5)
        assert not _port_open(web_port)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_view_refuses_a_missing_or_foreign_file(tmp_path):
    r = subprocess.run([str(SFMWB), "view", str(tmp_path / "none.rrd")], capture_output=True, text=True)
    assert r.returncode == 2 and "none.rrd" in r.stderr
    bad = tmp_path / "bad.rrd"
    bad.write_text("hello")
    r = subprocess.run([str(SFMWB), "view", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.rrd" in r.stderr and "not a Rerun recording" in r.stderr


def test_viewer_url_format():
    from workbench.recording.viewer import viewer_url

    url = viewer_url("127.0.0.1", 9090, 9876, "webgl")
    assert url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl"
