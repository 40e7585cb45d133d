"""The trainer: exact resume, atomic checkpoints, non-finite steps, refusals, observers."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from workbench.cli import main
from workbench.errors import WorkbenchError
from workbench.training.checkpoint import load_checkpoint, make_checkpoint, save_checkpoint
from workbench.training.config import VARIANT_NAMES, TrainConfig
from workbench.training.observers import BaseObserver
from workbench.training.trainer import train

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(height=32, width=96, batch_size=2, workers=0, progress=False, val_batches=1)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """2 shared cores: one intra-op thread is several times faster than two fighting for them."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def data(make_synth, module_tmp):
    return make_synth(module_tmp.mktemp("train_data"), scenes=3, frames=7, height=32, width=96, val_scenes=1)


def cfg_for(data, out, **kw):
    # the layout fixed: measured, it may differ between two runs on a loaded machine, and two
    # runs compared bit for bit must train in the same one
    return TrainConfig(
        data=str(data), out=str(out), **{"variant": "norm-only", "channels_last": False, **TINY, **kw}
    )


class Kill(BaseObserver):
    """Raises KeyboardInterrupt (as Ctrl-C would) after step `at`, before that step's checkpoint."""

    def __init__(self, at):
        self.at = at

    def on_step(self, info, batch, model_out, objective):
        if info.step == self.at:
            raise KeyboardInterrupt


class Steps(BaseObserver):
    def __init__(self):
        self.steps, self.skipped, self.vals = [], [], []

    def on_step(self, info, batch, model_out, objective):
        self.steps.append(info.step)
        assert {"tgt_img", "src_imgs", "K", "E_ts", "E_valid"} <= set(batch)
        assert len(model_out.disps) == 4 and model_out.T_src_tgt.shape[-2:] == (4, 4)
        assert objective.total.dim() == 0
        if info.skipped:
            self.skipped.append(info.step)

    def on_validation(self, step, val_loss):
        self.vals.append((step, val_loss))


def assert_same_weights(a: Path, b: Path):
    ca, cb = torch.load(a, weights_only=True), torch.load(b, weights_only=True)
    assert ca["step"] == cb["step"]
    for net in ("depth_net", "pose_net"):
        assert ca[net].keys() == cb[net].keys()
        for k in ca[net]:
            assert torch.equal(ca[net][k], cb[net][k]), f"{net}.{k} differs"
    sa, sb = ca["optimizer"]["state"], cb["optimizer"]["state"]
    for k in sa:
        assert torch.equal(sa[k]["exp_avg_sq"], sb[k]["exp_avg_sq"])
    assert ca["data_order"] == cb["data_order"]


def run_interrupted(data, out, steps, kill_at, every, val_every=None):
    cfg = cfg_for(data, out, steps=steps, checkpoint_every=every, val_every=val_every or every)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, observers=[Kill(kill_at)])
    assert load_checkpoint(out / "last.pt")["step"] == kill_at  # saved by the interrupt
    return train(cfg, resume=True)


