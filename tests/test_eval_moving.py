"""`sfmwb eval depth --moving` per motion class: evidence AUCs and depth on movers, on a
small synthetic world with movers that cross the epipolar lines."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from support.checkpoints import random_checkpoint

from workbench.cli import main

CLASSES = ("across", "along", "with-camera", "all")


@pytest.fixture(scope="module")
def world(make_synth, module_tmp) -> Path:
    """2 scenes x 12 frames at 64x208 (1 held out), 2 crossing movers and 1 along, an ego turn."""
    return make_synth(
        module_tmp.mktemp("moving_world"),
        frames=12,
        motion_mix=(("crossing", 2), ("along", 1)),
        ego_turn_deg=8.0,
        seed=1,
        val_scenes=1,
        lidar=False,
    )


def _gt_predictions(root: Path, out: Path, with_sky: float = 80.0) -> Path:
    """A prediction folder of the ground-truth depth of the held-out scenes (no poses/)."""
    from workbench.data.folders import load_scene

    out.mkdir(parents=True, exist_ok=True)
    depths, lines = [], []
    for name in (root / "val.txt").read_text().split():
        scene = load_scene(root / name)
        for i in range(len(scene)):
            g = scene.read_depth(i)
            depths.append(np.where(g > 0, g, with_sky))
            lines.append(f"{name} {i:06d}\n")
    np.save(out / "depth.npy", np.stack(depths).astype(np.float32))
    (out / "frames.txt").write_text("".join(lines))
    return out / "depth.npy"


def _eval(data: Path, *source: str, json_out: Path) -> dict:
    argv = [
        "eval",
        "depth",
        "--data",
        str(data),
        *source,
        "--moving",
        "--json",
        str(json_out),
        "--no-progress",
    ]
    assert main(argv) == 0
    return json.loads(json_out.read_text())["moving"]


def _in_unit(x) -> bool:
    return x is not None and 0.0 <= x <= 1.0


class TestCheckpoint:
    def test_every_evidence_per_class_and_depth(self, world, tmp_path):
        mv = _eval(
            world,
            "--checkpoint",
            str(random_checkpoint(tmp_path / "m.pt", pose_net="PoseExpNet", variant="sfmlearner")),
            "--record",
            str(tmp_path / "m.rrd"),
            json_out=tmp_path / "r.json",
        )
        evidence = ("epipolar_weight", "explainability_inverted", "auto_mask", "flow_residual")
        for name in evidence:  # all movers against static: the keys of earlier versions, and new ones
            assert _in_unit(mv[name]["auc_overall"]) and _in_unit(mv[name]["auc_frame_mean"])
        assert set(mv["by_class"]) == set(CLASSES)
        for cls in CLASSES:
            for name in evidence:
                s = mv["by_class"][cls][name]
                assert set(s) >= {"auc_overall", "auc_frame_mean", "n_frames", "per_frame", "roc"}
                fpr, tpr = np.array(s["roc"]["fpr"]), np.array(s["roc"]["tpr"])
                if np.isfinite(s["auc_overall"] if s["auc_overall"] is not None else np.nan):
                    # the pooled curve: (0, 0) to (1, 1), monotone, its area near the pooled AUC
                    assert 2 < len(fpr) <= 101 and (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0, 0, 1, 1)
                    assert (np.diff(fpr) >= 0).all() and (np.diff(tpr) >= 0).all()
                    assert np.trapezoid(tpr, fpr) == pytest.approx(s["auc_overall"], abs=0.02)
            assert set(mv["by_class"][cls]["depth"]) >= {"abs_rel_moving", "hole_rate", "n_moving"}
        assert mv["by_class"]["all"]["flow_residual"] == mv["flow_residual"]
        for cls in ("across", "along"):  # the world has both
            assert _in_unit(mv["by_class"][cls]["flow_residual"]["auc_overall"])
            assert _in_unit(mv["by_class"][cls]["depth"]["hole_rate"])
        d = mv["depth"]
        assert _in_unit(d["hole_rate"]) and d["n_moving"] > 0 and d["abs_rel_moving"] > 0
        assert d["n_holes"] <= d["n_moving"] and len(d["per_frame"]) == 12
        n_cls = sum(mv["by_class"][c]["depth"]["n_moving"] for c in ("across", "along", "with-camera"))
        assert n_cls <= d["n_moving"]
        assert mv["flow"] == {"DIS on the fly": 10}  # targets 1..10 have a full snippet, no flow cache
        assert sum(mv["e_sources"].values()) == 10
        self._recorded_evidence(tmp_path / "m.rrd")

    @staticmethod
    def _recorded_evidence(rrd: Path) -> None:
        """The recording carries the flow residual and the auto-mask of the 10 frames scored."""
        from workbench.recording import paths
        from workbench.recording.reader import open_recording

        rec = open_recording(rrd)
        frames = rec.steps(paths.FRAME, paths.EVAL_FLOW_RESIDUAL).tolist()
        assert frames == list(range(1, 11)) == rec.steps(paths.FRAME, paths.EVAL_AUTO_MASK).tolist()
        for k in frames:
            flow = rec.at(paths.EVAL_FLOW_RESIDUAL, k, paths.FRAME)
            assert flow.dtype == np.float32 and np.isfinite(flow).mean() > 0.5
            assert np.nanstd(flow) > 0.01 and np.nanmin(flow) >= 0  # Sampson px, not constant
            mask = rec.at(paths.EVAL_AUTO_MASK, k, paths.FRAME)
            assert mask.shape == flow.shape and 0 < (mask > 127).mean() < 1


class TestPredictionFolder:
    def test_ground_truth_depth_has_no_holes_and_flow_sees_crossers(self, world, tmp_path):
        pred = _gt_predictions(world, tmp_path / "pred")
        assert not (tmp_path / "pred" / "poses").exists()
        mv = _eval(world, "--predictions", str(pred), json_out=tmp_path / "r.json")
        # depth keys without poses or warps
        d = mv["depth"]
        assert d["hole_rate"] == 0.0 and d["n_moving"] > 0
        assert d["abs_rel_moving"] == pytest.approx(0, abs=1e-6)
        assert d["abs_rel_static"] == pytest.approx(0, abs=1e-6)
        for cls in ("across", "along", "all"):
            assert mv["by_class"][cls]["depth"]["hole_rate"] == 0.0
        # no network: only the flow residual among the evidence maps
        assert "epipolar_weight" not in mv and "auto_mask" not in mv
        across = mv["by_class"]["across"]["flow_residual"]["auc_overall"]
        along = mv["by_class"]["along"]["flow_residual"]["auc_overall"]
        assert across > 0.5 and across > along

    def test_roc_figure_from_the_report(self, world, tmp_path):
        """scripts/moving_roc.py draws the report's per-class curves; a report without them is
        refused naming the file, and nothing is written."""
        import subprocess
        import sys

        import cv2

        script = Path(__file__).resolve().parents[1] / "scripts" / "moving_roc.py"
        pred = _gt_predictions(world, tmp_path / "pred")
        _eval(world, "--predictions", str(pred), json_out=tmp_path / "r.json")
        png = tmp_path / "fig" / "roc.png"

        def run(*args):
            return subprocess.run(
                [sys.executable, str(script), *args], capture_output=True, text=True, timeout=120
            )

        r = run(f"gt={tmp_path / 'r.json'}", "--out", str(png))
        assert r.returncode == 0, r.stderr
        img = cv2.imread(str(png))
        assert img is not None and img.shape[1] > 2 * img.shape[0]  # four square panels side by side
        bad = tmp_path / "plain.json"
        bad.write_text(json.dumps({"abs_rel": 0.2}))
        r = run(str(bad), "--out", str(tmp_path / "fig" / "none.png"))
        err = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(err) == 1 and str(bad) in err[0] and "moving.by_class" in err[0]
        assert sorted(p.name for p in png.parent.iterdir()) == ["roc.png"]

    def test_snippet_poses_give_the_warps_evidence(self, world, tmp_path):
        from support.fake import write_predictions_from_gt

        out = write_predictions_from_gt(world, tmp_path / "pred", blob=False)
        mv = _eval(world, "--predictions", str(out / "depth.npy"), json_out=tmp_path / "r.json")
        for name in ("epipolar_weight", "auto_mask", "flow_residual"):
            assert mv[name]["n_frames"] == 10 and _in_unit(mv[name]["auc_overall"])
            assert _in_unit(mv["by_class"]["across"][name]["auc_overall"])
        assert "explainability_inverted" not in mv
        assert _in_unit(mv["depth"]["hole_rate"])

    def test_flow_cache_gives_the_same_residual(self, world, tmp_path):
        root = tmp_path / "w"
        shutil.copytree(world, root)
        pred = _gt_predictions(root, tmp_path / "pred")
        before = _eval(root, "--predictions", str(pred), json_out=tmp_path / "a.json")
        assert main(["flow", str(root), "--no-progress"]) == 0
        after = _eval(root, "--predictions", str(pred), json_out=tmp_path / "b.json")
        assert after["flow"] == {"flow cache": 10} and before["flow"] == {"DIS on the fly": 10}
        a, b = before["flow_residual"]["auc_overall"], after["flow_residual"]["auc_overall"]
        assert math.isclose(a, b, abs_tol=1e-9)


def test_damaged_epipolar_file_exits_2_naming_it(world, tmp_path, capsys):
    root = tmp_path / "w"
    shutil.copytree(world, root)
    scene = (root / "val.txt").read_text().split()[0]
    bad = root / scene / "epipolar" / "000003_next.npz"
    bad.write_bytes(b"not an npz")
    pred = _gt_predictions(root, tmp_path / "pred")
    argv = ["eval", "depth", "--data", str(root), "--predictions", str(pred), "--moving", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err


def test_auto_mask_evidence_is_the_loss_modules_margin(world):
    """Diagnostics.evidence's auto-mask is losses.automask on the diagnostics' own warp."""
    import torch

    from losses.automask import auto_mask_margin
    from workbench.data.folders import load_scene
    from workbench.diagnostics import diagnose_prediction, snippet_batch, snippet_essential

    scene = load_scene(world / (world / "val.txt").read_text().split()[0])
    t, srcs = 4, [3, 5]
    imgs = {i: scene.read_image(i) for i in (3, 4, 5)}
    E, ok, src = snippet_essential(scene, t, srcs, imgs)
    from workbench.geometry import relative_pose

    P = torch.as_tensor(scene.poses)
    T = relative_pose(P[t].expand(2, 4, 4), P[srcs]).numpy()
    depth = np.where(scene.read_depth(t) > 0, scene.read_depth(t), 80.0)
    diag = diagnose_prediction(depth, T, [imgs[i] for i in (3, 4, 5)], scene.K, E, ok, src)
    score, valid = diag.evidence(0)["auto_mask"]
    H, W = depth.shape
    b = snippet_batch([imgs[i] for i in (3, 4, 5)], scene.K, E, ok, H, W)
    want = auto_mask_margin(b["tgt_img"], b["src_imgs"], diag.warped, diag.valid)[0, 0].numpy()
    np.testing.assert_allclose(score[valid], want[valid], rtol=1e-6)
    assert valid.mean() > 0.5


def test_maps_figure_of_a_frame(world, tmp_path):
    """scripts/moving_maps.py: the busiest frame's maps for a checkpoint as a PNG (one row of the
    frame, one a model); a frame without a full snippet exits 2 naming the scene, writing nothing."""
    import subprocess
    import sys

    import cv2

    script = Path(__file__).resolve().parents[1] / "scripts" / "moving_maps.py"
    ckpt = random_checkpoint(tmp_path / "m.pt", variant="ours-flow")
    scene = (world / "val.txt").read_text().split()[0]

    def run(*args):
        cmd = [sys.executable, str(script), str(world), "--scene", scene, "--checkpoint", f"m={ckpt}", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=180)

    png = tmp_path / "fig" / "maps.png"
    r = run("--out", str(png))
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > img.shape[0] > 200  # 4 columns, 2 rows
    r = run("--frame", "0", "--out", str(tmp_path / "fig" / "bad.png"))  # frame 0 has no previous frame
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and scene in err[0] and "no full" in err[0]
    assert sorted(p.name for p in png.parent.iterdir()) == ["maps.png"]
