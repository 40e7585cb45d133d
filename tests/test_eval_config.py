"""The typed eval configs (workbench.evaluation.config): `sfmwb eval depth|pose` build one from
their options and hand it whole to run_depth / run_pose (run_moving with the same config);
`--config FILE` and `--print-config` as for training.

Parity: run_depth(cfg) and run_pose(cfg) of a config file give the report the flag run writes
as JSON, and `sfmwb eval ... --config FILE` writes the same JSON; run_moving(cfg) alone gives
the report's ``moving``. A config file that does not load is refused with exit 2 and one line
naming the file and the field, and no report is written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.checkpoints import random_checkpoint
from support.cli_faults import cli, error_line

from workbench.errors import WorkbenchError
from workbench.evaluation.config import EvalDepthConfig, EvalPoseConfig

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11 (3.10 reads TOML with tomli only)


@pytest.fixture(scope="module")
def world(make_synth, module_tmp) -> Path:
    """2 scenes x 6 frames at 32x96 with movers (motion/), 1 held out (val.txt)."""
    return make_synth(module_tmp.mktemp("eval_config"), frames=6, height=32, width=96, val_scenes=1)


@pytest.fixture(scope="module")
def predictions(world, module_tmp) -> Path:
    """The ground-truth depth of the held-out scene as a predictions array, rows named by
    frames.txt, halved so that the median scaling has work to do."""
    from workbench.data.folders import load_scene

    out = module_tmp.mktemp("eval_config_predictions")
    depths, lines = [], []
    for name in (world / "val.txt").read_text().split():
        scene = load_scene(world / name)
        for i in range(len(scene)):
            g = scene.read_depth(i)
            depths.append(0.5 * np.where(g > 0, g, 80.0))
            lines.append(f"{name} {i:06d}\n")
    np.save(out / "depth.npy", np.stack(depths).astype(np.float32))
    (out / "frames.txt").write_text("".join(lines))
    return out / "depth.npy"


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _printed(capsys, *argv) -> str:
    code, out, err = cli(capsys, "eval", *argv, "--print-config")
    assert code == 0, err
    return out


def _config(*argv):
    from workbench.cli import build_parser
    from workbench.commands.eval import config_from_args

    return config_from_args(build_parser().parse_args(["eval", *argv]))


def _report_json(report: dict) -> dict:
    from workbench.evaluation.report import clean_json

    return json.loads(json.dumps(clean_json(report)))


class TestParity:
    def test_depth_from_a_config_file_equals_the_flag_run(self, capsys, here, world, predictions):
        from workbench.evaluation.run_depth import run_depth
        from workbench.evaluation.run_moving import run_moving

        argv = ["depth", "--data", str(world), "--predictions", str(predictions), "--moving",
                "--max-depth", "80", "30", "--no-progress"]  # fmt: skip
        code, _, err = cli(capsys, "eval", *argv, "--json", "flags.json")
        assert code == 0, err
        by_flags = json.loads((here / "flags.json").read_text())
        assert by_flags["moving"]["depth"]["n_moving"] > 0 and set(by_flags["caps"]) == {"80", "30"}

        (here / "eval.toml").write_text(_printed(capsys, *argv))
        cfg = EvalDepthConfig(**_fields_of(here / "eval.toml", EvalDepthConfig))
        assert cfg == _config(*argv) and cfg.moving and cfg.max_depth == (80.0, 30.0)
        assert _report_json(run_depth(cfg)) == by_flags
        assert _report_json(run_moving(cfg)) == by_flags["moving"]

        code, _, err = cli(capsys, "eval", "depth", "--config", "eval.toml", "--json", "file.json")
        assert code == 0, err
        assert json.loads((here / "file.json").read_text()) == by_flags

    def test_pose_from_a_config_file_equals_the_flag_run(self, capsys, here, world):
        from workbench.evaluation.run_pose import run_pose

        ckpt = random_checkpoint(here / "m.pt", 32, 96)
        argv = ["pose", "--data", str(world), "--split", "all", "--checkpoint", str(ckpt), "--no-progress"]
        code, _, err = cli(capsys, "eval", *argv, "--json", "flags.json")
        assert code == 0, err
        by_flags = json.loads((here / "flags.json").read_text())
        assert by_flags["n_snippets"] > 0

        (here / "eval.toml").write_text(_printed(capsys, *argv))
        cfg = EvalPoseConfig(**_fields_of(here / "eval.toml", EvalPoseConfig))
        assert cfg == _config(*argv)
        assert _report_json(run_pose(cfg)) == by_flags
        code, _, err = cli(capsys, "eval", "pose", "--config", "eval.toml", "--json", "file.json")
        assert code == 0, err
        assert json.loads((here / "file.json").read_text()) == by_flags


def _fields_of(path: Path, cls) -> dict:
    """A config file's fields as the config takes them (the lists of TOML as tuples)."""
    from workbench.config_files import check_fields, read_config_file

    return check_fields(cls, read_config_file(path), path)


