"""The committed studies (docs/results/*/study.json) and the scripts beside them.

Every committed study loads and names no placeholder that `sfmwb study run` would not fill (the
--input names a study needs are the ones its description tells the user to give). The ablation
and the objective study are studies too: their run groups are what their docstrings and
docs/results.md say (every preset; one factor at a time, each factor a real change of the
resolved `sfmwb train` config), parsed by `sfmwb train`'s own parser. They run at a toy size in
tests/test_ablation.py and tests/test_objective_study.py (the runner has no schedule override, so
those run a toy copy of the spec). And no script or benchmark edits sys.path or imports another
script: each imports the package (workbench, models, losses), the standard library and
third-party modules only, read from its syntax tree.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import re
from pathlib import Path

import pytest

from workbench.errors import WorkbenchError
from workbench.study.spec import OWN_PLACES, check_placeholders, load_study

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
SPECS = sorted(p.parent for p in RESULTS.glob("*/study.json"))


def test_the_new_studies_are_among_the_committed_ones():
    names = {p.name for p in SPECS}
    assert {"ablation", "objective", "objective_seeds", "objective_world1", "kitchen"} <= names


@pytest.mark.parametrize("folder", SPECS, ids=[p.name for p in SPECS])
def test_a_committed_study_loads_and_every_placeholder_is_known(folder):
    study = load_study(folder)
    assert study.name == folder.name and study.run_names()
    # an --input the study needs is one its description tells the user to give
    inputs = set(re.findall(r"--input ([A-Za-z_][A-Za-z0-9_]*)=", study.description))
    check_placeholders(study, {*OWN_PLACES, *inputs})
    for name in inputs:  # and each is one it uses
        with pytest.raises(WorkbenchError, match=f"placeholder {{{name}}} is not filled"):
            check_placeholders(study, {*OWN_PLACES, *inputs} - {name})


def test_check_placeholders_refuses_a_name_nothing_fills(tmp_path):
    """The check above can fail: a study with a placeholder no --input or folder fills."""
    spec = json.loads((RESULTS / "objective" / "study.json").read_text())
    spec["data"]["stages"][0][1] = "{elsewhere}/data"
    (tmp_path / "study.json").write_text(json.dumps(spec))
    with pytest.raises(WorkbenchError, match=r"study\.json: data\.stages\[0\]: placeholder \{elsewhere\}"):
        check_placeholders(load_study(tmp_path), OWN_PLACES)


# --------------------------------------------------------------------------------------------
# the ablation and the objective study as `sfmwb train` resolves their runs
# --------------------------------------------------------------------------------------------


def _configs(folder: Path, data: Path) -> dict:
    """{run name: (the resolved TrainConfig as a flat dict, objective fields prefixed)} of every
    `sfmwb train` run of the study, each argv as workbench.study.ours builds it, parsed by the
    CLI's own parser."""
    from workbench.cli import build_parser
    from workbench.commands.train import config_from_args
    from workbench.study.ours import train_argv
    from workbench.study.spec import is_reference

    study = load_study(folder)
    parser = build_parser()
    out = {}
    for name in study.run_names():
        if is_reference(name):
            continue
        argv = train_argv(study, name, data, data.parent / "runs" / name, {})
        cfg = config_from_args(parser.parse_args(argv))
        flat = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "objective_config"}
        flat["batch_norm"] = cfg.use_batch_norm  # what --batch-norm auto means for the variant
        flat |= {f"objective.{k}": v for k, v in dataclasses.asdict(cfg.objective_config).items()}
        out[name] = flat
    return out


def _changed(a: dict, b: dict) -> set[str]:
    return {k for k in a if a[k] != b[k]} - {"out", "variant"}


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("data")  # `sfmwb train` parses DATA as an existing folder


def test_the_ablation_is_every_preset_over_two_seeds_on_the_demos_world(data):
    from workbench.demo import SCHEDULES, world_stages
    from workbench.training.config import VARIANT_NAMES

    study = load_study(RESULTS / "ablation")
    assert (
        study.variants == VARIANT_NAMES
        and study.seeds == (0, 1)
        and not study.run_specs.keys() - VARIANT_NAMES
    )
    assert (study.schedule.steps, study.schedule.val_every, study.schedule.precision) == (6000, 200, "fp32")
    # the world `sfmwb demo` makes on its full schedule, with its caches (the flow: ours-flow's)
    full = SCHEDULES["full"]
    demo = [argv for _, _, argv in world_stages(full, Path("{data}"), VARIANT_NAMES)]
    assert [list(st) for st in study.stages] == [[a for a in argv if a != "--overwrite"] for argv in demo]
    assert (study.schedule.height, study.schedule.width, study.schedule.batch_size) == (
        full.height,
        full.width,
        full.batch_size,
    )
    assert "--moving" in study.evaluate["depth"] and "--five-point" in study.evaluate["pose"]
    configs = _configs(RESULTS / "ablation", data)
    for name, cfg in configs.items():  # the presets as they are: nothing but the seed set
        assert cfg["flip"] and cfg["augment"] and cfg["seed"] == int(name.rsplit("-s", 1)[1]), name


FACTOR_BASE = {"spt-": "sfmlearner-pytorch-s0", "ours-": "ours-paper-s0"}


