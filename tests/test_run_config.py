"""A training run from a typed config file: `sfmwb train --config RUN.toml|RUN.json` and
`--print-config` (workbench.config_files, TrainConfig.config_file_values / from_file / to_toml),
and the typed config observers get (RunInfo.config, objective_for of a stored config).

The round trip: --print-config's TOML, given back to --config, is the same resolved config, for
every variant and with overrides. The precedence: the options typed on the command line, then
the file, then the defaults (the objective: the variant's preset, then the file's
[objective_config], then --objective KEY=VALUE, then the named options). A file that does not
load is refused with exit 2 and one line naming the file and the field, before anything is
written.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.cli_faults import cli, error_line

from losses.variants import OBJECTIVE_PRESETS
from workbench.errors import WorkbenchError
from workbench.training.config import PRESETS, VARIANT_NAMES, TrainConfig

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11 (3.10 reads TOML with tomli only)


@pytest.fixture
def here(tmp_path, monkeypatch):
    """A folder holding DATA (`sfmwb train DATA` checks it is a folder as it parses)."""
    (tmp_path / "DATA").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _printed(capsys, *argv) -> str:
    code, out, err = cli(capsys, "train", "DATA", "--out", "RUN", *argv, "--print-config")
    assert code == 0, err
    return out


def _resolved(*argv) -> TrainConfig:
    from workbench.cli import build_parser
    from workbench.commands.train import config_from_args

    return config_from_args(build_parser().parse_args(["train", "DATA", "--out", "RUN", *argv]))


VARIANTS_AND_OVERRIDES = [
    *[(v, []) for v in VARIANT_NAMES],
    ("ours", ["--objective", "residual=sampson_px", "--objective", "max_residual=3", "--steps", "7"]),
    ("sfmlearner", ["--smooth-weight", "0.05", "--no-augment", "--batch-norm", "on", "--lr", "1e-5"]),
    ("ours-flow", ["--objective", "flow_tau_px=0.5", "--channels-last", "--record", "rec.rrd"]),
    ("epi-only", ["--no-normalize-disp", "--precision", "auto", "--seed", "3", "--no-channels-last"]),
]


class TestRoundTrip:
    @pytest.mark.parametrize("variant, argv", VARIANTS_AND_OVERRIDES)
    def test_print_config_read_back_is_the_same_config(self, capsys, here, variant, argv):
        first = _printed(capsys, "--variant", variant, *argv)
        (here / "run.toml").write_text(first)
        assert _printed(capsys, "--config", "run.toml") == first
        cfg = _resolved("--variant", variant, *argv)
        assert _resolved("--config", "run.toml") == cfg
        assert TrainConfig.from_file(here / "run.toml") == cfg  # the file alone: the same config
        assert tomllib.loads(first)["objective_config"] == cfg.objective_config.as_dict()
        assert not (here / "RUN").exists()  # --print-config trains nothing, writes nothing

    @pytest.mark.parametrize("variant", VARIANT_NAMES)
    def test_the_cli_and_the_api_give_the_preset_the_same_way(self, here, variant):
        """An option left at its default leaves the preset's value (batch_norm was "auto" from the
        CLI and the preset's "on"/"off" from the API); a typed one wins."""
        assert _resolved("--variant", variant) == TrainConfig.preset(variant, data="DATA", out="RUN")
        assert _resolved("--variant", variant, "--batch-norm", "auto").batch_norm == "auto"

    def test_an_init_checkpoint_is_stored_absolute_and_round_trips(self, capsys, here):
        (here / "init.pt").write_bytes(b"not read when printing")
        first = _printed(capsys, "--init", "init.pt")
        assert tomllib.loads(first)["init"] == str((here / "init.pt").resolve())
        (here / "run.toml").write_text(first)
        assert _printed(capsys, "--config", "run.toml") == first

    def test_a_runs_config_json_is_a_config_file(self, capsys, here):
        cfg = _resolved("--variant", "sfmlearner-pytorch", "--objective", "smooth_decay=2.5", "--steps", "9")
        (here / "config.json").write_text(json.dumps(cfg.to_dict()))  # what a run folder holds
        assert _resolved("--config", "config.json") == cfg
        (here / "run.toml").write_text(_printed(capsys, "--config", "config.json"))
        assert TrainConfig.from_file(here / "run.toml") == cfg

    def test_strings_that_need_escapes_survive_toml(self):
        from workbench.config_files import to_toml

        odd = 'a "quoted" \\ back\tslash\nline \x7f é 🙂'
        text = to_toml({"data": odd, "n": 3, "x": 1e-05, "on": False, "t": {"k": [1.5, 2.0]}, "none": None})
        assert tomllib.loads(text) == {"data": odd, "n": 3, "x": 1e-05, "on": False, "t": {"k": [1.5, 2.0]}}


