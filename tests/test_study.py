"""`sfmwb study` at a toy size, run as a user runs it (subprocesses): a study made from its
stages, runs recorded as JSON, a second call that has nothing left to do (through the
compatibility script scripts/study.py), the report rebuilt from the committed JSON alone, and
SfmLearner-Pytorch's train.py stood in for by a script that writes what it writes (a checkpoint
pair per epoch) so the runner's copying, import and scoring run. The study's data and KITTI-style
evaluation with --input, depth columns and predictions rows: tests/test_study_inputs.py; the job
runner: tests/test_study_runner.py."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.cli_faults import error_line

from workbench.errors import WorkbenchError
from workbench.study.spec import expand, load_study, runs_to_do, unexpand

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "study.py"  # the compatibility wrapper of `sfmwb study`

SCHEDULE = {"steps": 2, "batch_size": 2, "height": 32, "width": 64, "val_every": 1, "checkpoint_every": 1}

# What SfmLearner-Pytorch's train.py leaves in its working folder, one pair per epoch, with the
# weights of the networks it trains (the same keys as its DispNetS / PoseExpNet).
FAKE_TRAIN_PY = f"""
import argparse, sys, time
from pathlib import Path
sys.path.insert(0, {str(ROOT)!r})
import torch
from models.dispnet import DispNet
from models.posenet import PoseExpNet
ap = argparse.ArgumentParser()
ap.add_argument("data"); ap.add_argument("-b", type=int); ap.add_argument("--epoch-size", type=int)
ap.add_argument("--epochs", type=int); ap.add_argument("--seed", type=int)
ap.add_argument("-m"); ap.add_argument("-s"); ap.add_argument("--sequence-length")
args = ap.parse_args()
assert (Path(args.data) / "train.txt").is_file(), "not the exported data"
torch.manual_seed(args.seed)
out = Path("checkpoints") / "run"
out.mkdir(parents=True)
disp, pose = DispNet(batch_norm=False), PoseExpNet(num_views=3, batch_norm=False)
for epoch in range(args.epochs):
    with torch.no_grad():
        for p in disp.parameters():
            p.mul_(0.99)
    torch.save({{"epoch": epoch + 1, "state_dict": disp.state_dict()}}, out / "dispnet_checkpoint.pth.tar")
    torch.save({{"epoch": epoch + 1, "state_dict": pose.state_dict()}}, out / "exp_pose_checkpoint.pth.tar")
    print("epoch", epoch + 1, flush=True)
    time.sleep(4.0)  # the runner reads a pair once it has stood for 2 s (polling every second)
"""


def _study(folder: Path, **over) -> Path:
    spec = {
        "format": "sfmwb-study",
        "version": 1,
        "name": "toy",
        "description": "a toy study",
        "data": {
            "stages": [
                ["synth", "{data}", "--scenes", "3", "--val-scenes", "1", "--frames", "6", "--height", "32",
                 "--width", "64", "--moving", "1", "--seed", "0"],
            ],
        },
        "schedule": SCHEDULE,
        "variants": ["sfmlearner-pytorch"],
        "seeds": [0],
        **over,
    }  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "study.json").write_text(json.dumps(spec))
    return folder


def _run(*args: str, script: bool = False) -> subprocess.CompletedProcess:
    """`sfmwb study ARGS` (or `python scripts/study.py ARGS`) as a user runs it."""
    command = [str(SCRIPT)] if script else ["-m", "workbench", "study"]
    return subprocess.run(
        [sys.executable, *command, *args], capture_output=True, text=True, cwd=ROOT, timeout=600
    )


def _error(proc: subprocess.CompletedProcess) -> str:
    """Exit 2 and one error line: `error: ...` (a WorkbenchError) or argparse's refusal."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    return error_line(proc.stderr)


