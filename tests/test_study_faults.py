"""The study runner's faults that a user's study.json, command line or work folder can cause:
each is one line naming the file (exit 2, nothing made), or the runner does the right thing
(a relative --reference-* works from the run's folder, a run folder started with another
command is not resumed, a baseline cache of other inputs is scored again, a progress listener's
fault does not end the runs). Faults of the study's runs themselves: tests/test_study.py."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from support.cli_faults import cli, error_line

from workbench.errors import WorkbenchError
from workbench.study.spec import is_reference, load_study

SCHEDULE = {"steps": 2, "batch_size": 2, "height": 32, "width": 64, "val_every": 1, "checkpoint_every": 1}
STAGES = [["synth", "{data}", "--scenes", "2", "--val-scenes", "1", "--frames", "6", "--height", "32",
           "--width", "64", "--seed", "0"]]  # fmt: skip


def _study(folder: Path, drop: tuple[str, ...] = (), **over) -> Path:
    """A toy study.json in `folder`: the defaults below with `over`, the keys in `drop` left out."""
    spec = {
        "format": "sfmwb-study",
        "version": 1,
        "name": "toy",
        "data": {"stages": STAGES},
        "schedule": SCHEDULE,
        "variants": ["sfmlearner-pytorch"],
        "seeds": [0],
        **over,
    }
    for key in drop:
        del spec[key]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "study.json").write_text(json.dumps(spec))
    return folder


EVAL = ["eval", "depth", "--data", "{data}", "--checkpoint", "{checkpoint}"]

# Each entry: what the user wrote in study.json, and what the one line must say. A string where a
# list belongs was read one character an entry; a missing "seeds" ran nothing and exited 0.
BAD_SPECS = {
    "train_args a string": ({"train_args": "--lr 1e-4"}, "train_args must be a list of strings"),
    "train_args a number": ({"train_args": 5}, "train_args must be a list of strings"),
    "a stage a string": ({"data": {"stages": ["synth {data}"]}}, "data.stages[0] must be a list of strings"),
    "stages a string": ({"data": {"stages": "synth"}}, "data.stages must be a list"),
    "val a string": ({"data": {"stages": STAGES, "val": "scene1"}}, "data.val must be a list of strings"),
    "train a number": ({"data": {"stages": STAGES, "train": 3}}, "data.train must be a list of strings"),
    "variants a string": ({"variants": "ours"}, "variants must be a list of strings"),
    "seeds misspelt": ({"seed": [0]}, "nothing to run: no run has a seed"),
    "no seeds at all": ({"seeds": []}, "nothing to run: no run has a seed"),
    "a seed twice": ({"seeds": [0, 0]}, "seeds: a seed is named twice"),
    "a seed a string": ({"seeds": ["0"]}, "seeds must be a list of integers >= 0"),
    "reference seeds a number": ({"reference": {"seeds": 1}}, "reference.seeds must be a list of integers"),
    "reference args a string": (
        {"reference": {"seeds": [0], "args": "-m 0.2"}},
        "reference.args must be a list of strings",
    ),
    "a run named like a reference run": (
        {"runs": [{"name": "reference-s1", "variant": "ours"}]},
        "names of the form reference-sN are SfmLearner-Pytorch's own runs",
    ),
    "an evaluation without {json}": (
        {"evaluate": {"depth": EVAL}},
        "evaluate.depth: no {json}",
    ),
    "a depth column without {json}": (
        {
            "evaluate": {
                "depth": [
                    "eval",
                    "depth",
                    "--data",
                    "{data}",
                    "--checkpoint",
                    "{checkpoint}",
                    "--json",
                    "{json}",
                ],
                "depth_columns": {"c": ["eval", "depth", "--data", "{data}", "--checkpoint", "{checkpoint}"]},
            }
        },
        "evaluate.depth_columns[c]: no {json}",
    ),
}


@pytest.mark.parametrize("command", ["run", "status"])
@pytest.mark.parametrize("case", list(BAD_SPECS), ids=list(BAD_SPECS))
def test_a_bad_study_file_is_one_line_naming_it_and_nothing_is_made(capsys, tmp_path, case, command):
    over, needle = BAD_SPECS[case]
    study = _study(tmp_path / "s", drop=("seeds",) if "seed" in over else (), **over)
    work = tmp_path / "w"
    argv = ["study", command, str(study)] + (["--work", str(work)] if command == "run" else [])
    if command == "status" and "{json}" in needle:
        return  # the evaluation commands are checked where they would run
    code, _, err = cli(capsys, *argv)
    line = error_line(err)
    assert code == 2, err
    assert str(study / "study.json") in line and needle in line, line
    assert "Traceback" not in err
    assert not work.exists() and sorted(p.name for p in study.iterdir()) == ["study.json"]


def test_a_plain_run_name_of_a_reference_like_form_is_not_a_reference_run(tmp_path):
    st = load_study(_study(tmp_path / "s", runs=[{"name": "reference-small", "variant": "ours"}]))
    assert "reference-small-s0" in st.run_names() and not is_reference("reference-small-s0")
    assert is_reference("reference-s0") and is_reference("reference-s12")


# ------------------------------------------------------------------------ relative reference paths


def test_a_relative_reference_python_is_made_absolute_and_a_missing_one_is_named(tmp_path, monkeypatch):
    from workbench.study.run import _interpreter

    monkeypatch.chdir(tmp_path)
    venv_bin = tmp_path / "venv" / "bin"
    venv_bin.mkdir(parents=True)
    (venv_bin / "python").symlink_to(sys.executable)  # a venv's python is a link: kept, not resolved
    assert _interpreter("venv/bin/python") == str(venv_bin / "python")
    assert os.path.isabs(_interpreter(Path(sys.executable).name))  # a bare name: found on PATH
    with pytest.raises(WorkbenchError, match=r"--reference-python venv/bin/nope: no executable file there"):
        _interpreter("venv/bin/nope")
    with pytest.raises(WorkbenchError, match=r"--reference-python no-such-python-here: not found on PATH"):
        _interpreter("no-such-python-here")


def test_relative_reference_options_reach_the_reference_run_absolute(tmp_path, monkeypatch):
    """The reference's train.py runs in WORK/runs/reference-sN: the checkout and python a user
    gives relative to their own folder are passed on absolute."""
    import workbench.study.reference as reference
    from workbench.study.run import RunOptions, run_study

    seen = {}

    def fake_train_reference(ctx, study, name, data, work, checkout, python, places):
        seen.update(checkout=checkout, python=python)
        raise WorkbenchError("stand-in: the paths were seen")

    monkeypatch.setattr(reference, "train_reference", fake_train_reference)
    (tmp_path / "refs" / "ckout").mkdir(parents=True)
    (tmp_path / "refs" / "ckout" / "train.py").write_text("")
    (tmp_path / "refs" / "py").symlink_to(sys.executable)
    study = _study(tmp_path / "s", variants=[], seeds=[], reference={"seeds": [0], "args": []})
    data = tmp_path / "data"
    data.mkdir()
    monkeypatch.chdir(tmp_path)
    opts = RunOptions(
        work=Path("w"), data=Path("data"), reference_checkout=Path("refs/ckout"), reference_python="refs/py"
    )
    monkeypatch.setattr("workbench.study.baselines.baselines", lambda *a: {})
    with pytest.raises(WorkbenchError, match="stand-in"):
        run_study(study, opts)
    assert seen == {"checkout": tmp_path / "refs" / "ckout", "python": str(tmp_path / "refs" / "py")}


# ------------------------------------------------------------------------ a run folder's command


def test_a_run_folder_started_with_another_command_is_not_resumed(tmp_path):
    from workbench.study.ours import START_FILE, _started_as

    study = load_study(_study(tmp_path / "s"))
    run_dir = tmp_path / "w" / "runs" / "sfmlearner-pytorch-s0"
    run_dir.mkdir(parents=True)
    now = ["{work}/runs/sfmlearner-pytorch-s0", "--variant", "sfmlearner-pytorch", "--lr", "1e-4"]
    assert _started_as(run_dir, study, "sfmlearner-pytorch-s0", now) is None  # an older runner's folder
    (run_dir / START_FILE).write_text(json.dumps({"train_argv": now, "commit": "abc1234"}))
    assert _started_as(run_dir, study, "sfmlearner-pytorch-s0", now)["commit"] == "abc1234"
    changed = [*now[:-1], "2e-4"]
    with pytest.raises(WorkbenchError) as e:
        _started_as(run_dir, study, "sfmlearner-pytorch-s0", changed)
    assert str(e.value).startswith(f"{run_dir}: started with another command than {study.spec_path}")
    assert "'1e-4' -> '2e-4'" in str(e.value) and "remove the folder" in str(e.value)
    (run_dir / START_FILE).write_text("{not json")
    with pytest.raises(WorkbenchError, match=r"study-run.json: not a run start file"):
        _started_as(run_dir, study, "sfmlearner-pytorch-s0", now)


def test_a_records_fault_says_to_remove_the_run_folder_too(capsys, tmp_path):
    study = _study(tmp_path / "s")
    (study / "runs").mkdir()
    (study / "runs" / "sfmlearner-pytorch-s0.json").write_text("{not json")
    code, _, err = cli(capsys, "study", "status", str(study))
    line = error_line(err)
    assert code == 2 and "sfmlearner-pytorch-s0.json: not readable as JSON" in line
    assert "WORK/runs/sfmlearner-pytorch-s0 to train it afresh" in line


def test_status_shows_a_run_whose_score_was_not_finite(capsys, tmp_path):
    import dataclasses

    from workbench.study.records import RUN_FORMAT

    study = _study(tmp_path / "s")
    (study / "runs").mkdir()
    schedule = dataclasses.asdict(load_study(study).schedule)
    rec = {"format": RUN_FORMAT, "schedule": schedule, "depth": {"abs_rel": None}, "machine": "M"}
    (study / "runs" / "sfmlearner-pytorch-s0.json").write_text(json.dumps(rec))
    code, out, err = cli(capsys, "study", "status", str(study))
    assert code == 0, err
    assert "abs rel none (not finite)  (M)" in out


# ------------------------------------------------------------------------ the baselines' cache


def test_the_baseline_cache_is_scored_again_when_its_inputs_change(tmp_path, monkeypatch):
    import workbench.study.baselines as baselines_module

    calls = []
    monkeypatch.setattr(baselines_module, "_untrained", lambda study: None)

    def scored(data, study, nets) -> dict:
        calls.append(str(data))
        return {"version": baselines_module.BASELINES_VERSION, "n": len(calls)}

    monkeypatch.setattr(baselines_module, "_trainer_scored", scored)
    study = load_study(_study(tmp_path / "s"))
    work = tmp_path / "w"
    work.mkdir()

    def n(data, st) -> int:
        out = baselines_module.baselines(tmp_path / data, st, work, {})
        assert "made_of" not in out  # what the cache was made of stays in the cache
        return out["n"]

    assert n("d1", study) == 1 and n("d1", study) == 1  # cached
    assert n("d2", study) == 2  # other data
    other_size = load_study(_study(tmp_path / "s2", schedule={**SCHEDULE, "height": 64}))
    assert n("d2", other_size) == 3 and n("d2", other_size) == 3
    (work / "baselines.json").write_text("{not json")  # a damaged cache is scored again
    assert n("d2", other_size) == 4


# ------------------------------------------------------------------------ the runner's listener


def test_a_listener_that_raises_does_not_end_the_runs(capsys):
    from workbench.study.runner import Job, run_jobs

    def listener(event):
        if event.kind == "done":
            raise TypeError("a bug in the progress line")

    jobs = [Job(n, lambda ctx, n=n: n) for n in ("a", "b", "c")]
    outcome = run_jobs(jobs, 1, None, on_event=listener)
    assert outcome.results == {"a": "a", "b": "b", "c": "c"} and not outcome.not_started
    assert (
        "progress listener failed on a done: TypeError: a bug in the progress line" in capsys.readouterr().out
    )


# ------------------------------------------------------------------------ the report's words


def test_the_report_names_no_folder_of_this_machine(tmp_path, monkeypatch):
    from workbench.study.report import _shown

    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs" / "results" / "toy").mkdir(parents=True)
    assert _shown(tmp_path / "docs" / "results" / "toy") == os.path.join("docs", "results", "toy")
    assert _shown(Path("docs/results/toy")) == os.path.join("docs", "results", "toy")
    assert _shown(tmp_path.parent / "elsewhere") == "STUDY (elsewhere)"