class TestPrecedence:
    FILE = (
        'variant = "sfmlearner"\nsteps = 5\nbatch_size = 2\naugment = true\nlr = 0.001\n'
        '[objective_config]\nresidual = "sampson"\nsmooth_weight = 0.3\n'
    )

    @pytest.fixture
    def run_toml(self, here):
        (here / "run.toml").write_text(self.FILE)
        return "run.toml"

    def test_the_file_over_the_defaults(self, run_toml):
        cfg = _resolved("--config", run_toml)
        assert (cfg.variant, cfg.steps, cfg.batch_size, cfg.augment, cfg.lr) == (
            "sfmlearner",
            5,
            2,
            True,
            1e-3,
        )
        # not in the file: the preset's (the same for the file alone)
        assert cfg.width == TrainConfig.width and cfg.batch_norm == PRESETS["sfmlearner"].batch_norm == "off"
        assert TrainConfig.from_file(run_toml).replace(data="DATA", out="RUN") == cfg
        expected = {**OBJECTIVE_PRESETS["sfmlearner"].as_dict(), "residual": "sampson", "smooth_weight": 0.3}
        assert cfg.objective_config.as_dict() == expected
        assert (cfg.data, cfg.out) == ("DATA", "RUN")

    def test_a_typed_option_over_the_file_even_at_its_default_value(self, run_toml):
        cfg = _resolved("--config", run_toml, "--steps", str(TrainConfig.steps), "--no-augment")
        assert cfg.steps == TrainConfig.steps and cfg.augment is False  # typed: the default's value wins
        assert cfg.batch_size == 2  # not typed: the file's

    def test_objective_precedence(self, run_toml):
        cfg = _resolved("--config", run_toml, "--objective", "residual=sampson_px")
        assert cfg.objective_config.residual == "sampson_px" and cfg.objective_config.smooth_weight == 0.3
        cfg = _resolved("--config", run_toml, "--objective", "residual=sampson_px", "--residual", "algebraic")
        assert cfg.objective_config.residual == "algebraic"  # the named option over --objective

    def test_another_variant_on_the_command_line_takes_its_preset_and_the_files_fields(self, run_toml):
        cfg = _resolved("--config", run_toml, "--variant", "ours")
        expected = {**OBJECTIVE_PRESETS["ours"].as_dict(), "residual": "sampson", "smooth_weight": 0.3}
        assert cfg.variant == "ours" and cfg.objective_config.as_dict() == expected
        assert cfg.steps == 5

    def test_data_and_out_are_the_command_lines(self, here):
        (here / "run.toml").write_text('data = "elsewhere"\nout = "other-run"\n')
        cfg = _resolved("--config", "run.toml")
        assert (cfg.data, cfg.out) == ("DATA", "RUN")