def test_each_run_of_the_objective_study_changes_one_factor_of_its_recipe(data):
    """spt-* runs change sfmlearner-pytorch, ours-* runs ours-paper (ours-bnoff-sampson: ours,
    i.e. ours-paper without batch norm), each in what its train_args name and nothing else; no
    run is a no-op; none flips."""
    configs = _configs(RESULTS / "objective", data)
    study = load_study(RESULTS / "objective")
    assert set(study.variants) >= {"sfmlearner-pytorch", "ours-paper"} and study.seeds == (0,)
    for name, cfg in configs.items():
        assert not cfg["flip"] and cfg["seed"] == 0 and cfg["steps"] == 1000, name
        group = name.rsplit("-s", 1)[0]
        if group in ("sfmlearner-pytorch", "ours-paper"):
            continue
        own = study.run_specs[group][1]
        named = {f"objective.{a.split('=')[0]}" for a in own if "=" in a}
        named |= {a[2:].replace("-", "_") for a in own if a.startswith("--") and a != "--objective"}
        base = configs[next(v for k, v in FACTOR_BASE.items() if group.startswith(k))]
        if group == "ours-bnoff-sampson":  # on `ours`: ours-paper with batch norm off
            base = configs["ours-bnoff-s0"]
        changed = _changed(cfg, base)
        assert changed == named and changed, (name, changed, named)
    assert configs["ours-paper-s0"]["batch_norm"] and not configs["ours-bnoff-s0"]["batch_norm"]


def test_the_seed_and_world_studies_are_the_two_recipes_with_and_without_flips(data):
    seeds = _configs(RESULTS / "objective_seeds", data)
    world1 = _configs(RESULTS / "objective_world1", data)
    assert len(seeds) == 12 and len(world1) == 4
    for configs in (seeds, world1):
        for name, cfg in configs.items():
            if "-flip-" in name:
                plain = name.replace("spt-flip", "sfmlearner-pytorch").replace("ours-flip", "ours")
                assert _changed(cfg, configs[plain]) == {"flip"} and cfg["flip"], name
            else:
                assert not cfg["flip"], name
    objective, w1 = load_study(RESULTS / "objective"), load_study(RESULTS / "objective_world1")
    assert load_study(RESULTS / "objective_seeds").stages == objective.stages  # the same world
    differ = [(a, b) for a, b in zip(objective.stages[0], w1.stages[0], strict=True) if a != b]
    assert differ == [("0", "1")] and w1.stages[0][w1.stages[0].index("--seed") + 1] == "1"
    for name in ("objective_seeds", "objective_world1"):
        ref = load_study(RESULTS / name)
        assert ref.reference_seeds == (0, 1) and ref.reference_args[:4] == ("-m", "0.2", "-s", "0.1")
        # its epoch is val_every steps: 20 of 50, as section 1b ran it
        assert (ref.schedule.steps // ref.schedule.val_every, ref.schedule.val_every) == (20, 50), name


# --------------------------------------------------------------------------------------------
# scripts and benchmarks: no sys.path edits, no imports of other scripts
# --------------------------------------------------------------------------------------------

PACKAGE = {"workbench", "models", "losses"}
TEST_HELPERS_ALLOWED: dict[str, str] = {
    # file: why it imports tests.support (it runs as a module from the checkout, `python -m`)
}


def _checkout_modules() -> set[str]:
    """Top-level names that would import something of the checkout other than the package: its
    folders and top-level modules, and every script's and benchmark's own name."""
    names = {p.name for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith(".")}
    names |= {p.stem for p in ROOT.glob("*.py")}
    names |= {p.stem for folder in ("scripts", "benchmarks") for p in (ROOT / folder).glob("*.py")}
    return names - PACKAGE


def problems_of(path: Path, rel: str, forbidden: set[str]) -> list[str]:
    """What in the file at `path` edits sys.path or imports the checkout outside the package."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        where = getattr(node, "lineno", 0)
        if (
            isinstance(node, ast.Attribute)
            and node.attr == "path"
            and getattr(node.value, "id", None) == "sys"
        ):
            out.append((where, f"{rel}:{where}: sys.path"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and "sys.path" in node.value:
            out.append((where, f"{rel}:{where}: sys.path in code it runs"))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "addsitedir":
            out.append((where, f"{rel}:{where}: site.addsitedir"))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            if isinstance(node, ast.ImportFrom) and node.level:
                out.append((where, f"{rel}:{where}: relative import"))
                continue
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for name in names:
                top = name.split(".")[0]
                if name.startswith("tests.support") and rel in TEST_HELPERS_ALLOWED:
                    continue
                if top in forbidden:
                    out.append((where, f"{rel}:{where}: imports {name}"))
    return [text for _, text in sorted(out)]


def test_no_script_or_benchmark_edits_sys_path_or_imports_another_script():
    forbidden = _checkout_modules()
    assert {"scripts", "benchmarks", "tests", "study", "ablation", "learning"} <= forbidden
    files = sorted([*(ROOT / "scripts").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")])
    assert len(files) >= 20
    found = [p for f in files for p in problems_of(f, str(f.relative_to(ROOT)), forbidden)]
    assert found == []
    for rel in TEST_HELPERS_ALLOWED:  # an entry goes once its file needs it no more
        assert "tests.support" in (ROOT / rel).read_text(), rel


def test_the_check_finds_each_kind_of_problem(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import sys\nfrom pathlib import Path\nimport numpy\nimport workbench.cli\n"
        "from losses import config\n"
        "sys.path.insert(0, str(Path(__file__).parent))\nimport study\nfrom scripts.ablation import main\n"
        "from tests.support.fake import write_predictions_from_gt\nfrom . import sibling\n"
        "import site\nsite.addsitedir('x')\nCODE = 'import sys; sys.path.append(1)'\n"
    )
    found = problems_of(bad, "scripts/bad.py", _checkout_modules())
    assert [f.split(": ", 1)[1] for f in found] == [
        "sys.path",
        "imports study",
        "imports scripts.ablation",
        "imports tests.support.fake",
        "relative import",
        "site.addsitedir",
        "sys.path in code it runs",
    ], found