def test_runs_recorded_continued_and_reported_from_json_alone(tmp_path):
    study = _study(tmp_path / "study")
    work = tmp_path / "work"
    proc = _run("run", str(study), "--work", str(work))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rec_path = study / "runs" / "sfmlearner-pytorch-s0.json"
    rec = json.loads(rec_path.read_text())
    assert rec["format"] == "sfmwb-study-run" and rec["variant"] == "sfmlearner-pytorch" and rec["seed"] == 0
    assert [s for s, _ in rec["curve"]] == [1, 2]
    # the final evaluation scores the same checkpoint with the same protocol as the last curve point
    assert rec["depth"]["abs_rel"] == pytest.approx(rec["curve"][-1][1], rel=1e-6)
    assert rec["depth"]["n_images"] > 0 and rec["pose"]["n_snippets"] > 0
    assert 0 < rec["baselines"]["constant_abs_rel"] < 1 and rec["machine"]
    # only small JSON in the study folder: checkpoints and logs stay in WORK
    assert sorted(p.name for p in study.rglob("*") if p.is_file()) == [
        "sfmlearner-pytorch-s0.json",
        "study.json",
    ]
    assert (work / "runs" / "sfmlearner-pytorch-s0" / "last.pt").is_file()

    # no machine path in the record: train_argv keeps the placeholders
    assert str(tmp_path) not in rec_path.read_text()
    assert rec["train_argv"][0] == "{work}/runs/sfmlearner-pytorch-s0"

    # a second call (here through the compatibility script) has nothing to do and changes nothing
    before = rec_path.stat().st_mtime_ns
    proc = _run("run", str(study), "--work", str(work), script=True)
    assert proc.returncode == 0 and "1 runs finished, 0 to run" in proc.stdout, proc.stdout + proc.stderr
    assert rec_path.stat().st_mtime_ns == before

    # another machine: the committed folder alone rebuilds the table and the plot
    copy = tmp_path / "elsewhere"
    shutil.copytree(study, copy)
    shutil.rmtree(work)
    proc = _run("report", str(copy))
    assert proc.returncode == 0, proc.stderr
    report = (copy / "report.md").read_text()
    assert "| `sfmlearner-pytorch` | 0 |" in report and f"{rec['depth']['abs_rel']:.3f}" in report
    assert "constant depth" in report and (copy / "curves.png").stat().st_size > 1000
    # a folder outside the working one is named without this machine's path
    assert "Built by `sfmwb study report STUDY (elsewhere)` from 1 run records." in report
    assert str(tmp_path) not in report

    # `status`: one line a run, the score column aligned however long a run's name
    spec = json.loads((copy / "study.json").read_text())
    long_name = "a-run-name-longer-than-any-column-width"
    spec["runs"] = [{"name": long_name, "variant": "sfmlearner-pytorch"}]
    (copy / "study.json").write_text(json.dumps(spec))
    proc = _run("status", str(copy))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["sfmlearner-pytorch-s0", f"{long_name}-s0"]
    assert lines[0].split()[1:3] == ["abs", "rel"] and lines[1].split()[1:] == ["-"]
    assert lines[0].index("abs rel") == lines[1].rindex("-") == len(f"{long_name}-s0") + 2

    # a study whose data was made from other stages is refused, naming the mark file
    changed = json.loads((study / "study.json").read_text())
    changed["data"]["stages"][0][3] = "4"
    changed["variants"] = ["sfmlearner"]
    (study / "study.json").write_text(json.dumps(changed))
    shutil.rmtree(study / "runs")
    (work / "data").mkdir(parents=True)
    (work / "data" / ".study-data.json").write_text(json.dumps({"stages": []}))
    assert ".study-data.json: " in _error(_run("run", str(study), "--work", str(work)))


def test_reference_run_through_a_stand_in_train_py(tmp_path):
    checkout = tmp_path / "SfmLearner-Pytorch"
    checkout.mkdir()
    (checkout / "train.py").write_text(FAKE_TRAIN_PY)
    study = _study(
        tmp_path / "study",
        variants=[],
        seeds=[],
        reference={"seeds": [3], "args": ["-m", "0.2", "-s", "0.1", "--sequence-length", "3"]},
    )
    work = tmp_path / "work"
    proc = _run("run", str(study), "--work", str(work), "--reference-checkout", str(checkout))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rec = json.loads((study / "runs" / "reference-s3.json").read_text())
    # one curve point per epoch (epoch size = val_every), the last epoch evaluated like our runs
    assert [s for s, _ in rec["curve"]] == [1, 2]
    assert rec["depth"]["abs_rel"] == pytest.approx(rec["curve"][-1][1], rel=1e-6)
    assert rec["reference_argv"][0] == "train.py" and "--seed" in rec["reference_argv"]
    assert not (work / "runs" / "reference-s3" / "epochs").exists()  # the copies are removed