REFUSED = [
    ("run.toml", "steps = \n", None, "not valid TOML"),
    ("run.toml", "stepz = 3\n", "stepz", "not a field of TrainConfig (did you mean steps?)"),
    ("run.toml", 'steps = "many"\n', "steps", "must be an integer, got 'many'"),
    ("run.toml", "steps = 2.5\n", "steps", "must be an integer, got 2.5"),
    ("run.toml", "lr = -1\n", "lr", "must be a finite number > 0, got -1.0"),
    ("run.toml", "height = 100\n", "height", "must be an integer >= 32, a multiple of 8, got 100"),
    ("run.toml", "augment = 1\n", "augment", "must be true or false, got 1"),
    ("run.toml", 'variant = "nope"\n', "variant", "must be one of 'ours'"),
    ("run.toml", 'precision = "fp16"\n', "precision", "must be one of 'auto', 'fp32', 'bf16', got 'fp16'"),
    ("run.toml", 'init = "missing.pt"\n', "init", "no such file: 'missing.pt'"),
    ("run.toml", "objective_config = 3\n", "objective_config", "must be a table of ObjectiveConfig fields"),
    ("run.toml", "[objective_config]\nfoo = 1\n", "objective_config.foo", "not a field of ObjectiveConfig"),
    ("run.toml", '[objective_config]\nresidual = "bogus"\n', "objective_config.residual", "must be one of"),
    ("run.toml", "[objective_config]\nnum_scales = 9\n", "objective_config.num_scales", "1..6, got 9"),
    ("run.json", '{"steps": 3,', None, "not valid JSON"),
    ("run.json", "[1, 2]", None, "a JSON config is an object of fields, got list"),
    ("run.json", '{"channels_last": "yes"}', "channels_last", "must be true or false, got 'yes'"),
    ("run.json", '{"steps": null}', "steps", "must be set (null is not allowed here)"),
    ("run.yaml", "steps: 3\n", None, "a config file is TOML (.toml) or JSON (.json), not .yaml"),
    ("run.toml", b"steps = 3 # \xff\n", None, "not UTF-8 text"),
]


@pytest.mark.parametrize(
    "name, content, field, needle", REFUSED, ids=[f"{r[0]}:{r[3][:30]}" for r in REFUSED]
)
def test_a_config_file_that_does_not_load_is_refused(capsys, here, name, content, field, needle):
    path = here / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    before = _tree(here)
    for extra in ([], ["--print-config"]):
        code, out, err = cli(capsys, "train", "DATA", "--out", "RUN", "--config", name, *extra)
        assert code == 2, (code, out, err)
        line = error_line(err)
        where = f"error: {name}: field {field}: " if field else f"error: {name}: "
        assert line.startswith(where) and needle in line, line
        assert out == "" and _tree(here) == before  # no RUN folder, nothing else written


def test_a_config_file_that_cannot_be_read_is_refused(capsys, here):
    path = here / "run.toml"
    path.write_text("steps = 3\n")
    path.chmod(0o000)
    try:
        if path.open("rb"):  # root reads any file: nothing to test here
            pytest.skip("this user reads files without read permission")
    except PermissionError:
        pass
    try:
        code, _, err = cli(capsys, "train", "DATA", "--out", "RUN", "--config", "run.toml")
    finally:
        path.chmod(0o644)
    assert code == 2 and error_line(err).startswith("error: run.toml: cannot be read")
    assert not (here / "RUN").exists()


def test_the_options_typed_are_told_from_the_defaults(here):
    from workbench.cli import build_parser
    from workbench.config_files import given_options

    parser = build_parser()
    args = parser.parse_args(
        ["train", "DATA", "--out", "RUN", "--steps", str(TrainConfig.steps), "--no-flip"]
    )
    assert {"steps", "flip"} <= given_options(args) and "batch_size" not in given_options(args)
    assert given_options(parser.parse_args(["train", "DATA", "--out", "RUN"])) == frozenset()


# --------------------------------------------------------------------------------------------
# what observers get: the typed config; a stored config that does not load is an error
# --------------------------------------------------------------------------------------------


