"""scripts/ablation.py in parts, run as a user runs it (subprocesses) on the demo's quick world
(3 scenes of 10 frames at 64x208, batch 2) with 2 variants x 2 seeds and 96 steps.

The module's runs share one OUT: a call whose budget is too short stops (`stopped`), the command
it prints continues it, again under a budget (`resumed`), and, in the slow tests, once more
without one to the end (`finished`: 4 evaluations of ~30 s each on a busy 2-core machine).
"""

import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.demo import checkpoint_step

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "ablation.py"
VARIANTS = ("ours", "sfmlearner-pytorch")
SEEDS = (0, 1)
# Far more steps than a budget's worth: a run writes its 400 MB last.pt every 2 steps, so even an
# idle machine cannot finish one in the budget (16 steps did: CI's first seed finished, its second
# had not started, and no run was left between checkpoints), while the first checkpoint comes
# within seconds of a training's start.
STEPS = 96
# the quick demo's world; a validation (a point of the curve) every 32 steps, last.pt every 2
TOY = [
    *("--variants", *VARIANTS, "--seeds", ",".join(map(str, SEEDS)), "--steps", str(STEPS)),
    *("--scenes", "3", "--val-scenes", "1", "--frames", "10", "--moving", "2", "--batch-size", "2"),
    *("--val-every", "32", "--checkpoint-every", "2"),
]
# long enough for the world and a checkpoint or two of the first runs, far from 4 x 96 steps
BUDGET_MIN = "0.8"


