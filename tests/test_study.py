"""scripts/study.py at a toy size, run as a user runs it (subprocesses): a study made from its
stages, runs recorded as JSON, a second call that has nothing left to do, the report rebuilt from
the committed JSON alone, and SfmLearner-Pytorch's train.py stood in for by a script that writes
what it writes (a checkpoint pair per epoch) so the runner's copying, import and scoring run."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "study.py"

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


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT, timeout=600
    )


def _error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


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

    # a second call has nothing to do and changes nothing
    before = rec_path.stat().st_mtime_ns
    proc = _run("run", str(study), "--work", str(work))
    assert proc.returncode == 0 and "1 runs finished, 0 to run" in proc.stdout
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
    assert "study.json: missing" in _error(_run("status", str(tmp_path / "nothing")))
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
    sys.path.insert(0, str(ROOT / "scripts"))
    import study as S

    folder = _study(
        tmp_path / "s",
        runs=[{"name": "ours-ft", "variant": "ours", "train_args": ["--init", "{work}/demo/ours/last.pt"]}],
        evaluate={
            "depth": ["eval", "depth", "--kitti-raw", "{shared}/kitti", "--checkpoint", "{checkpoint}",
                      "--json", "{json}"],
            "pose": ["eval", "pose", "--data", "{data}", "--checkpoint", "{checkpoint}", "--json", "{json}"],
        },
    )  # fmt: skip
    st = S.load_study(folder)
    assert st.run_names() == ["sfmlearner-pytorch-s0", "ours-ft-s0"]
    assert st.run_specs["ours-ft"] == ("ours", ("--init", "{work}/demo/ours/last.pt"))
    places = {"shared": Path("/sh"), "work": Path("/w"), "study": folder}
    assert S._expand("{work}/demo/ours/last.pt", Path("/d"), **places) == "/w/demo/ours/last.pt"
    assert [S._expand(a, Path("/d"), checkpoint="C", json="J", **places) for a in st.evaluate["depth"]] == [
        "eval", "depth", "--kitti-raw", "/sh/kitti", "--checkpoint", "C", "--json", "J",
    ]  # fmt: skip
    bad = _study(tmp_path / "b", runs=[{"name": "x", "variant": "nonsense"}])
    with pytest.raises(S.WorkbenchError, match="unknown variant 'nonsense'"):
        S.load_study(bad)
    twice = _study(tmp_path / "t", runs=[{"name": "sfmlearner-pytorch", "variant": "ours"}])
    with pytest.raises(S.WorkbenchError, match="named twice"):
        S.load_study(twice)


def test_only_runs_in_the_order_given_and_skips_recorded_ones(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import study as S

    st = S.load_study(_study(tmp_path / "s", variants=["sfmlearner-pytorch", "ours", "sfmlearner"]))
    assert S.runs_to_do(st, {}, None) == ["sfmlearner-pytorch-s0", "ours-s0", "sfmlearner-s0"]
    # the user's order, a name given twice run once, a recorded run left out
    only = ["sfmlearner-s0", "ours-s0", "sfmlearner-s0", "sfmlearner-pytorch-s0"]
    assert S.runs_to_do(st, {"ours-s0": {}}, only) == ["sfmlearner-s0", "sfmlearner-pytorch-s0"]
    with pytest.raises(S.WorkbenchError, match=r"--only ours-s9: not runs of .*study.json"):
        S.runs_to_do(st, {}, ["ours-s9"])


def test_last_validations_mean_is_over_the_curves_last_points_in_step_order():
    sys.path.insert(0, str(ROOT / "scripts"))
    import study as S

    # stored out of order: the mean is over the five highest steps, not the last five entries
    curve = [[600, 0.9], [100, 0.5], [200, 0.4], [300, 0.3], [400, 0.2], [500, 0.1]]
    assert S.last_validations_mean({"curve": curve}) == pytest.approx((0.4 + 0.3 + 0.2 + 0.1 + 0.9) / 5)
    assert S.last_validations_mean({"curve": curve[:4]}) is None  # fewer points than asked for
    assert S.last_validations_mean({"curve": curve}, count=2) == pytest.approx(0.5)


def test_wall_time_is_on_disk_while_the_run_trains(tmp_path, monkeypatch):
    """A runner killed mid-run (SIGKILL, a lost machine: no `finally` runs) leaves the wall time of
    the part it ran in study-wall.json, so the resumed run's record counts both parts."""
    import threading
    import time

    sys.path.insert(0, str(ROOT / "scripts"))
    import study as S

    # the clock writes again and again while the child still runs (_wait polls once a second)
    timing = tmp_path / "study-wall.json"
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    t0 = time.monotonic()
    waiter = threading.Thread(target=S._wait, args=(proc, None, S.wall_clock(timing, 100.0, t0, every_s=0.2)))
    waiter.start()
    try:
        during = 0.0
        while time.monotonic() - t0 < 30 and during < 100.5:  # a later write than the first
            time.sleep(0.1)
            during = json.loads(timing.read_text())["wall_s"] if timing.is_file() else 0.0
        assert proc.poll() is None and 100.5 <= during <= 100.0 + (time.monotonic() - t0), during
    finally:
        proc.kill()
        waiter.join(timeout=10)

    # and a run's training is waited for with it: the file is there before train_ours' own write
    study = S.load_study(_study(tmp_path / "study"))
    work = tmp_path / "work"
    places = {"shared": tmp_path, "work": work, "study": study.folder}
    data = S.make_data(study, work, places)
    seen = []
    real_wait = S._wait

    def spy(proc, deadline, poll=None):
        real_wait(proc, deadline, poll)
        seen.append(json.loads((work / "runs" / "sfmlearner-pytorch-s0" / "study-wall.json").read_text()))

    monkeypatch.setattr(S, "_wait", spy)
    rec = S.train_ours(study, "sfmlearner-pytorch-s0", data, work, None, places)
    assert len(seen) == 1 and 0 <= seen[0]["wall_s"] <= rec["wall_s"]


def test_baseline_rows_are_scored_by_the_studys_own_evaluation(tmp_path):
    """With its own depth evaluation (here the Eigen crop on the synthetic frames) a study's
    constant-depth and untrained rows are scored by that command, as its runs are; the curve's
    constant stays the trainer's score (no crop)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import numpy as np
    import study as S

    from workbench.data.folders import list_scenes
    from workbench.depth_metrics import DepthEvalConfig, evaluate_image, mean_metrics
    from workbench.training.heldout import scenes_with_depth

    data = tmp_path / "data"
    synth = [sys.executable, "-m", "workbench", "synth", str(data), "--scenes", "2", "--val-scenes", "1",
             "--frames", "6", "--height", "32", "--width", "64", "--seed", "0"]  # fmt: skip
    assert subprocess.run(synth, capture_output=True, cwd=ROOT, timeout=300).returncode == 0
    eigen = ["eval", "depth", "--data", "{data}", "--split", "val", "--crop", "eigen", "--checkpoint",
             "{checkpoint}", "--device", "cpu", "--json", "{json}", "--no-progress"]  # fmt: skip
    places = {"shared": tmp_path, "work": tmp_path / "w1", "study": tmp_path}
    own = S.baselines(
        data, S.load_study(_study(tmp_path / "s1", evaluate={"depth": eigen})), tmp_path / "w1", places
    )
    default = S.baselines(data, S.load_study(_study(tmp_path / "s2")), tmp_path / "w2", places)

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
    # cached: a second call reads WORK/baselines.json
    again = S.baselines(data, S.load_study(_study(tmp_path / "s1")), tmp_path / "w1", places)
    assert again == own
