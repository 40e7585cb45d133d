"""workbench.demo.train_runs, the demo's trainings as jobs of the project's runner
(workbench.study.runner), with real `sfmwb train` processes on a tiny world: a finished run is
not started again and a started one resumes from its last.pt; at the deadline the running ones
are stopped and the waiting ones not started, which one line says; a training that fails stops
the others, and its error names its log."""

from __future__ import annotations

import dataclasses
import json
import time

import pytest

from workbench.demo import SCHEDULES, TrainRun, _concurrent, checkpoint_step, train_runs
from workbench.errors import WorkbenchError

# a world and schedule of seconds: 32x96, batch 2, a checkpoint every step
TINY = dataclasses.replace(
    SCHEDULES["quick"], scenes=2, val_scenes=1, frames=6, height=32, width=96, moving=1, steps=1,
    batch_size=2, val_every=1, checkpoint_every=1,
)  # fmt: skip


@pytest.fixture(scope="module")
def world(make_synth, module_tmp):
    root = module_tmp.mktemp("world") / "data"
    return make_synth(root, scenes=2, val_scenes=1, frames=6, height=32, width=96, moving=1)


def _starts(run_dir) -> list[int]:
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [r["step"] for r in rows if r.get("event") == "start"]


def test_a_run_resumes_from_its_checkpoint_and_a_finished_one_is_not_started(world, module_tmp, capsys):
    run = module_tmp.mktemp("resume") / "spt"
    job = TrainRun("spt", "sfmlearner-pytorch", run, seed=0)
    assert train_runs(TINY, world, [job]) == {"spt": 1}
    assert checkpoint_step(run) == 1 and "--resume" not in capsys.readouterr().out
    two = dataclasses.replace(TINY, steps=2)
    assert train_runs(two, world, [job], resume=True) == {"spt": 2}
    out = capsys.readouterr().out
    assert "$ sfmwb train" in out and "--resume" in out and "[demo]   spt: " in out  # the held-out score
    assert checkpoint_step(run) == 2 and _starts(run) == [0, 1]
    log = (run / "train.log").read_text()
    assert train_runs(two, world, [job], resume=True) == {"spt": 2}  # nothing left to do
    assert "$ sfmwb" not in capsys.readouterr().out and (run / "train.log").read_text() == log
    assert train_runs(TINY, world, [job]) == {"spt": 1}  # without resume: afresh
    assert _starts(run) == [0]


def test_at_the_deadline_the_running_runs_stop_and_the_waiting_ones_do_not_start(world, module_tmp, capsys):
    out = module_tmp.mktemp("deadline")
    long = dataclasses.replace(TINY, steps=100_000)
    jobs = [TrainRun(n, "sfmlearner-pytorch", out / n, seed=0) for n in ("a", "b", "c", "d")]
    t0 = time.monotonic()
    steps = train_runs(long, world, jobs, deadline=t0 + 3.0)
    assert time.monotonic() - t0 < 120  # terminated, not trained to the end
    lines = [x for x in capsys.readouterr().out.splitlines() if "time budget reached" in x]
    assert len(lines) == 1 and lines[0].startswith("[demo] time budget reached: stopped ")
    stopped, not_started = (
        [] if part == "none" else part.split(", ")
        for part in lines[0].split("stopped ", 1)[1].split("; not started ")
    )
    # one training per core (the machine's), every other one waiting
    assert sorted(stopped + not_started) == ["a", "b", "c", "d"]
    assert len(stopped) == _concurrent(len(jobs))
    for name in not_started:
        assert steps[name] == 0 and not (out / name).exists()
    for name in stopped:
        assert (
            steps[name] == checkpoint_step(out / name) < long.steps and (out / name / "train.log").is_file()
        )


def test_a_failed_training_stops_the_others_and_its_error_names_its_log(
    world, module_tmp, leftover_processes
):
    out = module_tmp.mktemp("failed")
    long = dataclasses.replace(TINY, steps=100_000)
    jobs = [
        TrainRun("flow", "ours-flow", out / "flow", seed=0),  # the world has no E or flow cache: refused
        TrainRun("long", "sfmlearner-pytorch", out / "long", seed=0),
        TrainRun("later", "sfmlearner-pytorch", out / "later", seed=0),
    ]
    t0 = time.monotonic()
    with pytest.raises(WorkbenchError) as e:
        train_runs(long, world, jobs)
    assert time.monotonic() - t0 < 300
    assert str(e.value).startswith(f"{out / 'flow' / 'train.log'}: training flow failed (exit 2)")
    assert "error: " in (out / "flow" / "train.log").read_text()
    if _concurrent(len(jobs)) > 1:  # it ran beside the failed one, and was stopped
        assert (out / "long" / "train.log").is_file()
    assert checkpoint_step(out / "long") < long.steps and not (out / "later").exists()
    assert not [cmd for _, cmd in leftover_processes() if "workbench train" in cmd]