def test_faults_name_the_file(tmp_path):
    bad = _study(tmp_path / "bad", variants=["nonsense"])
    line = _error(_run("run", str(bad), "--work", str(tmp_path / "w")))
    assert "study.json: unknown variant 'nonsense'" in line
    assert not (tmp_path / "w").exists()
    (bad / "study.json").write_text("{not json")
    assert "study.json: not readable as JSON" in _error(_run("report", str(bad)))
    (tmp_path / "empty").mkdir()
    assert "study.json: missing" in _error(_run("status", str(tmp_path / "empty")))
    line = _error(_run("status", str(tmp_path / "nothing")))  # argparse: STUDY is an existing folder
    assert "argument STUDY: no such folder" in line and str(tmp_path / "nothing") in line
    ok = _study(tmp_path / "ok", variants=[], seeds=[], reference={"seeds": [0], "args": []})
    line = _error(_run("run", str(ok), "--work", str(tmp_path / "w"), "--reference-checkout", str(tmp_path)))
    assert "train.py: missing" in line
    assert "no finished runs yet" in _error(_run("report", str(ok)))
    (ok / "runs").mkdir()
    (ok / "runs" / "reference-s0.json").write_text('{"format": "something else"}')
    assert "reference-s0.json: not a study run record" in _error(_run("report", str(ok)))


def test_named_runs_and_evaluation_commands_are_read_from_the_study(tmp_path):
    """A run other than a plain preset (e.g. a fine-tune) is a "runs" entry with its own train
    arguments; "evaluate" replaces the default evaluation; placeholders name the folders."""
    folder = _study(
        tmp_path / "s",
        runs=[{"name": "ours-ft", "variant": "ours", "train_args": ["--init", "{work}/demo/ours/last.pt"]}],
        evaluate={
            "depth": ["eval", "depth", "--kitti-raw", "{shared}/kitti", "--checkpoint", "{checkpoint}",
                      "--json", "{json}"],
            "pose": ["eval", "pose", "--data", "{data}", "--checkpoint", "{checkpoint}", "--json", "{json}"],
        },
    )  # fmt: skip
    st = load_study(folder)
    assert st.run_names() == ["sfmlearner-pytorch-s0", "ours-ft-s0"]
    assert st.run_specs["ours-ft"] == ("ours", ("--init", "{work}/demo/ours/last.pt"))
    places = {"shared": Path("/sh"), "work": Path("/w"), "study": folder}
    assert expand("{work}/demo/ours/last.pt", Path("/d"), **places) == "/w/demo/ours/last.pt"
    assert [expand(a, Path("/d"), checkpoint="C", json="J", **places) for a in st.evaluate["depth"]] == [
        "eval", "depth", "--kitti-raw", "/sh/kitti", "--checkpoint", "C", "--json", "J",
    ]  # fmt: skip
    # and back, for a record: the innermost folder first, "/" and "." never replaced
    assert unexpand("/w/data/x /sh/k", Path("/w/data"), places) == "{data}/x {shared}/k"
    assert unexpand("/d", Path("/"), {"work": "."}) == "/d"
    bad = _study(tmp_path / "b", runs=[{"name": "x", "variant": "nonsense"}])
    with pytest.raises(WorkbenchError, match="unknown variant 'nonsense'"):
        load_study(bad)
    twice = _study(tmp_path / "t", runs=[{"name": "sfmlearner-pytorch", "variant": "ours"}])
    with pytest.raises(WorkbenchError, match="named twice"):
        load_study(twice)


