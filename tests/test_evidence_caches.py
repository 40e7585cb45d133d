"""The in-memory caches of workbench.diagnostics.sources: the five-point caches a long-running app
loads stay within their bound (least recently used out) and give every thread the right E while
other threads load and evict."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from workbench.cli import main
from workbench.diagnostics import sources


@pytest.fixture(scope="module")
def scene(module_tmp):
    """One small synthetic scene with its five-point cache (essential_L3_s1.npz)."""
    from workbench.data.folders import list_scenes
    from workbench.data.synth import SynthConfig, generate

    root = module_tmp.mktemp("evidence_caches")
    generate(root, SynthConfig(scenes=1, frames=5, height=64, width=208, moving=1, seed=4, layout="folders"))
    assert main(["essential", str(root), "--workers", "1", "--no-progress"]) == 0
    scene = list_scenes(root)[0]
    assert (scene.path / "essential_L3_s1.npz").is_file()
    return scene


def _touch(path, k: int) -> None:
    """Give `path` the k-th of a set of distinct modification times (a new cache key each)."""
    ns = 1_700_000_000_000_000_000 + k * 1_000_000_000
    os.utime(path, ns=(ns, ns))


def test_five_point_caches_are_bounded_least_recently_used_out(scene):
    cache = sources.ESSENTIAL_CACHES
    cache.clear()
    path = scene.path / "essential_L3_s1.npz"
    want, ok, src = sources.snippet_essential(scene, 2, [1, 3])
    assert src == "five-point cache" and ok.any()
    keys = []
    for k in range(cache.size + 3):  # every modification time is another file version
        _touch(path, k)
        keys.append((str(path), path.stat().st_mtime_ns))
        E, ok_k, src = sources.snippet_essential(scene, 2, [1, 3])
        assert src == "five-point cache"
        np.testing.assert_array_equal(E, want)
        np.testing.assert_array_equal(ok_k, ok)
        assert len(cache) <= cache.size
    assert len(cache) == cache.size
    assert all(key not in cache for key in keys[:3])  # the oldest went
    assert all(key in cache for key in keys[3:])
    # a use keeps an entry: read the oldest left, add one more, and the next oldest goes instead
    _touch(path, 3)
    sources.snippet_essential(scene, 2, [1, 3])
    _touch(path, cache.size + 3)
    sources.snippet_essential(scene, 2, [1, 3])
    assert keys[3] in cache and keys[4] not in cache and len(cache) == cache.size


def test_five_point_caches_under_threads(scene):
    """Threads that load and evict at once (more file versions than the bound) all read the E of
    the file, and the cache never holds more than its size."""
    cache = sources.ESSENTIAL_CACHES
    cache.clear()
    path = scene.path / "essential_L3_s1.npz"
    want, ok, _ = sources.snippet_essential(scene, 2, [1, 3])
    errors: list[BaseException] = []

    def hammer(seed: int) -> None:
        rng = np.random.default_rng(seed)
        try:
            for _ in range(12):
                _touch(path, int(rng.integers(0, 2 * cache.size)))
                E, ok_k, src = sources.snippet_essential(scene, 2, [1, 3])
                assert src == "five-point cache"
                np.testing.assert_array_equal(E, want)
                np.testing.assert_array_equal(ok_k, ok)
                assert len(cache) <= cache.size
        except BaseException as e:  # reported below
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert 0 < len(cache) <= cache.size
