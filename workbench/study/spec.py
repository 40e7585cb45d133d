"""STUDY/study.json -> a checked :class:`Study`, and the placeholders its commands carry.

The format is in the docstring of :mod:`workbench.study`. Every fault of the file is one
WorkbenchError naming it. Placeholders (``{data}``, ``{shared}``, ``{work}``, ``{study}``, the
``--input`` names, and in the evaluation commands ``{checkpoint}`` and ``{json}``) are filled by
:func:`expand`; :func:`check_placeholders` finds, before anything is written, one that nothing
would fill; :func:`unexpand` turns this machine's folders back into placeholders for a record.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from workbench.errors import WorkbenchError

__all__ = [
    "SPEC_FILE",
    "SPEC_FORMAT",
    "REFERENCE",
    "SCHEDULE_KEYS",
    "Schedule",
    "Study",
    "split_name",
    "load_study",
    "runs_to_do",
    "expand",
    "unexpand",
    "parse_inputs",
    "check_placeholders",
]

SPEC_FILE = "study.json"
SPEC_FORMAT = "sfmwb-study"
REFERENCE = "reference"
SCHEDULE_KEYS = ("steps", "batch_size", "height", "width", "val_every", "checkpoint_every", "precision")
OWN_PLACES = ("shared", "work", "study")
"""The runner's own folders (besides {data}); an --input may not take their names."""
EVAL_PLACES = ("checkpoint", "json")
"""Filled in the evaluation commands only."""
_PLACEHOLDER = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclasses.dataclass(frozen=True)
class Schedule:
    """What every run of a study shares: the training schedule and the image size."""

    steps: int
    batch_size: int
    height: int
    width: int
    val_every: int
    checkpoint_every: int
    precision: str = "fp32"


@dataclasses.dataclass(frozen=True)
class Study:
    """STUDY/study.json, checked."""

    folder: Path
    name: str
    description: str
    stages: tuple[tuple[str, ...], ...]
    train_scenes: tuple[str, ...] | None
    val_scenes: tuple[str, ...] | None
    schedule: Schedule
    train_args: tuple[str, ...]
    variants: tuple[str, ...]
    """The run groups in order: a preset's name, or a "runs" entry's name."""
    run_specs: dict[str, tuple[str, tuple[str, ...]]]
    """group name -> (preset, its own extra train arguments)."""
    seeds: tuple[int, ...]
    reference_seeds: tuple[int, ...]
    reference_args: tuple[str, ...]
    run_seeds: dict[str, tuple[int, ...]] = dataclasses.field(default_factory=dict)
    """group name -> its own seeds, where a "runs" entry gives them (the others: `seeds`)."""
    evaluate: dict[str, tuple[str, ...] | None] | None = None
    """{"depth": argv, "pose": argv or None (data without poses)}, or None: the default evaluation."""
    depth_columns: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Further depth evaluations, each its own column (e.g. the 4 Eigen test frames of a drive)."""
    predictions: dict[str, str] = dataclasses.field(default_factory=dict)
    """Rows of other methods' predictions: label -> a predictions array aligned with the lines of
    evaluate.depth's --split (e.g. PyDNet's), scored by every depth command."""

    @property
    def spec_path(self) -> Path:
        return self.folder / SPEC_FILE

    @property
    def runs_dir(self) -> Path:
        return self.folder / "runs"

    def run_names(self) -> list[str]:
        """Seed by seed (the first seed of everything is complete first); the reference of a
        seed beside that seed's runs."""
        names = []
        own = {seed for seeds in self.run_seeds.values() for seed in seeds}
        for seed in sorted(set(self.seeds) | set(self.reference_seeds) | own):
            if seed in self.reference_seeds:
                names.append(f"{REFERENCE}-s{seed}")
            names += [f"{v}-s{seed}" for v in self.variants if seed in self.seeds_of(v)]
        return names

    def seeds_of(self, group: str) -> tuple[int, ...]:
        """The seeds of run group `group`: its "runs" entry's own, else the study's."""
        return self.run_seeds.get(group, self.seeds)