def test_a_run_entry_may_have_its_own_seeds(tmp_path):
    """One seed of an extra form in a two-seed study: its seed-1 run is no run of the study (not
    listed as still to come), the others keep the study's seeds; bad seeds name study.json."""
    st = load_study(
        _study(tmp_path / "s", seeds=[0, 1], runs=[
            {"name": "ours-minrep", "variant": "ours", "train_args": [], "seeds": [0]},
            {"name": "ours-late", "variant": "ours", "seeds": [2]},
        ])
    )  # fmt: skip
    assert st.run_names() == [
        "sfmlearner-pytorch-s0", "ours-minrep-s0", "sfmlearner-pytorch-s1", "ours-late-s2",
    ]  # fmt: skip
    assert st.seeds_of("sfmlearner-pytorch") == (0, 1) and st.seeds_of("ours-minrep") == (0,)
    cases = [([], "non-empty list"), ([0, 0], "named twice"), ([-1], ">= 0"), (["0"], ">= 0")]
    for seeds, why in [*cases, ([True], ">= 0"), (0, "non-empty list")]:
        bad = _study(tmp_path / "b", runs=[{"name": "x", "variant": "ours", "seeds": seeds}])
        with pytest.raises(WorkbenchError, match=rf"study.json: run 'x': .*{why}") as e:
            load_study(bad)
        assert str(bad / "study.json") in str(e.value)


def test_only_runs_in_the_order_given_and_skips_recorded_ones(tmp_path):
    st = load_study(_study(tmp_path / "s", variants=["sfmlearner-pytorch", "ours", "sfmlearner"]))
    assert runs_to_do(st, {}, None) == ["sfmlearner-pytorch-s0", "ours-s0", "sfmlearner-s0"]
    # the user's order, a name given twice run once, a recorded run left out
    only = ["sfmlearner-s0", "ours-s0", "sfmlearner-s0", "sfmlearner-pytorch-s0"]
    assert runs_to_do(st, {"ours-s0": {}}, only) == ["sfmlearner-s0", "sfmlearner-pytorch-s0"]
    with pytest.raises(WorkbenchError, match=r"--only ours-s9: not runs of .*study.json"):
        runs_to_do(st, {}, ["ours-s9"])


def test_last_validations_mean_is_over_the_curves_last_points_in_step_order():
    from workbench.study.report import last_validations_mean

    # stored out of order: the mean is over the five highest steps, not the last five entries
    curve = [[600, 0.9], [100, 0.5], [200, 0.4], [300, 0.3], [400, 0.2], [500, 0.1]]
    assert last_validations_mean({"curve": curve}) == pytest.approx((0.4 + 0.3 + 0.2 + 0.1 + 0.9) / 5)
    assert last_validations_mean({"curve": curve[:4]}) is None  # fewer points than asked for
    assert last_validations_mean({"curve": curve}, count=2) == pytest.approx(0.5)


def test_a_runs_wall_clock_is_on_disk_while_it_trains(tmp_path):
    """train_ours hands its WallClock to the wait: WORK/runs/NAME/study-wall.json is written as
    soon as the training process runs (a runner killed then still leaves it), long before the
    training writes its first metrics; the record's wall time counts from it. (The clock itself:
    tests/test_study_runner.py.)"""
    import threading
    import time

    from workbench.study.data import make_data
    from workbench.study.ours import WALL_FILE, train_ours
    from workbench.study.runner import JobContext

    study = load_study(_study(tmp_path / "study"))
    work = tmp_path / "work"
    places = {"shared": tmp_path, "work": work, "study": study.folder}
    data = make_data(study, work, places)
    run_dir = work / "runs" / "sfmlearner-pytorch-s0"
    out: dict = {}
    ctx = JobContext("sfmlearner-pytorch-s0", None, threading.Event())
    worker = threading.Thread(
        target=lambda: out.update(rec=train_ours(ctx, study, ctx.name, data, work, places))
    )
    worker.start()
    seen = None
    while worker.is_alive() and seen is None:
        if (run_dir / WALL_FILE).is_file():
            seen = {
                "metrics": (run_dir / "metrics.jsonl").exists(),
                "wall": json.loads((run_dir / WALL_FILE).read_text()),
            }
        time.sleep(0.05)
    worker.join(timeout=600)
    assert seen is not None and not seen["metrics"], seen  # written while the child starts up
    rec = out["rec"]
    assert 0 <= seen["wall"]["wall_s"] <= rec["wall_s"]
    assert json.loads((run_dir / WALL_FILE).read_text())["wall_s"] <= rec["wall_s"]


