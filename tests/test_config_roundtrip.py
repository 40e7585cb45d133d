"""TrainConfig as a typed tree: presets are whole configs, overrides are typed once where they
enter (the CLI included), config.json is a plain dump that loads back equal, and the dumps of
older versions (checkpoints of users' runs) still load."""

from __future__ import annotations

import dataclasses
import json

import pytest

from losses.config import ObjectiveConfig
from losses.variants import OBJECTIVE_PRESETS
from workbench.errors import WorkbenchError
from workbench.training.config import PRESETS, VARIANT_NAMES, TrainConfig


def _through_json(cfg: TrainConfig) -> TrainConfig:
    return TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))


@pytest.fixture(autouse=True)
def _in_a_folder_with_data(tmp_path, monkeypatch):
    """`sfmwb train DATA` checks at parse time that DATA is a folder: one here, named DATA."""
    (tmp_path / "DATA").mkdir()
    monkeypatch.chdir(tmp_path)


def _cli_config(*argv: str) -> TrainConfig:
    from workbench.cli import build_parser
    from workbench.commands.train import config_from_args

    return config_from_args(build_parser().parse_args(["train", "DATA", "--out", "RUN", *argv]))


OVERRIDES = (
    {},
    {"residual": "sampson_px", "weight_norm": "mean"},
    {"smooth_weight": 0.05, "smooth_decay": 2.3, "num_scales": 3, "normalize_disp": False},
    {"weighting": "explainability", "moving_evidence": "flow", "flow_tau_px": 0.5},
)


class TestPresets:
    def test_every_variant_is_a_whole_typed_config(self):
        assert tuple(PRESETS) == VARIANT_NAMES
        for name, preset in PRESETS.items():
            assert isinstance(preset, TrainConfig) and preset.variant == name
            assert isinstance(preset.objective_config, ObjectiveConfig)
            assert preset.objective_config == OBJECTIVE_PRESETS[name]
            assert TrainConfig(variant=name).objective_config == OBJECTIVE_PRESETS[name]

    def test_ours_paper_differs_from_ours_in_its_preset_only_by_batch_norm(self):
        ours, paper = PRESETS["ours"], PRESETS["ours-paper"]
        differ = {
            f.name for f in dataclasses.fields(TrainConfig) if getattr(ours, f.name) != getattr(paper, f.name)
        }
        assert differ == {"variant", "batch_norm"} and paper.batch_norm == "on"
        assert ours.objective_config == paper.objective_config
        assert {n for n, p in PRESETS.items() if p.batch_norm == "on"} == {"ours-paper"}
        # --batch-norm auto (the default) takes the preset's choice; on / off are the user's
        assert (
            TrainConfig(variant="ours-paper").use_batch_norm
            and not TrainConfig(variant="ours").use_batch_norm
        )
        assert not TrainConfig(variant="ours-paper", batch_norm="off").use_batch_norm
        assert _cli_config("--variant", "ours-paper").arch().depth_batch_norm is True

    def test_a_preset_with_changes(self):
        cfg = TrainConfig.preset("sfmlearner-pytorch", steps=7, objective={"weighting": "epipolar"})
        assert cfg.steps == 7 and cfg.variant == "sfmlearner-pytorch"
        assert cfg.objective_config == dataclasses.replace(
            OBJECTIVE_PRESETS["sfmlearner-pytorch"], weighting="epipolar"
        )
        assert cfg.variant_spec.needs_essential and not cfg.variant_spec.explainability
        with pytest.raises(WorkbenchError, match="unknown variant 'nope'"):
            TrainConfig.preset("nope")
        with pytest.raises(WorkbenchError, match="unknown variant 'nope'"):
            TrainConfig(variant="nope")