def test_train_options_parse_without_torch():
    """The variants and ObjectiveConfig (whose fields are options) load without torch, so that
    `sfmwb train --help` and bad options answer at once."""
    import subprocess
    import sys

    code = (
        "import argparse, sys\n"
        "from workbench.commands import train\n"
        "p = argparse.ArgumentParser(); train.add_arguments(p)\n"
        "a = p.parse_args(['.', '--out', 'R', '--residual', 'sampson_px', '--variant', 'ours'])\n"
        "assert a.residual == 'sampson_px', a\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert "sfmlearner-pytorch" in VARIANT_NAMES


def test_resume_is_exact(data, tmp_path):
    """8 steps straight == 5 steps ended by an interrupt (which saves last.pt) and a resume, bit for bit.
    10 training snippets (2 scenes x 5), batch 2: 5 batches an epoch, so the run crosses an epoch."""
    straight = train(cfg_for(data, tmp_path / "a", steps=8, checkpoint_every=4, val_every=8))
    assert straight.step == 8 and (tmp_path / "a" / "best.pt").is_file()
    resumed = run_interrupted(data, tmp_path / "b", steps=8, kill_at=5, every=4, val_every=8)
    assert resumed.step == 8
    assert_same_weights(tmp_path / "a" / "last.pt", tmp_path / "b" / "last.pt")
    # the run moved away from its start
    c = load_checkpoint(tmp_path / "a" / "last.pt")
    assert c["best_val_loss"] is not None and c["data_order"] == {
        "epoch": 1,
        "batch": 3,
        "seed": 0,
        "world_size": 1,
    }


def test_a_resumed_run_keeps_the_layout_it_was_trained_in(data, tmp_path, monkeypatch):
    """With the layout unset the trainer measures it; a resume must not measure again (on a
    loaded machine the other layout may win, and its float sums differ): it takes last.pt's."""
    from workbench.training import layout_choice

    choices = iter([True, False])  # a first measurement says channels-last, a second contiguous
    monkeypatch.setattr(
        layout_choice,
        "choose_channels_last",
        lambda *a, **k: layout_choice.LayoutChoice(next(choices), "measured (test)"),
    )
    out = tmp_path / "run"
    cfg = cfg_for(data, out, steps=4, checkpoint_every=2, val_every=4, channels_last=None)
    assert cfg.channels_last is None
    with pytest.raises(KeyboardInterrupt):
        train(cfg, observers=[Kill(3)])
    assert load_checkpoint(out / "last.pt")["channels_last"] is True
    train(cfg, resume=True)
    assert load_checkpoint(out / "last.pt")["channels_last"] is True
    assert next(choices) is False  # never asked a second time


def test_channels_last_trains_like_contiguous_and_resumes_either_way(data, tmp_path):
    """--channels-last (the fine layers) changes the memory layout only: the same losses to float tolerance, a
    checkpoint that loads into contiguous networks, and a resume that may switch the layout."""
    from models.arch import build_networks
    from workbench.training.trainer import make_networks

    cfg = cfg_for(data, tmp_path / "cl", steps=4, checkpoint_every=2, val_every=4, channels_last=True)
    nets = make_networks(cfg.arch(), cfg, torch.device("cpu"))
    conv = next(m for m in nets.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.weight.is_contiguous(memory_format=torch.channels_last) and not conv.weight.is_contiguous()
    assert nets.depth_net.conv5[0].weight.is_contiguous()  # the deep layers stay contiguous (models.layout)

    def losses(run):
        rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        return [r["loss"] for r in rows if r.get("event") == "step"]

    train(cfg_for(data, tmp_path / "plain", steps=4, checkpoint_every=2, val_every=4, channels_last=False))
    train(cfg)
    assert losses(tmp_path / "cl") == pytest.approx(losses(tmp_path / "plain"), rel=1e-3)
    ck = load_checkpoint(tmp_path / "cl" / "last.pt")
    depth, pose = build_networks(ck["arch"])
    depth.load_state_dict(ck["depth_net"])
    pose.load_state_dict(ck["pose_net"])
    more = cfg_for(data, tmp_path / "cl", steps=6, checkpoint_every=2, val_every=4, channels_last=False)
    assert train(more, resume=True).step == 6


@pytest.mark.slow
def test_resume_20_equals_10_kill_resume_10(data, tmp_path):
    train(cfg_for(data, tmp_path / "a", steps=20, checkpoint_every=10, val_every=10))
    run_interrupted(data, tmp_path / "b", steps=20, kill_at=13, every=10)
    assert_same_weights(tmp_path / "a" / "last.pt", tmp_path / "b" / "last.pt")


def test_checkpoint_contents_and_config(data, tmp_path):
    obs = Steps()
    train(cfg_for(data, tmp_path / "r", steps=3, checkpoint_every=2, val_every=2), observers=[obs])
    assert obs.steps == [1, 2, 3] and [s for s, _ in obs.vals] == [2, 3]
    ckpt = torch.load(tmp_path / "r" / "last.pt", weights_only=True)
    for key in (
        "format",
        "version",
        "step",
        "variant",
        "config",
        "arch",
        "depth_net",
        "pose_net",
        "optimizer",
        "rng",
        "data_order",
        "best_val_loss",
    ):
        assert key in ckpt
    assert ckpt["format"] == "sfmwb-checkpoint" and ckpt["step"] == 3 and ckpt["variant"] == "norm-only"
    assert ckpt["arch"]["normalize_output"] is True and ckpt["arch"]["pose_net"] == "PoseNet"
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    assert TrainConfig.from_dict(saved) == TrainConfig.from_dict(ckpt["config"])
    assert saved["height"] == 32 and saved["lr"] == 2e-4
    best = torch.load(tmp_path / "r" / "best.pt", weights_only=True)
    assert best["best_val_loss"] == min(v for _, v in obs.vals)
    from workbench.inference import load_model

    m = load_model(tmp_path / "r" / "last.pt", device="cpu")
    assert m.height == 32 and m.width == 96 and m.variant == "norm-only"


def test_nonfinite_steps_are_skipped_then_stop(data, tmp_path):
    from losses.objective import compute_objective

    calls = {"n": 0}

    def flaky(*args, **kw):
        out = compute_objective(*args, **kw)
        calls["n"] += 1
        if calls["n"] in (2, 4, 5, 6):  # training calls only (validation is at the end, never reached)
            return out._replace(total=out.total * float("nan"))
        return out

    obs = Steps()
    cfg = cfg_for(data, tmp_path / "r", steps=10, checkpoint_every=3, val_every=100, max_nonfinite=3)
    with pytest.raises(
        WorkbenchError, match=r"3 non-finite losses in a row \(steps 4..6\).*step 3\) is kept"
    ):
        train(cfg, observers=[obs], objective_fn=flaky)
    assert obs.skipped == [2, 4, 5, 6]
    ckpt = load_checkpoint(tmp_path / "r" / "last.pt")
    assert ckpt["step"] == 3
    lines = [json.loads(x) for x in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines if r["event"] == "skipped"] == [2, 4, 5, 6]


def test_resume_refuses_another_variant_or_architecture(data, tmp_path):
    out = tmp_path / "r"
    train(cfg_for(data, out, steps=1))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(WorkbenchError, match="variant 'norm-only'.*nothing was written"):
        train(cfg_for(data, out, steps=2, variant="sfmlearner-noexp"), resume=True)
    with pytest.raises(WorkbenchError, match="architecture differs"):
        train(cfg_for(data, out, steps=2, batch_norm="on"), resume=True)  # auto is off for norm-only
    with pytest.raises(WorkbenchError, match="cannot resume with other settings.*height"):
        train(cfg_for(data, out, steps=2, height=40), resume=True)
    with pytest.raises(WorkbenchError, match="exists; pass --resume"):
        train(cfg_for(data, out, steps=2))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_resume_refuses_a_checkpoint_whose_stored_config_does_not_load(data, tmp_path):
    """A damaged stored config is named with its field, and nothing in the run is touched."""
    out = tmp_path / "r"
    train(cfg_for(data, out, steps=1))
    ckpt = load_checkpoint(out / "last.pt")
    save_checkpoint(out / "last.pt", {**ckpt, "config": {**ckpt["config"], "lr": "fast"}})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(WorkbenchError) as e:
        train(cfg_for(data, out, steps=2), resume=True)
    stored = f"{out / 'last.pt'} (its stored config)"
    assert str(e.value).startswith(f"{stored}: field lr: must be a number, got 'fast'")
    assert str(e.value).endswith("; nothing was written")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_run_stored_in_the_previous_config_format_resumes_and_loads(data, tmp_path):
    """Users' runs hold the config as the version before the typed tree wrote it: the objective as
    KEY=VALUE items (values guessed: smooth_decay 2 an int) beside the resolved objective_config.
    Such a run loads, resumes exactly with the same objective, and is refused with another one."""
    from workbench.inference import load_model

    objective = {"smooth_weight": 0.3, "smooth_decay": 2.0}
    sched = dict(checkpoint_every=2, val_every=4, channels_last=False)  # one layout: bit-equal weights
    out = tmp_path / "r"
    train(cfg_for(data, out, steps=2, objective=objective, **sched))
    ckpt = load_checkpoint(out / "last.pt")
    old = dict(ckpt["config"])
    old["objective"] = ("smooth_weight=0.3", "smooth_decay=2")
    old["objective_config"] = {**old["objective_config"], "smooth_decay": 2}
    save_checkpoint(out / "last.pt", {**ckpt, "config": old})
    (out / "config.json").write_text(json.dumps(old))
    stored = TrainConfig.from_dict(load_model(out / "last.pt", device="cpu").config)
    assert stored.objective_config.smooth_weight == 0.3 and stored.objective_config.smooth_decay == 2.0
    other = cfg_for(data, out, steps=4, objective={**objective, "smooth_weight": 0.1}, **sched)
    with pytest.raises(
        WorkbenchError, match=re.escape("settings (objective smooth_weight 0.3 -> 0.1); nothing")
    ):
        train(other, resume=True)
    assert train(other.replace(objective=objective), resume=True).step == 4
    train(cfg_for(data, tmp_path / "straight", steps=4, objective=objective, **sched))
    assert_same_weights(tmp_path / "straight" / "last.pt", out / "last.pt")


@pytest.mark.slow
def test_cli_train_and_resume(data, tmp_path, capsys, tiny_train_argv):
    out = tmp_path / "run"
    args = tiny_train_argv(data, out, "--variant", "norm-only", "--val-batches", "1")
    assert main(args + ["--steps", "2"]) == 0
    assert main(args + ["--steps", "3", "--resume"]) == 0
    assert load_checkpoint(out / "last.pt")["step"] == 3
    assert main(args + ["--steps", "4", "--variant", "sfmlearner-noexp", "--resume"]) == 2
    assert "nothing was written" in capsys.readouterr().err


def test_epipolar_variant_needs_the_cache(make_synth, tmp_path, capsys, tiny_train_argv):
    root = make_synth(tmp_path / "d", scenes=2, frames=5, height=32, width=96, val_scenes=1)
    args = tiny_train_argv(root, tmp_path / "r", "--steps", "1")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "sfmwb essential" in err and not (tmp_path / "r").exists()
    assert main(["essential", str(root)]) == 0
    assert main(args) == 0  # 'ours' with its five-point cache
    assert load_checkpoint(tmp_path / "r" / "last.pt")["variant"] == "ours"


@pytest.mark.slow
def test_bf16_and_workers(data, tmp_path):
    r = train(cfg_for(data, tmp_path / "r", steps=2, precision="bf16", workers=1, val_every=2))
    assert r.step == 2 and torch.isfinite(torch.tensor(r.last_loss))


@pytest.mark.parametrize(
    ("amx", "avx512_bf16", "asked", "expected"),
    [
        (True, False, "auto", "bf16"),
        (False, True, "auto", "bf16"),
        (False, False, "auto", "fp32"),  # emulated bf16 would be slower than fp32
        (True, True, "fp32", "fp32"),  # fp32 is one flag away
        (False, False, "bf16", "bf16"),  # asked for: used, native or not
    ],
)
def test_precision_auto_is_bf16_where_the_cpu_has_it(
    monkeypatch, tmp_path, amx, avx512_bf16, asked, expected
):
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    cfg = TrainConfig(data=str(tmp_path), out=str(tmp_path / "r"), precision=asked)
    assert cfg.resolved_precision(torch.device("cpu")) == expected


def test_the_start_event_names_the_precision_used(data, tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    train(cfg_for(data, tmp_path / "r", steps=1, val_every=1, precision="auto"))
    rows = [json.loads(x) for x in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()]
    start = next(r for r in rows if r.get("event") == "start")
    assert start["precision"] == "fp32"
    assert json.loads((tmp_path / "r" / "config.json").read_text())["precision"] == "auto"


def test_training_without_record_never_imports_rerun(data, tmp_path):
    code = (
        "import sys; from workbench.training.trainer import train;"
        "from workbench.training.config import TrainConfig;"
        f"train(TrainConfig(data={str(data)!r}, out={str(tmp_path / 'r')!r}, variant='norm-only', steps=1, "
        "height=32, width=96, batch_size=2, workers=0, progress=False, val_batches=1));"
        "assert 'rerun' not in sys.modules, 'rerun imported'; print('ok')"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, env=ENV
    )
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]


def test_a_kill_during_a_checkpoint_write_leaves_a_loadable_file(tmp_path):
    """SIGKILL a process that rewrites a ~30 MB checkpoint in a loop; what is left always loads."""
    path = tmp_path / "last.pt"
    big = {"w": torch.zeros(7_500_000)}
    save_checkpoint(
        path, make_checkpoint(step=0, variant="ours", config={}, arch={}, depth_net=big, pose_net={})
    )
    code = (
        "import sys, torch; from workbench.training.checkpoint import make_checkpoint, save_checkpoint\n"
        "big = {'w': torch.zeros(7_500_000)}\n"
        "print('ready', flush=True)\n"
        "for i in range(1, 10**6):\n"
        f"    save_checkpoint({str(path)!r}, make_checkpoint(step=i, variant='ours', config={{}}, arch={{}}, "
        "depth_net={'w': big['w'] + i}, pose_net={}))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True, env=ENV
    )
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(1.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    ckpt = load_checkpoint(path)
    assert float(ckpt["depth_net"]["w"][0]) == ckpt["step"]  # a whole file, of one consistent write
    # leftovers are hidden temporary files only
    assert all(p.name.startswith(".last.pt.") for p in tmp_path.iterdir() if p.name != "last.pt")


def test_record_writes_a_recording_of_the_same_losses(data, tmp_path):
    """--record attaches the Rerun TrainingRecorder (an observer commands/train.py passes in: the
    trainer imports no Rerun); its loss curve is the trainer's own loss."""
    from workbench.recording import paths
    from workbench.recording.reader import open_recording

    rrd = tmp_path / "train.rrd"
    obs = []

    class Losses(BaseObserver):
        def on_step(self, info, batch, model_out, objective):
            obs.append((info.step, info.loss))

    from workbench.recording.training import RecordingObserver

    cfg = cfg_for(data, tmp_path / "r", steps=2, val_every=2, record=str(rrd), log_images_every=1)
    train(cfg, observers=[Losses(), RecordingObserver.for_config(cfg)])  # as `sfmwb train` does
    rec = open_recording(rrd)
    steps, values = rec.scalars(paths.LOSS_TOTAL)
    assert list(steps) == [1, 2]
    np.testing.assert_allclose(values, [loss for _, loss in obs], rtol=1e-6)
    vsteps, _ = rec.scalars(paths.VAL_LOSS)
    assert list(vsteps) == [2]


def test_rng_states_survive_a_weights_only_round_trip(tmp_path):
    import random

    from workbench.training.checkpoint import capture_rng, restore_rng

    np.random.normal()  # leave a cached gaussian in numpy's state
    random.gauss(0, 1)
    path = tmp_path / "rng.pt"
    torch.save(capture_rng(), path)
    first = (torch.rand(3), np.random.rand(3), np.random.normal(), random.random(), random.gauss(0, 1))
    restore_rng(torch.load(path, weights_only=True))
    again = (torch.rand(3), np.random.rand(3), np.random.normal(), random.random(), random.gauss(0, 1))
    assert torch.equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert first[2:] == again[2:]


def test_init_starts_from_another_runs_networks(data, tmp_path):
    """--init: a fine-tune starts from the checkpoint's weights (new optimiser, step 0); networks
    of another shape are refused naming the file."""
    from workbench.errors import WorkbenchError

    first = tmp_path / "first"
    train(cfg_for(data, first, steps=2, checkpoint_every=2, val_every=2))
    tuned = tmp_path / "tuned"
    result = train(
        cfg_for(data, tuned, steps=1, checkpoint_every=1, val_every=1, lr=1e-12, init=str(first / "last.pt"))
    )
    assert result.step == 1
    a, b = load_checkpoint(first / "last.pt"), load_checkpoint(tuned / "last.pt")
    diff = max(
        (a["depth_net"][k].float() - b["depth_net"][k].float()).abs().max().item() for k in a["depth_net"]
    )
    assert diff < 1e-6  # one step at lr 1e-12 from the same weights (seed 1 would start elsewhere)
    fresh = tmp_path / "fresh"
    train(cfg_for(data, fresh, steps=1, checkpoint_every=1, val_every=1, lr=1e-12, seed=1))  # another init
    c = load_checkpoint(fresh / "last.pt")
    assert (
        max(
            (a["depth_net"][k].float() - c["depth_net"][k].float()).abs().max().item() for k in a["depth_net"]
        )
        > 1e-3
    )
    assert b["config"]["init"] == str(first / "last.pt") and b["step"] == 1

    # a PoseExpNet checkpoint (the mask decoder) into norm-only's PoseNet: refused, naming the file
    masked = tmp_path / "masked"
    train(cfg_for(data, masked, steps=1, checkpoint_every=1, val_every=1, variant="sfmlearner"))
    with pytest.raises(
        WorkbenchError, match=f"{masked / 'last.pt'}: its networks .* do not fit variant norm-only"
    ):
        train(cfg_for(data, tmp_path / "bad", steps=1, init=str(masked / "last.pt")))
    assert not (tmp_path / "bad" / "last.pt").exists()
