"""DDP: `torchrun --nproc_per_node 2 -m workbench train ...` with gloo on CPU, tiny images."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_two_gloo_processes_train_and_rank0_checkpoint_loads(make_synth, tmp_path, tiny_train_argv):
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists():
        torchrun = shutil.which("torchrun")
    assert torchrun, "torchrun not found beside the interpreter"
    data = make_synth(tmp_path / "d", scenes=3, frames=7, height=32, width=96, val_scenes=1)
    out = tmp_path / "run"
    train_argv = tiny_train_argv(data, out, "--variant", "norm-only", "--steps", "3")
    train_argv += ["--val-every", "2", "--checkpoint-every", "2"]
    cmd = [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "workbench", *train_argv]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.count("trained to step 3") == 1  # rank 0 alone reports
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["step"] == 3 and ckpt["data_order"]["world_size"] == 2
    assert (out / "best.pt").is_file() and (out / "config.json").is_file()

    from workbench.inference import load_model

    model = load_model(out / "last.pt", device="cpu")
    x = torch.rand(1, 3, 32, 96) * 2 - 1
    with torch.no_grad():
        assert torch.isfinite(model.depth_net(x)[0]).all()
    # the keys are those of the plain networks (no DDP 'module.' prefix)
    assert not any(k.startswith("module.") for k in ckpt["depth_net"])
