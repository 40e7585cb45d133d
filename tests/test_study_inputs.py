"""`sfmwb study run` on a study shaped like docs/results/kitti0009, at a toy size: its data named
by a placeholder that --input fills (the synthetic world's KITTI raw tree), depth scored by the
KITTI protocol on a split list of the study, a depth column on a subset of it, and a row of
another method's predictions (an array aligned with the split) scored by both. Then each fault a
user can make with such a study: exit 2, one line naming the file, nothing written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support.cli_faults import fails

from workbench.cli import main

ROOT = Path(__file__).resolve().parents[1]
H, W = 32, 96
COLUMN = "2 frames"


def _eval(split: str) -> list[str]:
    return ["eval", "depth", "--kitti-raw", "{raw}", "--split", split, "--checkpoint", "{checkpoint}",
            "--json", "{json}", "--device", "cpu", "--no-progress"]  # fmt: skip


def _spec(**over) -> dict:
    spec = {
        "format": "sfmwb-study",
        "version": 1,
        "name": "toy-kitti",
        "description": "a toy study on the synthetic world's KITTI raw tree",
        "data": {
            "stages": [["prepare", "kitti-raw", "{raw}", "--out", "{data}", "--cams", "2", "--min-parallax",
                        "0", "--keep-test-drives", "--height", str(H), "--width", str(W)]],
            "train": ["2000_01_01_drive_0001_sync_02"],
            "val": ["2000_01_01_drive_0002_sync_02"],
        },
        "schedule": {"steps": 2, "batch_size": 2, "height": H, "width": W, "val_every": 1,
                     "checkpoint_every": 1},
        "variants": ["sfmlearner-pytorch"],
        "seeds": [0],
        "evaluate": {
            "depth": _eval("{study}/scans.txt"),
            "depth_columns": {COLUMN: _eval("{study}/two.txt")},
            "pose": None,
        },
        "predictions": {"toy method": "{preds}/depth.npy"},
        **over,
    }  # fmt: skip
    return spec


@pytest.fixture(scope="module")
def raw(make_synth, module_tmp) -> Path:
    """A KITTI raw tree (two drives of 6 frames, velodyne scans) and the split of its second."""
    return make_synth(module_tmp.mktemp("raw"), layout="kitti-raw", scenes=2, val_scenes=1, frames=6,
                      height=H, width=W)  # fmt: skip


def _study(folder: Path, raw: Path, n_preds: int | None = None, **over) -> tuple[Path, Path]:
    """STUDY (study.json, scans.txt: the 6 scans, two.txt: 2 of them) and PREDS/depth.npy
    (`n_preds` rows, default one per scan) -> (STUDY, PREDS)."""
    study, preds = folder / "study", folder / "preds"
    study.mkdir(parents=True)
    preds.mkdir()
    scans = (raw / "test_files.txt").read_text().splitlines()
    assert len(scans) == 6
    (study / "scans.txt").write_text("".join(f"{s}\n" for s in scans))
    (study / "two.txt").write_text(f"{scans[1]}\n{scans[3]}\n")
    (study / "study.json").write_text(json.dumps(_spec(**over)))
    depth = np.random.default_rng(0).uniform(2.0, 30.0, (len(scans) if n_preds is None else n_preds, 8, 24))
    np.save(preds / "depth.npy", depth.astype(np.float32))
    return study, preds


def _tree(root: Path) -> dict[str, bytes | None]:
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
    }


def test_inputs_depth_columns_and_a_predictions_row(raw, tmp_path):
    study, preds = _study(tmp_path, raw)
    work = tmp_path / "work"
    proc = subprocess.run(
        [sys.executable, "-m", "workbench", "study", "run", str(study), "--work", str(work),
         "--input", f"raw={raw}", "--input", f"preds={preds}", "--jobs", "1"],
        capture_output=True, text=True, cwd=ROOT, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rec_path = study / "runs" / "sfmlearner-pytorch-s0.json"
    text = rec_path.read_text()
    rec = json.loads(text)
    # the run scored by the study's command and by its column, on the column's frames only
    assert rec["depth"]["n_images"] == 6 and rec["depth_columns"][COLUMN]["n_images"] == 2
    assert rec["pose"] == {"ate_mean": None, "ate_std": None, "n_snippets": None}  # "pose": null
    # the baselines: constant, untrained and the predictions row, each in both columns
    base = rec["baselines"]
    assert set(base["depth_columns"][COLUMN]) == {"constant", "untrained"}
    row = base["predictions"]["toy method"]
    assert row["file"] == "{preds}/depth.npy" and row["depth"]["n_images"] == 6
    assert row["depth_columns"][COLUMN]["n_images"] == 2
    # no path of this machine in the committed record: the placeholders stay
    assert str(tmp_path) not in text and str(raw) not in text
    assert "--input" not in text and rec["train_argv"][0] == "{work}/runs/sfmlearner-pytorch-s0"

    # the row's column is the column's own lines of the array: scored alone, the same numbers
    sub = tmp_path / "sub.npy"
    np.save(sub, np.load(preds / "depth.npy")[[1, 3]])
    alone = tmp_path / "alone.json"
    assert main(["eval", "depth", "--kitti-raw", str(raw), "--split", str(study / "two.txt"),
                 "--predictions", str(sub), "--json", str(alone), "--no-progress"]) == 0  # fmt: skip
    assert json.loads(alone.read_text())["abs_rel"] == pytest.approx(row["depth_columns"][COLUMN]["abs_rel"])

    # the report: the column's header and values, the predictions row with its file
    assert main(["study", "report", str(study)]) == 0
    report = (study / "report.md").read_text()
    assert f"| d<1.25 | {COLUMN}: abs rel | snippet ATE (m) |" in report
    d, c = row["depth"], row["depth_columns"][COLUMN]
    numbers = f"{d['abs_rel']:.3f} | {d['a1']:.3f} | {c['abs_rel']:.3f}"
    assert f"| toy method (`{{preds}}/depth.npy`) | - | {numbers} |" in report
    run_col = rec["depth_columns"][COLUMN]["abs_rel"]
    assert (
        f"| `sfmlearner-pytorch` | 0 | {rec['depth']['abs_rel']:.3f} |" in report
        and f"{run_col:.3f}" in report
    )


# --------------------------------------------------------------------------------------------
# the user's faults: exit 2, one line naming the file, nothing written
# --------------------------------------------------------------------------------------------


def _refused(capsys, tmp_path: Path, study: Path, *argv: str, needles=()) -> str:
    work = tmp_path / "work"
    before = _tree(tmp_path)
    line = fails(capsys, "study", "run", study, "--work", work, *argv, needles=needles)
    assert not work.exists()  # not even the work folder
    assert _tree(tmp_path) == before  # the study folder and the inputs as they were
    return line


def test_an_unfilled_placeholder_is_refused_naming_study_json(capsys, raw, tmp_path):
    study, preds = _study(tmp_path, raw)
    _refused(capsys, tmp_path, study, "--input", f"preds={preds}",
             needles=[f"{study / 'study.json'}: data.stages[0]: placeholder {{raw}} is not filled",
                      "--input raw=PATH"])  # fmt: skip
    # {checkpoint} is the evaluation's own: in train_args nothing fills it
    study2, _ = _study(tmp_path / "b", raw, train_args=["--init", "{checkpoint}"])
    _refused(
        capsys,
        tmp_path,
        study2,
        "--input",
        f"raw={raw}",
        "--input",
        f"preds={preds}",
        needles=[f"{study2 / 'study.json'}: train_args: placeholder {{checkpoint}} is not filled"],
    )


@pytest.mark.parametrize(
    "item, needle",
    [
        ("raw={missing}", "argument --input: no such file or folder: '{missing}'"),
        ("rwa={raw}", "--input 'rwa={raw}': {study}/study.json has no {{rwa}} to fill"),
        ("data={raw}", "--input 'data={raw}': {{data}} is the runner's own placeholder"),
        ("=x", "argument --input: '=x': expected NAME=PATH (the name before '=' is empty)"),
        ("r-aw={raw}", "--input 'r-aw={raw}': expected NAME=PATH"),
    ],
)
def test_a_bad_input_is_refused(capsys, raw, tmp_path, item, needle):
    study, preds = _study(tmp_path, raw)
    places = {"missing": tmp_path / "nowhere", "raw": raw, "study": study}
    _refused(capsys, tmp_path, study, "--input", item.format(**places), "--input", f"preds={preds}",
             needles=[needle.format(**places)])  # fmt: skip


def test_a_predictions_array_of_the_wrong_length_is_refused_naming_it(capsys, raw, tmp_path):
    study, preds = _study(tmp_path, raw, n_preds=5)
    _refused(
        capsys,
        tmp_path,
        study,
        "--input",
        f"raw={raw}",
        "--input",
        f"preds={preds}",
        needles=[f"{preds / 'depth.npy'}: 5 predictions for the 6 lines of evaluate.depth's --split"],
    )
    np.save(preds / "depth.npy", np.ones((6, 8), np.float32))  # not (N, H, W)
    _refused(
        capsys,
        tmp_path,
        study,
        "--input",
        f"raw={raw}",
        "--input",
        f"preds={preds}",
        needles=[f"{preds / 'depth.npy'}: shape (6, 8); a predictions array is (N, H, W)"],
    )
    (preds / "depth.npy").unlink()
    _refused(
        capsys,
        tmp_path,
        study,
        "--input",
        f"raw={raw}",
        "--input",
        f"preds={preds}",
        needles=[f"{preds / 'depth.npy'}: missing (predictions row 'toy method'"],
    )


def test_a_depth_column_off_the_main_split_is_refused_with_predictions_rows(capsys, raw, tmp_path):
    study, preds = _study(tmp_path, raw)
    (study / "two.txt").write_text("2000_01_01/2000_01_01_drive_0001_sync 0000000000 l\n")  # another drive
    _refused(capsys, tmp_path, study, "--input", f"raw={raw}", "--input", f"preds={preds}",
             needles=[f"{study / 'study.json'}: depth_columns.{COLUMN}'s split has",
                      "not a line of evaluate.depth's split"])  # fmt: skip