class TestObserversGetTheTypedConfig:
    def test_run_info_types_a_plain_dump_once(self):
        from workbench.training.observers import RunInfo, run_config

        cfg = TrainConfig(variant="ours", steps=3, objective={"weighting": "none"})
        info = RunInfo(config=cfg.to_dict(), out="RUN", start_step=0, total_steps=3, variant="ours")
        assert info.config == cfg and run_config(info) is info.config
        info = RunInfo(config={}, out="RUN", start_step=0, total_steps=1, variant="sfmlearner")
        # no variant in the dump: the run's
        assert info.config.objective_config == OBJECTIVE_PRESETS["sfmlearner"]
        assert (
            run_config({"variant": "sfmlearner-noexp"}).objective_config
            == OBJECTIVE_PRESETS["sfmlearner-noexp"]
        )
        assert run_config(None) is None

    def test_run_info_refuses_a_config_that_does_not_load(self):
        from workbench.training.observers import RunInfo

        with pytest.raises(WorkbenchError, match=r"field objective_config\.residual: must be one of"):
            RunInfo(config={"objective_config": {"residual": "bogus"}}, out="R", start_step=0, total_steps=1,
                    variant="ours")  # fmt: skip

    def test_a_checkpoints_stored_config_is_loaded_or_refused_never_replaced(self, tmp_path):
        from workbench.diagnostics import objective_for

        saved = TrainConfig(variant="ours", objective={"residual": "sampson"}).to_dict()
        assert objective_for("ours", saved, source="run/best.pt").residual == "sampson"
        broken = {**saved, "objective_config": {**saved["objective_config"], "max_residual": "big"}}
        with pytest.raises(WorkbenchError) as e:
            objective_for("ours", broken, source="run/best.pt")
        assert str(e.value) == "run/best.pt: field objective_config.max_residual: must be a number, got 'big'"
        with pytest.raises(WorkbenchError, match=r"^run/best.pt: field lr: must be a finite number > 0"):
            objective_for("ours", {**saved, "lr": 0.0}, source="run/best.pt")
        # keys of other versions are left aside; the legacy KEY=VALUE form still loads
        assert objective_for("ours", {**saved, "retired_option": 1}, source="x").residual == "sampson"
        assert (
            objective_for("ours", {"objective": ["residual=sampson_px"]}, source="x").residual == "sampson_px"
        )
        with pytest.raises(WorkbenchError, match=r"^x: field objective: --objective takes KEY=VALUE"):
            objective_for("ours", {"objective": ["residual"]}, source="x")

    def test_load_model_types_the_stored_config_or_refuses_it(self, tmp_path):
        """The network's input size comes from the stored config: a checkpoint whose config does
        not load is refused naming the file and the field, never run at a default size."""
        import torch
        from support.checkpoints import random_checkpoint

        from workbench.inference import load_model

        path = random_checkpoint(tmp_path / "best.pt", 64, 208, "PoseExpNet", "sfmlearner")
        model = load_model(path, device="cpu")
        assert (model.height, model.width) == (64, 208)
        assert model.config["variant"] == "sfmlearner"  # the checkpoint's variant, not the default's
        assert TrainConfig.from_dict(model.config).objective_config == OBJECTIVE_PRESETS["sfmlearner"]
        ckpt = torch.load(path, weights_only=True)
        for field, value, why in (("height", "big", "must be an integer"), ("width", -8, "must be")):
            bad = tmp_path / f"bad-{field}.pt"
            torch.save({**ckpt, "config": {**ckpt["config"], field: value}}, bad)
            with pytest.raises(WorkbenchError) as e:
                load_model(bad, device="cpu")
            assert str(e.value).startswith(f"{bad}: field {field}: {why}"), str(e.value)

    def test_the_recorder_scores_with_the_runs_own_objective(self, tmp_path):
        pytest.importorskip("rerun")
        from workbench.recording.training import TrainingRecorder
        from workbench.training.observers import RunInfo

        cfg = TrainConfig(variant="ours", objective={"weighting": "none"})
        rec = TrainingRecorder.open(tmp_path / "r.rrd")
        rec.on_start(RunInfo(config=cfg, out=str(tmp_path), start_step=0, total_steps=1, variant="ours"))
        rec.on_end()
        assert rec._weighting == "none"  # the run's override, not the preset's "epipolar"