class TestRoundTripAndPrecedence:
    @pytest.mark.parametrize(
        "argv",
        [
            ["depth", "--data", "{data}", "--predictions", "{pred}"],
            [
                "depth",
                "--data",
                "{data}",
                "--predictions",
                "{pred}",
                "--no-median-scaling",
                "--crop",
                "eigen",
                "--max-depth",
                "50",
                "--limit",
                "3",
                "--pointclouds",
                "--split",
                "val",
                "--json",
                "r.json",
            ],
            [
                "depth",
                "--kitti-raw",
                "{data}",
                "--checkpoint",
                "{ckpt}",
                "--gt-pixel-offset",
                "0",
                "--gt-depth",
                "camera-z",
                "--device",
                "cpu",
                "--record",
                "r.rrd",
                "--ply",
                "clouds",
            ],
            ["pose", "--data", "{data}", "--five-point", "--stride", "2", "--length", "5"],
            [
                "pose",
                "--kitti-odometry",
                "{data}",
                "--sequence",
                "09",
                "--cam",
                "0",
                "--frames",
                "1-4",
                "--predictions",
                "{data}",
                "--no-progress",
            ],
        ],  # fmt: skip
        ids=["depth", "depth-options", "depth-kitti", "pose", "pose-odometry"],
    )
    def test_print_config_read_back_is_the_same_config(self, capsys, here, world, predictions, argv):
        ckpt = here / "m.pt"
        ckpt.write_bytes(b"not read when printing")
        argv = [a.format(data=world, pred=predictions, ckpt=ckpt) for a in argv]
        first = _printed(capsys, *argv)
        (here / "eval.toml").write_text(first)
        assert _printed(capsys, argv[0], "--config", "eval.toml") == first
        assert _config(argv[0], "--config", "eval.toml") == _config(*argv)
        assert _tree(here) == ["eval.toml", "m.pt"]  # nothing evaluated, nothing written

    def test_the_options_typed_replace_the_files_values(self, here, world, predictions):
        (here / "m.pt").write_bytes(b"x")
        (here / "eval.toml").write_text(
            f'data = "{world}"\ncheckpoint = "m.pt"\nmax_depth = [50.0]\nmedian_scaling = false\n'
            'progress = true\nsplit = "val"\n'
        )
        cfg = _config("depth", "--config", "eval.toml")
        assert (cfg.checkpoint, cfg.max_depth, cfg.median_scaling, cfg.progress) == (
            "m.pt",
            (50.0,),
            False,
            True,
        )
        typed = ["--predictions", str(predictions), "--max-depth", "80", "--no-progress"]
        cfg = _config("depth", "--config", "eval.toml", *typed)
        assert cfg.predictions == str(predictions) and cfg.checkpoint is None  # one of the two: the typed one
        assert (cfg.max_depth, cfg.progress, cfg.median_scaling, cfg.split) == ((80.0,), False, False, "val")
        cfg = _config("depth", "--config", "eval.toml", "--kitti-raw", str(world))
        assert cfg.kitti_raw == str(world) and cfg.data is None

    def test_a_config_without_a_source_is_refused(self, capsys, here, predictions):
        code, _, err = cli(capsys, "eval", "depth", "--predictions", predictions, "--json", "r.json")
        assert code == 2
        assert error_line(err) == "error: eval depth: give exactly one of --kitti-raw and --data"
        assert not (here / "r.json").exists()
        with pytest.raises(WorkbenchError, match="give --checkpoint or --predictions, not both"):
            EvalPoseConfig(data="d", checkpoint="c", predictions="p")
        with pytest.raises(WorkbenchError, match="--moving: needs --data"):
            EvalDepthConfig(kitti_raw="r", predictions="p", moving=True)


REFUSED = [
    (
        "eval.toml",
        "crop_mode = 'eigen'\n",
        "crop_mode",
        "not a field of EvalDepthConfig (did you mean crop?)",
    ),
    ("eval.toml", "max_depth = '80'\n", "max_depth", "must be a list, got '80'"),
    ("eval.toml", "max_depth = [80.0, 0.0]\n", "max_depth", "each item must be a finite number > 0, got 0.0"),
    ("eval.toml", "max_depth = []\n", "max_depth", "must not be empty"),
    ("eval.toml", "limit = 0\n", "limit", "must be an integer >= 1, got 0"),
    ("eval.toml", "crop = 'square'\n", "crop", "must be one of 'eigen', 'none', 'auto', got 'square'"),
    ("eval.toml", "gt_pixel_offset = 2\n", "gt_pixel_offset", "must be an integer in 0..1, got 2"),
    ("eval.toml", "checkpoint = 'missing.pt'\n", "checkpoint", "no such file: 'missing.pt'"),
    ("eval.toml", "moving = 'yes'\n", "moving", "must be true or false, got 'yes'"),
    ("eval.toml", "no_progress = true\n", "no_progress", "not a field of EvalDepthConfig"),
    ("eval.toml", "limit = \n", None, "not valid TOML"),
    ("eval.json", '{"limit": 2.5}', "limit", "must be an integer, got 2.5"),
]


@pytest.mark.parametrize(
    "name, content, field, needle", REFUSED, ids=[f"{r[0]}:{r[3][:30]}" for r in REFUSED]
)
def test_an_eval_config_file_that_does_not_load_is_refused(capsys, here, world, predictions, name, content,
                                                           field, needle):  # fmt: skip
    (here / name).write_text(content)
    before = _tree(here)
    for extra in ([], ["--print-config"]):
        argv = ["eval", "depth", "--data", world, "--predictions", predictions, "--config", name]
        code, out, err = cli(capsys, *argv, "--json", "r.json", *extra)
        assert code == 2, (code, out, err)
        line = error_line(err)
        where = f"error: {name}: field {field}: " if field else f"error: {name}: "
        assert line.startswith(where) and needle in line, line
        assert _tree(here) == before  # no report, nothing else
