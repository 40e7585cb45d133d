"""One owner for a snippet's evidence: `sfmwb eval depth --moving` and the app get E,
flow and the model's maps of a snippet from ``workbench.diagnostics.diagnose_scene_snippet``, so
an ``ours-flow`` objective weighs with the same flow in both: the scene's flow cache, not a second
DIS run with the default settings."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.checkpoints import random_checkpoint


@pytest.fixture(scope="module")
def flow_world(make_synth, module_tmp):
    """One 5-frame 64x208 scene with movers, its five-point cache and a DIS flow cache made with
    settings other than the defaults (so the cache's flow differs from DIS on the fly)."""
    from workbench.cli import main

    root = make_synth(module_tmp.mktemp("flow_world"), scenes=1, frames=5, height=64, width=208, val_scenes=0)
    assert main(["essential", str(root)]) == 0
    assert main(["flow", str(root), "--preset", "ultrafast", "--finest-scale", "-1", "--no-progress"]) == 0
    return root


def _objective_flows(monkeypatch) -> list[torch.Tensor]:
    """The flow residual of every objective call from now on (training.step.score's batch)."""
    from workbench.training import step

    seen: list[torch.Tensor] = []
    score = step.score

    def spy(ocfg, outputs, batch):
        seen.append(batch["flow_residual"].detach().cpu().clone())
        return score(ocfg, outputs, batch)

    monkeypatch.setattr(step, "score", spy)
    return seen


def test_app_and_eval_give_ours_flow_the_same_flow(flow_world, tmp_path, monkeypatch):
    from workbench.app.checkpoint_source import predict_scene_with_checkpoint
    from workbench.data.folders import list_scenes
    from workbench.data.snippets import source_offsets
    from workbench.diagnostics import diagnose_scene_snippet
    from workbench.evaluation.items import folder_items
    from workbench.evaluation.run_moving import moving_report
    from workbench.flow_kernels import dis_flow, flow_epipolar_residual
    from workbench.inference import load_model

    ckpt = random_checkpoint(tmp_path / "ours-flow.pt", 64, 208, variant="ours-flow")
    model = load_model(ckpt, device="cpu")
    scene = list_scenes(flow_world)[0]
    offsets = source_offsets(3, 1)
    targets = [1, 2, 3]

    seen = _objective_flows(monkeypatch)
    report = moving_report(model, folder_items(flow_world, "all"))
    eval_flows, seen[:] = list(seen), []
    assert report["flow"] == {"flow cache": len(targets)}

    class _Bar:
        def update(self, n):
            pass

        def close(self):
            pass

    predict_scene_with_checkpoint(ckpt, scene, offsets, lambda desc, total: _Bar())
    app_flows = list(seen)

    assert len(eval_flows) == len(app_flows) == len(targets)
    for t, a, e in zip(targets, app_flows, eval_flows, strict=True):
        assert a.shape == (1, 2, 1, 64, 208)
        torch.testing.assert_close(a, e, rtol=0, atol=0, msg=f"target {t}")
    assert any(bool(f.abs().max() > 0) for f in app_flows)  # some pair has an E: a real comparison

    # and it is the cache's flow: DIS on the fly with the default settings would differ
    evs = [diagnose_scene_snippet(scene, t, offsets) for t in targets]
    assert all(ev.flow_source == "flow cache" for ev in evs)
    ev = next(ev for ev in evs if ev.E_valid.any())
    k = int(np.flatnonzero(ev.E_valid)[0])
    fresh = flow_epipolar_residual(dis_flow(ev.images[ev.target], ev.images[ev.sources[k]]), ev.E[k], scene.K)
    assert not np.allclose(np.nan_to_num(fresh), np.nan_to_num(ev.flow_residual[k]), atol=1e-3)