def test_baseline_rows_are_scored_by_the_studys_own_evaluation(tmp_path):
    """With its own depth evaluation (here the Eigen crop on the synthetic frames) a study's
    constant-depth and untrained rows are scored by that command, as its runs are; the curve's
    constant stays the trainer's score (no crop)."""
    import numpy as np

    from workbench.data.folders import list_scenes
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.study.baselines import baselines
    from workbench.training.heldout import scenes_with_depth

    data = tmp_path / "data"
    synth = [sys.executable, "-m", "workbench", "synth", str(data), "--scenes", "2", "--val-scenes", "1",
             "--frames", "6", "--height", "32", "--width", "64", "--seed", "0"]  # fmt: skip
    assert subprocess.run(synth, capture_output=True, cwd=ROOT, timeout=300).returncode == 0
    eigen = ["eval", "depth", "--data", "{data}", "--split", "val", "--crop", "eigen", "--checkpoint",
             "{checkpoint}", "--device", "cpu", "--json", "{json}", "--no-progress"]  # fmt: skip
    places = {"shared": tmp_path, "work": tmp_path / "w1", "study": tmp_path}
    own = baselines(
        data, load_study(_study(tmp_path / "s1", evaluate={"depth": eigen})), tmp_path / "w1", places
    )
    default = baselines(data, load_study(_study(tmp_path / "s2")), tmp_path / "w2", places)

    scenes = scenes_with_depth(list_scenes(data, "val"))

    def constant(crop):
        cfg = DepthEvalConfig(crop=crop, max_depth=80.0)
        res = [
            evaluate_image(sc.read_depth(i), np.ones((8, 8)), cfg) for sc in scenes for i in sc.depth_frames
        ]
        return mean_metrics([r for r in res if r is not None])["abs_rel"]

    assert constant("eigen") != pytest.approx(constant("none"), rel=1e-3)  # the crop matters here
    assert own["constant_abs_rel"] == pytest.approx(constant("eigen"), rel=1e-5)
    assert default["constant_abs_rel"] == pytest.approx(constant("none"), rel=1e-5)
    assert own["curve_constant_abs_rel"] == default["curve_constant_abs_rel"] == default["constant_abs_rel"]
    assert 0 < own["untrained_abs_rel"] < 1 and own["untrained_abs_rel"] != own["constant_abs_rel"]
    assert (tmp_path / "w1" / "baselines" / "untrained.json").is_file()
    # cached: a second call of the same study reads WORK/baselines.json; another evaluation
    # command is scored again (tests/test_study_faults.py has the other inputs)
    again = baselines(data, load_study(tmp_path / "s1"), tmp_path / "w1", places)
    assert again == own
    other = baselines(data, load_study(tmp_path / "s2"), tmp_path / "w1", places)
    assert other["constant_abs_rel"] == default["constant_abs_rel"] != own["constant_abs_rel"]


def test_a_small_export_is_listed_again_until_an_epoch_holds_val_every_batches(tmp_path):
    """train.py ends an epoch at min(batches, --epoch-size): 5 frames (3 three-frame samples) and
    val_every 4 x batch 2 = 8 samples need train.txt listed 3 times; the kitchen's 590 samples
    need no repeat; a second call leaves a filled list as it is."""
    from workbench.study.reference import fill_reference_epochs

    spec = _study(tmp_path / "s", reference={"seeds": [0], "args": ["--sequence-length", "3"]})
    raw = json.loads((spec / "study.json").read_text())
    raw["schedule"] = {**SCHEDULE, "steps": 8, "val_every": 4}
    (spec / "study.json").write_text(json.dumps(raw))
    study = load_study(spec)
    export = tmp_path / "export"
    (export / "a").mkdir(parents=True)
    for i in range(5):
        (export / "a" / f"{i:06d}.jpg").write_bytes(b"")
    (export / "train.txt").write_text("a\n")
    assert fill_reference_epochs(study, export) == 3
    assert (export / "train.txt").read_text() == "a\na\na\n"
    assert fill_reference_epochs(study, export) == 3
    assert (export / "train.txt").read_text() == "a\na\na\n"
    for i in range(5, 12):  # 12 frames: 10 samples >= 8
        (export / "a" / f"{i:06d}.jpg").write_bytes(b"")
    (export / "train.txt").write_text("a\n")
    assert fill_reference_epochs(study, export) == 1
    assert (export / "train.txt").read_text() == "a\n"
    (export / "train.txt").write_text("b\n")
    (export / "b").mkdir()
    with pytest.raises(WorkbenchError, match="train.txt: no training sample"):
        fill_reference_epochs(study, export)
