"""Several browser clients at once: three websocket clients on 127.0.0.1 (the messages a browser
sends when a slider, dropdown or checkbox moves) change the frame, the scene, the clouds shown,
the colour mode and the point size while playback renders. No render may fail, and at the end
the state is what the handles show and the scene shows the state."""

from __future__ import annotations

import random
import socket
import threading
import time

import numpy as np
import pytest
from support.app import wait_rendered
from support.fake import write_predictions_from_gt

from workbench.app.server import AppConfig, WorkbenchApp, load_inputs
from workbench.memo import BoundedCache

STORM_S = 1.5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def models(synth_root, module_tmp):
    base = module_tmp.mktemp("concurrency_models")
    return {
        "ours": write_predictions_from_gt(synth_root, base / "ours", depth_noise=0.05, seed=1),
        "sfmlearner": write_predictions_from_gt(synth_root, base / "sfmlearner", depth_noise=0.2, seed=2),
    }


def _client(port: int, changes, stop: threading.Event, errors: list, seed: int) -> None:
    """One browser tab: connects, reads what the server sends, and sends GUI updates."""
    import msgspec
    import viser
    from websockets.sync.client import connect

    rng = random.Random(seed)
    try:
        with connect(
            f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None
        ) as ws:
            # a browser's first message: its camera (then the server counts it as a client)
            camera = {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [0.0, 0.0, -5.0],
                "fov": 1.0,
                "near": 0.01,
                "far": 1000.0,
                "image_height": 480,
                "image_width": 640,
                "look_at": [0.0, 0.0, 0.0],
                "up_direction": [0.0, -1.0, 0.0],
            }
            ws.send(msgspec.msgpack.encode(camera))
            while not stop.is_set():
                uuid, value = changes(rng)
                msg = {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}
                ws.send(msgspec.msgpack.encode(msg))
                try:  # drain what the renders broadcast, as a browser does
                    while True:
                        ws.recv(timeout=0.01)
                except TimeoutError:
                    pass
    except Exception as e:  # reported by the test
        errors.append(e)


def test_three_clients_during_playback(synth_root, models, capfd):
    logs: list[str] = []
    cfg = AppConfig(data=synth_root, models=tuple(models.items()), port=_free_port())
    app = WorkbenchApp(load_inputs(cfg, log=lambda m: None), port=cfg.port, log=logs.append).start()
    try:
        sc, view = app.scrub, app.view
        n = app.state.n_frames()
        names = list(app.dataset.names)
        toggles = list(view.gui_visible.values())
        handles = [
            (sc.gui_frame, lambda r: r.randrange(n)),
            (sc.gui_frame, lambda r: r.randrange(n)),
            (sc.gui_scene, lambda r: r.choice(names)),
            (view.gui_color, lambda r: r.choice(["image", "error", "cloud"])),
            (view.gui_point_size, lambda r: r.choice([0.05, 0.1, 0.2])),
            *[(h, lambda r: r.random() < 0.5) for h in toggles],
            (view.gui_camera, lambda r: True),  # a click: moves every client's camera
        ]

        def changes(rng):
            h, value = rng.choice(handles)
            return h._impl.uuid, value(rng)

        sc.gui_fps.value = 30.0
        sc.gui_play.value = True  # a click: playback renders a frame every 33 ms
        assert app.state.view.playing
        stop, errors = threading.Event(), []
        clients = [
            threading.Thread(target=_client, args=(app.port, changes, stop, errors, k)) for k in range(3)
        ]
        for t in clients:
            t.start()
        deadline = time.monotonic() + 20
        while len(app.server.get_clients()) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(app.server.get_clients()) == 3
        renders_before = app.rendered_version
        time.sleep(STORM_S)
        stop.set()
        for t in clients:
            t.join(timeout=20)
        assert not errors, errors
        sc.gui_play.value = True  # pause
        assert not app.state.view.playing
        assert app.rendered_version > renders_before  # it rendered during the storm

        def consistent() -> bool:
            v = app.state.view
            return (
                v.frame == sc.gui_frame.value
                and v.scene == sc.gui_scene.value
                and v.color_mode == view.gui_color.value
                and v.point_size == pytest.approx(view.gui_point_size.value)
                and all(v.is_visible(k) == bool(h.value) for k, h in view.gui_visible.items())
            )

        deadline = time.monotonic() + 10  # the last callbacks may still be queued in viser's pool
        while not consistent() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert consistent(), (app.state.view, sc.gui_frame.value, sc.gui_scene.value)
        app.request_render()
        wait_rendered(app)
        info = app.last_frame_info
        assert (info["scene"], info["frame"]) == (app.state.view.scene, app.state.view.frame)
        for name, cloud in app.scene_view.clouds.items():
            assert cloud.visible == app.state.view.is_visible(name)
    finally:
        app.stop()
    failed = [m for m in logs if "failed" in m]
    assert not failed, failed
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, out + err


def test_a_late_callback_cannot_undo_a_newer_value(synth_root, models):
    """Two clients move the frame slider, to 3 then to 7; the first one's callback is slow to
    write the state. Afterwards state and slider agree on 7 (a callback reads the value it
    writes under the app's GUI lock, not before it)."""
    cfg = AppConfig(data=synth_root, models=tuple(models.items()), port=_free_port())
    app = WorkbenchApp(load_inputs(cfg, log=lambda m: None), port=cfg.port, log=lambda m: None).start()
    try:
        update, slow = app.state.update, [True]

        def slow_first(**changes):
            if "frame" in changes and slow:
                slow.clear()
                time.sleep(0.2)
            return update(**changes)

        app.state.update = slow_first
        first = threading.Thread(target=lambda: setattr(app.scrub.gui_frame, "value", 3))
        first.start()
        time.sleep(0.05)
        app.scrub.gui_frame.value = 7
        first.join()
        assert app.scrub.gui_frame.value == 7 and app.state.view.frame == 7
    finally:
        app.stop()


def test_bounded_cache_under_threads():
    """The one cache of values the app's threads share: never above its size, no lost reads
    while other threads evict."""
    cache = BoundedCache(8)
    errors = []

    def hammer(k):
        rng = np.random.default_rng(k)
        try:
            for _ in range(3000):
                key = int(rng.integers(0, 32))
                assert cache.get_or_make(key, lambda key=key: key * 2) == key * 2
                assert len(cache) <= 8
        except Exception as e:  # reported below
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(cache) == 8
    cache.get_or_make(100, lambda: 1)
    assert 100 in cache and len(cache) == 8  # the least recently used went