def ablation(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def run_dirs(out: Path) -> dict[str, Path]:
    return {f"seed-{s}/{v}": out / f"seed-{s}" / "runs" / v for s in SEEDS for v in VARIANTS}


def steps_of(out: Path) -> dict[str, int]:
    return {name: checkpoint_step(d) for name, d in run_dirs(out).items()}


def metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def continue_command(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    at = [i for i, line in enumerate(lines) if "continue with:" in line]
    assert at, stdout[-3000:]
    return shlex.split(lines[at[-1] + 1])


def results_table(stdout: str) -> list[str]:
    """The lines of the ablation's table (the eval commands print tables of their own before it)."""
    lines = stdout.splitlines()
    at = [i for i, line in enumerate(lines) if line.startswith("[ablation] held-out synthetic scenes")]
    assert len(at) == 1, stdout[-3000:]
    table = []
    for line in lines[at[0] + 1 :]:
        if not line.startswith("|"):
            break
        table.append(line)
    return table


def tree(out: Path) -> dict[str, tuple[int, int]]:
    """Every file under `out` with its size and modification time."""
    return {str(p.relative_to(out)): (p.stat().st_size, p.stat().st_mtime_ns) for p in out.rglob("*")}


def _check(proc: subprocess.CompletedProcess, rc: int = 0) -> None:
    assert proc.returncode == rc, proc.stdout[-4000:] + proc.stderr[-4000:]


@pytest.fixture(scope="module")
def stopped(module_tmp):
    out = module_tmp.mktemp("ablation") / "out"
    proc = ablation("--out", str(out), *TOY, "--budget-min", BUDGET_MIN)
    _check(proc)
    return out, proc, steps_of(out)


@pytest.fixture(scope="module")
def resumed(stopped):
    out, first, _ = stopped
    argv = continue_command(first.stdout)
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    _check(proc)
    return out, proc, steps_of(out)


@pytest.fixture(scope="module")
def finished(resumed):
    out, second, _ = resumed
    argv = continue_command(second.stdout)
    at = argv.index("--budget-min")
    proc = subprocess.run(argv[:at] + argv[at + 2 :], capture_output=True, text=True, timeout=900)
    _check(proc)
    return out, proc


def test_a_call_over_its_budget_stops_with_checkpoints_and_the_command_to_continue(stopped):
    out, proc, steps = stopped
    assert not (out / "results.json").exists() and not (out / "curves.png").exists()
    assert (out / "ablation.json").is_file() and (out / "data" / "train.txt").is_file()
    assert "time budget reached" in proc.stdout
    assert any(0 < s < STEPS for s in steps.values()), steps  # a run stopped between checkpoints
    assert not all(s == STEPS for s in steps.values())
    for name, step in steps.items():  # the progress names every run with its last.pt's step
        assert any(line.split()[:2] == [name, str(step)] for line in proc.stdout.splitlines()), (name, step)
    argv = continue_command(proc.stdout)
    assert argv[argv.index("--out") + 1] == str(out.resolve())
    assert argv[argv.index("--budget-min") + 1] == BUDGET_MIN


def test_a_call_with_other_settings_is_refused_and_changes_nothing(stopped):
    out, _, _ = stopped
    before = tree(out)
    settings = out / "ablation.json"
    for change in (["--steps", "17"], ["--seeds", "0"], ["--variants", "ours"], ["--frames", "12"]):
        argv = list(TOY)
        at = argv.index(change[0])
        if change[0] == "--variants":
            argv[at : at + 1 + len(VARIANTS)] = change
        else:
            argv[at : at + 2] = change
        proc = ablation("--out", str(out), *argv)
        _check(proc, 2)
        err = proc.stderr.strip().splitlines()
        assert len(err) == 1 and str(settings) in err[0] and change[0].lstrip("-") in err[0], proc.stderr
        assert proc.stdout == ""
        assert tree(out) == before


def test_report_only_without_results_exits_2(stopped, tmp_path):
    out, _, _ = stopped
    for where in (out, tmp_path / "none"):
        proc = ablation("--out", str(where), "--report-only")
        _check(proc, 2)
        err = proc.stderr.strip().splitlines()
        assert len(err) == 1 and str(where / "results.json") in err[0], proc.stderr
    assert not (tmp_path / "none").exists() and not (out / "results.json").exists()


def test_the_next_call_resumes_each_run_from_its_checkpoint(stopped, resumed):
    out, _, before = stopped
    _, proc, after = resumed
    assert "--resume" in proc.stdout
    interrupted = {name: s for name, s in before.items() if 0 < s < STEPS}
    for name, step in interrupted.items():
        rows = metrics(run_dirs(out)[name])
        starts = [r["step"] for r in rows if r["event"] == "start"]
        assert starts[:2] == [0, step], (name, starts)  # the second part began at the checkpoint
        done = [r["step"] for r in rows if r["event"] == "step"]
        assert done == list(range(1, len(done) + 1)), (name, done)  # no step twice, none missing
        assert after[name] >= step
    assert any(after[n] > s for n, s in interrupted.items()), (before, after)


@pytest.mark.slow
def test_the_last_call_finishes_scores_and_reports_both_seeds(finished):
    out, proc = finished
    for name, run_dir in run_dirs(out).items():
        assert checkpoint_step(run_dir) == STEPS, name
        done = [r["step"] for r in metrics(run_dir) if r["event"] == "step"]
        assert done == list(range(1, STEPS + 1)), (name, done)  # the parts make one history
    results = json.loads((out / "results.json").read_text())
    assert list(results["variants"]) == list(VARIANTS)
    for variant, r in results["variants"].items():
        assert set(r["seeds"]) == {str(s) for s in SEEDS}
        per_seed = [e["depth"]["abs_rel"] for e in r["seeds"].values()]
        assert all(math.isfinite(v) for v in per_seed)
        assert r["mean"]["depth"]["abs_rel"] == pytest.approx(sum(per_seed) / len(per_seed))
        assert 0.0 <= r["mean"]["moving_auc"] <= 1.0
        for seed in SEEDS:
            assert f"| {variant}: seed {seed} |" in proc.stdout
        assert f"| {variant}: mean of {len(SEEDS)} seeds |" in proc.stdout
    assert math.isfinite(results["constant_depth_abs_rel"]) and "constant depth" in proc.stdout
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for seed in SEEDS:
        assert (out / f"seed-{seed}" / "reports" / "ours-depth.json").is_file()


@pytest.mark.slow
def test_report_only_reprints_the_table_without_training(finished):
    out, last = finished
    runs_before = {k: v for k, v in tree(out).items() if "/runs/" in k}
    curves_before = (out / "curves.png").stat().st_mtime_ns
    proc = ablation("--out", str(out), "--report-only")
    _check(proc)
    assert "sfmwb train" not in proc.stdout and "sfmwb eval" not in proc.stdout
    table = results_table(last.stdout)
    assert len(table) == 2 + len(VARIANTS) * (1 + len(SEEDS)) and results_table(proc.stdout) == table
    assert {k: v for k, v in tree(out).items() if "/runs/" in k} == runs_before
    assert (out / "curves.png").stat().st_mtime_ns > curves_before


@pytest.mark.slow
def test_a_run_trained_in_parts_equals_one_trained_at_once(stopped, finished, tmp_path):
    """The weights of a run stopped by the budget and resumed equal, bit for bit, those of the
    same `sfmwb train` command run straight through with the same torch threads."""
    import torch

    from workbench.demo import _threads_each
    from workbench.training.checkpoint import load_checkpoint

    out, first, before = stopped
    name = next(n for n, s in before.items() if 0 < s < STEPS)
    run_dir = run_dirs(out)[name]
    line = next(x for x in first.stdout.splitlines() if x.startswith("$ sfmwb train") and str(run_dir) in x)
    argv = shlex.split(line)[2:]
    argv[argv.index("--out") + 1] = str(tmp_path / "straight")
    env = dict(os.environ, OMP_NUM_THREADS=str(_threads_each(len(run_dirs(out)))))
    proc = subprocess.run(
        [sys.executable, "-m", "workbench", *argv], capture_output=True, text=True, timeout=600, env=env
    )
    _check(proc)
    parts, straight = load_checkpoint(run_dir / "last.pt"), load_checkpoint(tmp_path / "straight" / "last.pt")
    assert parts["step"] == straight["step"] == STEPS
    for net in ("depth_net", "pose_net"):
        for key, value in straight[net].items():
            assert torch.equal(parts[net][key], value), (name, net, key)
