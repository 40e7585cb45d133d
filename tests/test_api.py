"""workbench.api: each call gives what its `sfmwb` command gives for the same typed config.

train writes the run folder `sfmwb train` writes (same files, same checkpoint keys, the same
weights for the same seed, loadable with weights_only=True); evaluate_depth returns the dict
`sfmwb eval depth --json` writes (the command run in a subprocess); a config file loads into
the config `--config ... --print-config` resolves; a bad file is a WorkbenchError naming it,
and nothing is written. The kitchen example runs end to end on the shared 7-Scenes sample.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from support.cli_faults import cli

from workbench import api
from workbench.cli import main
from workbench.errors import WorkbenchError

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11 (3.10 reads TOML with tomli only)

ROOT = Path(__file__).resolve().parents[1]
SIZE = dict(height=32, width=96, batch_size=2, workers=0, progress=False, channels_last=False)
SCHEDULE = dict(steps=2, val_every=2, checkpoint_every=2, val_batches=1)
"""A toy run; the layout fixed, as a measured one may differ between the two runs compared."""
TINY_ARGV = (
    "--variant norm-only --height 32 --width 96 --batch-size 2 --workers 0 --no-progress --no-channels-last "
    "--steps 2 --val-every 2 --checkpoint-every 2 --val-batches 1"
).split()


def _env() -> dict[str, str]:
    """A subprocess's environment: this process's torch threads, so its floats are these to the bit."""
    return {**os.environ, "OMP_NUM_THREADS": str(torch.get_num_threads())}


@pytest.fixture(scope="module")
def data(make_synth, module_tmp):
    return make_synth(module_tmp.mktemp("api_data"), scenes=3, frames=7, height=32, width=96, val_scenes=1)


@pytest.fixture(scope="module")
def api_run(data, module_tmp):
    """(config, TrainResult) of a 2-step run through the API."""
    out = module_tmp.mktemp("api") / "run"
    cfg = api.TrainConfig.preset("norm-only", data=str(data), out=str(out), **SIZE, **SCHEDULE)
    return cfg, api.train(cfg)


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


class TestTrain:
    def test_the_run_folder_is_sfmwb_trains(self, api_run, data, tmp_path):
        cfg, result = api_run
        out = Path(cfg.out)
        assert (result.step, result.out) == (2, out)
        assert np.isfinite(result.last_loss) and result.best_val_loss is not None
        assert main(["train", str(data), "--out", str(tmp_path / "cli"), *TINY_ARGV]) == 0
        assert {"config.json", "last.pt", "best.pt", "metrics.jsonl"} <= set(_tree(out))
        assert _tree(out) == _tree(tmp_path / "cli")

        ours = torch.load(out / "last.pt", weights_only=True)
        theirs = torch.load(tmp_path / "cli" / "last.pt", weights_only=True)
        assert set(ours) == set(theirs) and (ours["step"], ours["variant"]) == (2, "norm-only")
        for name in ("depth_net", "pose_net"):
            for key, value in ours[name].items():
                assert torch.equal(value, theirs[name][key]), (name, key)
        assert ours["arch"] == theirs["arch"]
        differ = {k for k in ours["config"] if ours["config"][k] != theirs["config"][k]}
        # the command stores --batch-norm's default, "auto" (the preset's choice); the preset its value
        assert differ <= {"out", "batch_norm"} and ours["config"]["batch_norm"] == "off"

        stored = json.loads((out / "config.json").read_text())
        absolute = cfg.replace(data=str(Path(cfg.data).resolve()))  # as the trainer stores it
        assert api.TrainConfig.from_stored(stored, out / "config.json") == absolute

    def test_an_output_among_the_inputs_is_refused_before_anything_is_written(self, data):
        before = _tree(data)
        out = data / "synth_000"  # a scene folder of the dataset
        cfg = api.TrainConfig.preset("norm-only", data=str(data), out=str(out), **SIZE, **SCHEDULE)
        with pytest.raises(WorkbenchError, match=r"TrainConfig\.out .*synth_000.* TrainConfig\.data"):
            api.train(cfg)
        assert _tree(data) == before


class TestEvaluateDepth:
    def test_the_report_is_sfmwb_eval_depths_json(self, api_run, data, tmp_path):
        ckpt = str(Path(api_run[0].out) / "last.pt")
        cfg = api.EvalDepthConfig(
            data=str(data),
            split="val",
            checkpoint=ckpt,
            json=str(tmp_path / "api.json"),
            device="cpu",
            progress=False,
            moving=True,
        )
        report = api.evaluate_depth(cfg)
        argv = ["eval", "depth", "--data", str(data), "--split", "val", "--checkpoint", ckpt]
        argv += ["--json", str(tmp_path / "cli.json"), "--device", "cpu", "--no-progress", "--moving"]
        proc = subprocess.run(
            [sys.executable, "-m", "workbench", *argv], cwd=ROOT, env=_env(), capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        assert json.loads((tmp_path / "cli.json").read_text()) == report
        assert json.loads((tmp_path / "api.json").read_text()) == report
        assert json.loads(json.dumps(report, allow_nan=False)) == report  # plain, strict JSON values
        assert report["n_images"] > 0 and 0 < report["abs_rel"] < 10 and "epipolar_weight" in report["moving"]

    def test_a_json_report_onto_an_input_is_refused(self, api_run, data):
        ckpt = Path(api_run[0].out) / "last.pt"
        size = ckpt.stat().st_size
        cfg = api.EvalDepthConfig(data=str(data), checkpoint=str(ckpt), json=str(ckpt), progress=False)
        refusal = r"EvalDepthConfig\.json .*last\.pt: is the same file as EvalDepthConfig\.checkpoint"
        with pytest.raises(WorkbenchError, match=refusal):
            api.evaluate_depth(cfg)
        assert ckpt.stat().st_size == size


class TestDiagnose:
    def test_paths_give_the_evidence_of_the_loaded_model(self, api_run, data):
        ckpt = Path(api_run[0].out) / "last.pt"
        ev = api.diagnose_scene_snippet(data / "synth_000", 3, model=ckpt, device="cpu")
        assert (ev.target, ev.sources) == (3, (2, 4))
        assert ev.diagnostics is not None and ev.motion is not None
        assert {"epipolar_weight", "flow_residual"} <= set(ev.evidence())
        from workbench.diagnostics import diagnose_scene_snippet

        model = api.load_model(ckpt, "cpu")
        same = diagnose_scene_snippet(api.load_scene(data / "synth_000"), 3, [-1, 1], model=model)
        np.testing.assert_array_equal(ev.E, same.E)
        for name, (score, ok) in same.evidence().items():
            np.testing.assert_array_equal(ev.evidence()[name][1], ok)
            np.testing.assert_allclose(ev.evidence()[name][0], score, equal_nan=True)

    def test_a_frame_without_a_full_snippet_names_the_scene(self, data):
        with pytest.raises(WorkbenchError, match=r"synth_000: frame 0 has no full snippet"):
            api.diagnose_scene_snippet(data / "synth_000", 0)


TRAIN_FILE = (
    'variant = "sfmlearner"\nsteps = 5\nbatch_size = 2\nlr = 0.001\ninit = "init.pt"\n'
    "[objective_config]\nsmooth_weight = 0.3\n"
)


class TestConfigFiles:
    @pytest.fixture
    def here(self, tmp_path, monkeypatch):
        (tmp_path / "DATA").mkdir()
        (tmp_path / "init.pt").write_bytes(b"not read when loading a config")
        monkeypatch.chdir(tmp_path)
        return tmp_path

    @pytest.mark.parametrize("name", ["run.toml", "run.json"])
    def test_a_train_file_loads_as_sfmwb_train_resolves_it(self, capsys, here, name):
        table = tomllib.loads(TRAIN_FILE)
        (here / name).write_text(TRAIN_FILE if name.endswith(".toml") else json.dumps(table))
        code, printed, err = cli(capsys, "train", "DATA", "--out", "RUN", "--config", name, "--print-config")
        assert code == 0, err
        (here / "printed.toml").write_text(printed)
        cfg = api.load_train_config(name, data="DATA", out="RUN")
        assert cfg == api.TrainConfig.from_file(here / "printed.toml")
        assert (cfg.variant, cfg.steps, cfg.lr) == ("sfmlearner", 5, 1e-3)
        assert cfg.objective_config.smooth_weight == 0.3
        assert cfg.init == str((here / "init.pt").resolve())
        assert not (here / "RUN").exists()

    def test_an_eval_file_loads_as_sfmwb_eval_resolves_it(self, capsys, here):
        text = 'data = "DATA"\ncheckpoint = "init.pt"\nsplit = "val"\nmax_depth = [10]\n'
        (here / "eval.toml").write_text(text)
        code, printed, err = cli(capsys, "eval", "depth", "--config", "eval.toml", "--print-config")
        assert code == 0, err
        cfg = api.load_eval_config("eval.toml", "depth")
        plain = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(cfg).items()}
        assert tomllib.loads(printed) == {k: v for k, v in plain.items() if v is not None}
        assert (cfg.data, cfg.max_depth, cfg.median_scaling) == ("DATA", (10.0,), True)

    @pytest.mark.parametrize(
        "name, text, needle",
        [
            ("bad.toml", "stepz = 3\n", "field stepz: not a field of TrainConfig (did you mean steps?)"),
            ("bad.toml", 'steps = "many"\n', "field steps: must be an integer"),
            ("bad.toml", "steps = = 3\n", "not valid TOML"),
            ("bad.json", '{"height": 30}', "field height: "),
            ("bad.yaml", "steps: 3\n", "a config file is TOML (.toml) or JSON (.json)"),
            ("bad.toml", "[objective_config]\nresidual = 3\n", "field objective_config.residual: "),
        ],
    )
    def test_a_bad_train_file_names_itself(self, here, name, text, needle):
        (here / name).write_text(text)
        before = _tree(here)
        with pytest.raises(WorkbenchError) as e:
            api.load_train_config(here / name, data="DATA", out="RUN")
        line = str(e.value)
        assert line.startswith(f"{here / name}: ") and needle in line and "\n" not in line
        assert _tree(here) == before

    def test_a_bad_eval_file_names_itself(self, here):
        (here / "eval.toml").write_text('split = "val"\n')  # no data: the fields make no run
        with pytest.raises(WorkbenchError, match=r"eval\.toml: eval depth: give exactly one of"):
            api.load_eval_config(here / "eval.toml")
        with pytest.raises(WorkbenchError, match=r"eval\.toml: an evaluation is one of depth, pose"):
            api.load_eval_config(here / "eval.toml", "poses")


def test_the_kitchen_example_runs_on_the_shared_sample(shared_data, tmp_path):
    """docs/examples/kitchen_api.py at a toy size: prepare, train (ours: the five-point cache
    too), evaluate depth, diagnose a snippet; the printed numbers are the report's."""
    shared = shared_data.parent
    if not (shared_data / "sevenscenes_kitchen" / "seq-01").is_dir():
        pytest.skip(f"the 7-Scenes kitchen sample is not present under {shared_data}")
    argv = [str(shared), str(tmp_path / "work"), "--steps", "2", "--batch-size", "2", "--height", "48"]
    argv += ["--width", "64", "--train", "0-44", "--heldout", "600-629", "--no-phases", "--device", "cpu"]
    proc = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "examples" / "kitchen_api.py"), *argv],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    work = tmp_path / "work"
    report = json.loads((work / "depth.json").read_text())
    assert "trained to step 2:" in proc.stdout
    numbers = f"held-out depth ({report['n_images']} images, median-scaled): abs_rel {report['abs_rel']:.4f}"
    assert numbers in proc.stdout
    assert "snippet heldout frame " in proc.stdout and "E from five-point cache" in proc.stdout
    assert torch.load(work / "run" / "last.pt", weights_only=True)["step"] == 2
    assert (work / "kitchen" / "val.txt").read_text() == "heldout\n"
    assert (work / "kitchen" / "train.txt").read_text() == "train\n"
