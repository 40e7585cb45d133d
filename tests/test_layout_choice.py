"""workbench.training.layout_choice: the networks' memory layout chosen per device from a
measurement (--channels-last / --no-channels-last unset), cached per machine and configuration."""

from __future__ import annotations

import json

import pytest
import torch

from workbench.training.config import TrainConfig
from workbench.training.layout_choice import choose_channels_last, layout_cache_path
from workbench.training.trainer import make_networks

CPU = torch.device("cpu")


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("SFMWB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr("os.getloadavg", lambda: (0.0, 0.0, 0.0))  # an idle machine (see below)
    return tmp_path / "cache"


def _cfg(**kw):
    return TrainConfig(**{"height": 32, "width": 96, "batch_size": 2, "variant": "norm-only", **kw})


def _choose(cfg, built):
    def make(cl):
        built.append(cl)
        return make_networks(cfg.arch(), cfg, CPU, channels_last=cl)

    return choose_channels_last(cfg, CPU, "fp32", make)


def test_an_explicit_layout_is_kept_and_nothing_is_measured(cache_dir):
    for value in (True, False):
        built = []
        choice = _choose(_cfg(channels_last=value), built)
        assert choice.channels_last is value and built == [] and "set by" in choice.how
    assert not layout_cache_path().exists()


def test_unset_measures_both_caches_the_faster_and_keeps_the_random_state(cache_dir):
    torch.manual_seed(5)
    before = torch.random.get_rng_state()
    built = []
    first = _choose(_cfg(), built)
    assert sorted(built) == [False, True]  # both layouts were built and timed
    assert torch.equal(torch.random.get_rng_state(), before)  # the run's seeded init is untouched
    stored = json.loads(layout_cache_path().read_text())
    (entry,) = stored.values()
    seconds = entry["seconds"]
    assert entry["channels_last"] == (seconds["channels_last"] < seconds["contiguous"])
    assert first.channels_last == entry["channels_last"] and first.how.startswith("measured")

    built.clear()
    again = _choose(_cfg(), built)
    assert built == [] and again.channels_last == first.channels_last and again.how.startswith("cached")

    built.clear()
    _choose(_cfg(height=64, width=96), built)  # another size is another measurement
    assert sorted(built) == [False, True] and len(json.loads(layout_cache_path().read_text())) == 2


def test_a_damaged_cache_is_measured_again_and_rewritten_whole(cache_dir):
    layout_cache_path().parent.mkdir(parents=True)
    layout_cache_path().write_text('{"half a fi')
    built = []
    choice = _choose(_cfg(), built)
    assert sorted(built) == [False, True] and choice.how.startswith("measured")
    assert len(json.loads(layout_cache_path().read_text())) == 1
    assert [p.name for p in layout_cache_path().parent.iterdir()] == ["layout.json"]  # no temporary left


def test_the_cli_leaves_it_unset_by_default_and_the_config_round_trips(tmp_path, monkeypatch):
    from workbench.cli import build_parser
    from workbench.commands.train import config_from_args

    (tmp_path / "DATA").mkdir()  # DATA is checked to be a folder as it is parsed
    monkeypatch.chdir(tmp_path)
    parser = build_parser()
    for flags, expected in (([], None), (["--channels-last"], True), (["--no-channels-last"], False)):
        args = parser.parse_args(["train", "DATA", "--out", "RUN", *flags])
        cfg = config_from_args(args)
        assert cfg.channels_last is expected
        assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_a_measurement_on_a_loaded_machine_is_used_but_not_cached(cache_dir, monkeypatch):
    import os

    monkeypatch.setattr("os.getloadavg", lambda: (3.0 * (os.cpu_count() or 1), 0.0, 0.0))
    built = []
    choice = _choose(_cfg(), built)
    assert sorted(built) == [False, True] and "not cached: load average" in choice.how
    assert not layout_cache_path().exists()
    built.clear()
    _choose(_cfg(), built)
    assert sorted(built) == [False, True]  # measured again