def _is_seed(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def split_name(name: str) -> tuple[str, int]:
    """'ours-flow-s1' -> ('ours-flow', 1)."""
    variant, _, seed = name.rpartition("-s")
    return variant, int(seed)


_REFERENCE_RUN = re.compile(re.escape(REFERENCE) + r"-s[0-9]+")


def is_reference(name: str) -> bool:
    """Whether run `name` is one of SfmLearner-Pytorch's own train.py (``reference-sSEED``; a run
    group may not be named ``reference``, so no other run's name has that form)."""
    return _REFERENCE_RUN.fullmatch(name) is not None


def load_study(folder: str | Path) -> Study:
    """STUDY/study.json, read and checked; WorkbenchError naming the file and what is wrong."""
    from workbench.data.sizes import check_image_size
    from workbench.training.config import VARIANT_NAMES

    folder = Path(folder)
    path = folder / SPEC_FILE
    try:
        spec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: missing (a study folder holds study.json)") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise WorkbenchError(f"{path}: not readable as JSON ({e})") from None

    def bad(what: str) -> WorkbenchError:
        return WorkbenchError(f"{path}: {what}")

    if not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT:
        raise bad(f"not a study file (format must be {SPEC_FORMAT!r})")

    def seed_list(value: object, where: str, nonempty: bool = False) -> tuple[int, ...]:
        if not isinstance(value, list) or not all(_is_seed(x) for x in value) or (nonempty and not value):
            kind = "a non-empty list" if nonempty else "a list"
            raise bad(f"{where} must be {kind} of integers >= 0, got {value!r}")
        if len(set(value)) != len(value):
            raise bad(f"{where}: a seed is named twice")
        return tuple(int(x) for x in value)

    def strings(value: object, where: str) -> tuple[str, ...]:
        """A list of strings (a plain string would be read one character an entry)."""
        if not isinstance(value, list) or not all(isinstance(a, (str, int, float)) for a in value):
            raise bad(f"{where} must be a list of strings, got {value!r}")
        return tuple(str(a) for a in value)

    try:
        data, sched = spec["data"], spec["schedule"]
        if not isinstance(data.get("stages"), list):
            raise bad(f"data.stages must be a list of sfmwb argv lists, got {data.get('stages')!r}")
        stages = tuple(strings(st, f"data.stages[{i}]") for i, st in enumerate(data["stages"]))
        schedule = Schedule(**{k: sched[k] for k in SCHEDULE_KEYS if k in sched})
        variants = strings(spec.get("variants", []), "variants")
        run_specs = {v: (v, ()) for v in variants}
        run_seeds: dict[str, tuple[int, ...]] = {}
        for r in spec.get("runs", ()):
            name = str(r["name"])
            if name in run_specs:
                raise bad(f"run {name!r} is named twice")
            run_specs[name] = (str(r["variant"]), strings(r.get("train_args", []), f"runs.{name}.train_args"))
            if "seeds" in r:  # a run of its own seeds (e.g. one seed of an extra form)
                run_seeds[name] = seed_list(r["seeds"], f"run {name!r}: seeds", nonempty=True)
        evaluate = spec.get("evaluate")
        if evaluate is not None:
            # "pose": null for data without poses (a KITTI raw drive without OXTS)
            evaluate = {
                k: None if evaluate.get(k) is None else strings(evaluate[k], f"evaluate.{k}")
                for k in ("depth", "pose")
            }
            if evaluate["depth"] is None:
                raise bad("evaluate.depth: a depth evaluation command is needed")
            extra = spec["evaluate"].get("depth_columns") or {}
            columns = {str(k): strings(v, f"evaluate.depth_columns.{k}") for k, v in extra.items()}
        else:
            columns = {}
        predictions = {str(k): str(v) for k, v in (spec.get("predictions") or {}).items()}
        if predictions and evaluate is None:
            raise bad("predictions: rows of predictions need an evaluate.depth command with --split")
        seeds = seed_list(spec.get("seeds", []), "seeds")
        ref = spec.get("reference") or {}
        ref_seeds = seed_list(ref.get("seeds", []), "reference.seeds")
        ref_args = strings(ref.get("args", []), "reference.args")
        train_args = strings(spec.get("train_args", []), "train_args")
        splits = {k: (strings(data[k], f"data.{k}") if data.get(k) else None) for k in ("train", "val")}
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise bad(f"incomplete or mistyped ({type(e).__name__}: {e})") from None
    for name, (v, _) in run_specs.items():
        if v not in VARIANT_NAMES:
            raise bad(f"unknown variant {v!r} (one of {', '.join(VARIANT_NAMES)})")
        if not name or "/" in name or name == REFERENCE:
            raise bad(f"run name {name!r}: not a usable name")
        if _REFERENCE_RUN.match(name):
            raise bad(f"run name {name!r}: names of the form reference-sN are SfmLearner-Pytorch's own runs")
    if len(set(variants)) != len(variants):
        raise bad("a variant is named twice")
    for k in SCHEDULE_KEYS[:-1]:
        v = getattr(schedule, k)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise bad(f"schedule.{k} must be an integer >= 1, got {v!r}")
    if schedule.precision not in ("fp32", "bf16"):
        raise bad(f"schedule.precision must be fp32 or bf16, got {schedule.precision!r}")
    if ref_seeds and schedule.steps % schedule.val_every:
        raise bad("schedule.steps must be a multiple of val_every (the reference's epoch size)")
    check_image_size(schedule.height, schedule.width, f"{path}: schedule height/width")
    study = Study(
        folder=folder,
        name=str(spec.get("name", folder.name)),
        description=str(spec.get("description", "")),
        stages=stages,
        train_scenes=splits["train"],
        val_scenes=splits["val"],
        schedule=schedule,
        train_args=train_args,
        variants=tuple(run_specs),
        run_specs=run_specs,
        seeds=seeds,
        reference_seeds=ref_seeds,
        reference_args=ref_args,
        run_seeds=run_seeds,
        evaluate=evaluate,
        depth_columns=columns,
        predictions=predictions,
    )
    if not study.run_names():
        raise bad('nothing to run: no run has a seed ("seeds": [...]) and no reference seeds')
    return study


def runs_to_do(study: Study, done: Iterable[str], only: list[str] | None) -> list[str]:
    """The runs not yet recorded: all in the study's order, or those of --only in the order given
    (the user says which matter first)."""
    done = set(done)
    todo = [n for n in study.run_names() if n not in done]
    if only is None:
        return todo
    unknown = [n for n in only if n not in study.run_names()]
    if unknown:
        raise WorkbenchError(f"--only {' '.join(unknown)}: not runs of {study.spec_path}")
    return [n for n in dict.fromkeys(only) if n in todo]


# --------------------------------------------------------------------------------------------
# Placeholders
# --------------------------------------------------------------------------------------------


def expand(arg: str, data: Path, **places: Path | str) -> str:
    """`arg` with {data} and each of `places` ({shared}, {work}, {study}, the --input names, ...)
    filled in; WorkbenchError naming a placeholder left unfilled (:func:`check_placeholders`
    finds those first, naming study.json)."""
    out = arg.replace("{data}", str(data))
    for key, value in places.items():
        out = out.replace("{" + key + "}", str(value))
    left = _PLACEHOLDER.findall(out)
    if left:
        raise WorkbenchError(
            f"{arg!r}: placeholder {{{left[0]}}} is not filled (give it with --input {left[0]}=PATH)"
        )
    return out


def unexpand(arg: str, data: Path, places: Mapping[str, object]) -> str:
    """The reverse of :func:`expand` for a record: this machine's folders back to their
    placeholders, so that a committed record carries no path of the machine it was made on."""
    pairs = [("data", str(data))] + [(k, str(v)) for k, v in places.items() if isinstance(v, (str, Path))]
    for key, value in sorted(pairs, key=lambda kv: -len(kv[1])):  # the longest (innermost) first
        if value and value not in (".", "/"):
            arg = arg.replace(value, "{" + key + "}")
    return arg


def parse_inputs(items: Iterable[str], study: Study, places: Mapping[str, Path]) -> dict[str, Path]:
    """``--input NAME=PATH`` items -> {NAME: resolved PATH}. Refused (WorkbenchError naming the
    item): not NAME=PATH, a name of the runner's own, a name given twice or that study.json does
    not use, a PATH that does not exist."""
    used = {name for _, arg in _study_args(study) for name in _PLACEHOLDER.findall(arg)}
    out: dict[str, Path] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not _NAME.fullmatch(key) or not value:
            raise WorkbenchError(f"--input {item!r}: expected NAME=PATH (fills {{NAME}} in study.json)")
        if key in places or key in (*OWN_PLACES, "data", *EVAL_PLACES):
            raise WorkbenchError(f"--input {item!r}: {{{key}}} is the runner's own placeholder")
        if key in out:
            raise WorkbenchError(f"--input {item!r}: {{{key}}} is given twice")
        if key not in used:
            raise WorkbenchError(f"--input {item!r}: {study.spec_path} has no {{{key}}} to fill")
        if not Path(value).exists():
            raise WorkbenchError(f"--input {item!r}: {value} does not exist")
        out[key] = Path(value).resolve()
    return out


def _study_args(study: Study) -> Iterator[tuple[str, str]]:
    """(where in study.json, text) of every argument that may hold placeholders."""
    for i, stage in enumerate(study.stages):
        for a in stage:
            yield f"data.stages[{i}]", a
    for a in study.train_args:
        yield "train_args", a
    for name, (_, own) in study.run_specs.items():
        for a in own:
            yield f"runs[{name}].train_args", a
    for where, argv in _evaluate_commands(study):
        for a in argv:
            yield where, a
    for label, file in study.predictions.items():
        yield f"predictions[{label}]", file


def _evaluate_commands(study: Study) -> Iterator[tuple[str, tuple[str, ...]]]:
    """(where in study.json, argv) of every evaluation command."""
    for kind, argv in (study.evaluate or {}).items():
        if argv:
            yield f"evaluate.{kind}", argv
    for column, argv in study.depth_columns.items():
        yield f"evaluate.depth_columns[{column}]", argv


def check_placeholders(study: Study, names: Iterable[str]) -> None:
    """WorkbenchError naming study.json and the entry where a placeholder is not one of `names`
    (the folders and --input names of this call, besides {data}; {checkpoint} and {json} only
    in the evaluation commands): found before anything is made, not halfway through a run."""
    known = {"data", *names}
    for where, argv in _evaluate_commands(study):
        if not any("{json}" in a for a in argv):
            raise WorkbenchError(
                f"{study.spec_path}: {where}: no {{json}}: the runner reads the command's scores from "
                "the JSON file it fills in there (e.g. --json {json})"
            )
    for where, arg in _study_args(study):
        allowed = known | set(EVAL_PLACES) if where.startswith("evaluate.") else known
        for name in _PLACEHOLDER.findall(arg):
            if name not in allowed:
                hint = (
                    f"{{{name}}} is filled in the evaluate commands only"
                    if name in EVAL_PLACES
                    else f"give it with --input {name}=PATH"
                )
                raise WorkbenchError(
                    f"{study.spec_path}: {where}: placeholder {{{name}}} is not filled ({hint})"
                )