class TestRoundTrip:
    @pytest.mark.parametrize("variant", VARIANT_NAMES)
    @pytest.mark.parametrize("overrides", OVERRIDES, ids=["preset", "residual", "numbers", "evidence"])
    def test_to_dict_from_dict_is_the_same_config(self, variant, overrides):
        cfg = TrainConfig.preset(variant, data="/d", out="/o", objective=overrides)
        back = _through_json(cfg)
        assert back == cfg and back.objective_config == cfg.objective_config
        assert back.arch() == cfg.arch() and back.use_batch_norm == cfg.use_batch_norm
        assert json.loads(json.dumps(back.to_dict())) == json.loads(json.dumps(cfg.to_dict()))
        plain = TrainConfig(variant=variant, data="/d", out="/o", objective=overrides)
        assert _through_json(plain) == plain

    def test_every_field_changed_round_trips(self):
        cfg = TrainConfig(
            data="/d",
            out="/o",
            variant="sfmlearner",
            objective={"exp_weight": 0.1},
            steps=5,
            batch_size=3,
            lr=1e-3,
            beta1=0.5,
            beta2=0.9,
            height=64,
            width=96,
            length=5,
            stride=2,
            augment=False,
            scale_max=1.3,
            scale_per_axis=True,
            flip=False,
            batch_norm="on",
            checkpoint_every=2,
            val_every=3,
            val_batches=0,
            val_depth_frames=0,
            seed=4,
            precision="bf16",
            channels_last=True,
            max_nonfinite=2,
            workers=0,
            device="cpu",
            init="/ckpt/last.pt",
            record="/r.rrd",
            log_images_every=7,
            progress=False,
        )
        defaults = TrainConfig(variant="sfmlearner")
        same = [
            f.name
            for f in dataclasses.fields(TrainConfig)
            if getattr(cfg, f.name) == getattr(defaults, f.name)
        ]
        assert same == ["variant"]  # the test changes everything else
        assert _through_json(cfg) == cfg

    @pytest.mark.parametrize(
        "argv",
        [
            [],
            ["--variant", "ours-paper"],
            [
                "--variant",
                "sfmlearner-pytorch",
                "--objective",
                "smooth_weight=0.3",
                "--residual",
                "sampson_px",
            ],
            [
                "--objective",
                "smooth_decay=2",
                "--no-normalize-disp",
                "--max-residual",
                "3",
                "--num-scales",
                "4",
            ],
            ["--variant", "ours-flow", "--flow-tau-px", "0.5", "--channels-last", "--batch-norm", "on"],
        ],
    )
    def test_the_cli_config_round_trips(self, argv):
        cfg = _cli_config(*argv)
        assert _through_json(cfg) == cfg

    def test_cli_overrides_are_typed_once_and_named_options_win(self):
        argv = "--variant sfmlearner-pytorch --objective smooth_decay=2 --objective residual=sampson"
        cfg = _cli_config(
            *argv.split(), "--residual", "sampson_px", "--no-normalize-disp", "--max-residual", "3"
        )
        o = cfg.objective_config
        assert (o.smooth_decay, o.residual, o.normalize_disp, o.max_residual) == (
            2.0,
            "sampson_px",
            False,
            3.0,
        )
        assert isinstance(o.smooth_decay, float) and isinstance(o.max_residual, float)
        assert o.smoothness == "second_order" and o.smooth_weight == 0.1  # the rest is the preset's
        plain = _cli_config("--variant", "sfmlearner-pytorch")
        assert plain.objective_config == OBJECTIVE_PRESETS["sfmlearner-pytorch"]
        assert plain == TrainConfig.preset("sfmlearner-pytorch", data="DATA", out="RUN")  # the API's


# What the version before this typed tree wrote (config.json and a checkpoint's config): the
# overrides as KEY=VALUE items (values guessed: smooth_decay 2 an int) beside the resolved objective.
def _previous_format(variant: str, items: list[str], resolved: dict, **fields) -> dict:
    d = TrainConfig(variant=variant, **fields).to_dict()
    d["objective"] = list(items)
    d["objective_config"] = {**d["objective_config"], **resolved}
    return d


class TestStoredByOlderVersions:
    def test_the_previous_dump_loads_to_its_objective(self):
        d = _previous_format(
            "sfmlearner-pytorch",
            ["smooth_weight=0.3", "smooth_decay=2", "normalize_disp=false", "residual=sampson_px"],
            {"smooth_weight": 0.3, "smooth_decay": 2, "normalize_disp": False, "residual": "sampson_px"},
            data="/d",
            out="/o",
        )
        cfg = TrainConfig.from_dict(d)
        want = TrainConfig.preset(
            "sfmlearner-pytorch",
            data="/d",
            out="/o",
            batch_norm="auto",
            objective={
                "smooth_weight": 0.3,
                "smooth_decay": 2.0,
                "normalize_disp": False,
                "residual": "sampson_px",
            },
        )
        assert cfg == want
        assert _through_json(cfg) == cfg and "objective" not in cfg.to_dict()

    def test_older_dumps_without_the_resolved_objective(self):
        items = {"objective": ["residual=sampson", "max_residual=3"], "variant": "ours"}
        as_dict = {"objective": {"residual": "sampson", "max_residual": 3.0}, "variant": "ours"}
        as_tuple = {
            "objective": ("residual=sampson", "max_residual=3"),
            "variant": "ours",
        }  # torch.save keeps it
        for d in (items, as_dict, as_tuple):
            o = TrainConfig.from_dict(d).objective_config
            assert (o.residual, o.max_residual, o.weighting) == ("sampson", 3.0, "epipolar")
        assert (
            TrainConfig.from_dict({"variant": "sfmlearner"}).objective_config
            == OBJECTIVE_PRESETS["sfmlearner"]
        )
        assert TrainConfig.from_dict({}).objective_config == OBJECTIVE_PRESETS["ours"]

    def test_an_option_a_dump_predates_reads_as_the_code_then_ran(self):
        d = TrainConfig(variant="norm-only").to_dict()
        del d["flip"]  # written before --flip existed: no flips
        assert TrainConfig.from_dict(d).flip is False
        del d["val_depth_frames"]  # any other missing option: the preset's (the default here)
        assert TrainConfig.from_dict(d).val_depth_frames == 200
        d["a_key_of_another_version"] = 1
        assert TrainConfig.from_dict(d).variant == "norm-only"

    def test_what_does_not_fit_is_named(self):
        with pytest.raises(WorkbenchError, match="unknown variant 'gone'"):
            TrainConfig.from_dict({"variant": "gone"})
        d = TrainConfig().to_dict()
        d["objective_config"]["a_field_of_another_version"] = 1
        with pytest.raises(WorkbenchError, match="unknown objective option.*a_field_of_another_version"):
            TrainConfig.from_dict(d)
        with pytest.raises(WorkbenchError, match="residual"):
            TrainConfig.from_dict({"objective": ["residual=geometric"]})
        with pytest.raises(WorkbenchError, match="a stored training config is a dict"):
            TrainConfig.from_dict(["ours"])
