"""`sfmwb demo --quick` end to end, in a subprocess as a user runs it; then what it wrote is checked."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from workbench.demo import DEPTH_KEYS, POSE_KEYS
from workbench.recording import paths
from workbench.recording.reader import open_recording


@pytest.fixture(scope="module")
def demo_out(module_tmp):
    out = module_tmp.mktemp("demo")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench",
            "demo",
            "--quick",
            "--out",
            str(out / "run"),
            "--recordings",
            str(out / "recordings"),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, proc.stdout


def test_results_json_has_every_metric_finite(demo_out):
    out, _ = demo_out
    results = json.loads((out / "run" / "results.json").read_text())
    assert set(results["variants"]) == {"ours", "sfmlearner-pytorch"}
    for name, r in results["variants"].items():
        for k in DEPTH_KEYS:
            assert math.isfinite(r["depth"][k]), (name, k, r["depth"][k])
        assert r["depth"]["n_images"] > 0
        for k in POSE_KEYS:
            assert r["pose"][k] is not None and math.isfinite(r["pose"][k]), (name, k, r["pose"][k])
        assert r["pose"]["n_snippets"] > 0
        assert 0.0 <= r["moving_auc"] <= 1.0, (name, r["moving_auc"])
        assert 0.0 < r["depth"]["a1"] <= r["depth"]["a2"] <= r["depth"]["a3"] <= 1.0
    sfml = results["variants"]["sfmlearner-pytorch"]
    assert 0.0 <= sfml["moving_auc_explainability"] <= 1.0


def test_recordings_read_back(demo_out):
    out, _ = demo_out
    rec_dir = out / "recordings"
    for variant in ("ours", "sfmlearner-pytorch"):
        train = open_recording(rec_dir / f"demo-quick-{variant}-train.rrd")
        assert train.has_blueprint
        steps, loss = train.scalars(paths.LOSS_TOTAL)
        assert len(steps) == 6 and np.all(np.isfinite(loss))
        rgb = train.series(paths.TARGET_RGB)
        assert len(rgb) >= 1 and rgb.values[0].shape == (64, 208, 3)
        ev = open_recording(rec_dir / f"demo-quick-{variant}-eval.rrd")
        assert len(ev.steps(paths.FRAME)) > 0
        depth = ev.series(paths.EVAL_DEPTH, timeline=paths.FRAME)
        assert depth.values[0].shape == (64, 208)


def test_prints_the_commands_to_open_results(demo_out):
    _, stdout = demo_out
    assert "sfmwb view " in stdout and "sfmwb app --data " in stdout
    assert (
        "| abs rel |" in stdout and "| ours |" in stdout and "| sfmlearner-pytorch |" in stdout
    )  # the results table


@pytest.mark.parametrize("spec", ["ours,bogus", "ours,ours", ","])
def test_bad_variants_exit_2_writing_nothing(tmp_path, capsys, spec):
    from workbench.cli import main

    out = tmp_path / "run"
    argv = ["demo", "--quick", "--variants", spec, "--out", str(out), "--recordings", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--variants" in err[0] and "ours-flow" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []
