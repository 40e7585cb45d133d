"""SnippetDataset: batch keys, augmentation consistent with K, the five-point join, bad input."""

import numpy as np
import pytest
import torch

from workbench.data.dataset import ResumableSampler, SnippetDataset
from workbench.data.folders import SceneWriter, write_split
from workbench.data.snippets import snippet_pairs
from workbench.errors import WorkbenchError
from workbench.fivepoint import write_essential_cache
from workbench.fivepoint_kernels import EssentialEstimate
from workbench.geometry import essential_from_pose, pose_vec_to_mat

H0, W0 = 40, 120  # stored images; the network size below is 32x96 (a resize happens)
K0 = np.array([[70.0, 0, 59.5], [0, 68.0, 19.5], [0, 0, 1]])


def ramp_image(seed: int) -> np.ndarray:
    """R encodes the column (2 per pixel), G the row (5 per pixel), B noise."""
    v, u = np.mgrid[0:H0, 0:W0]
    b = np.random.default_rng(seed).integers(0, 255, (H0, W0))
    return np.stack([2 * u, 5 * v, b], -1).astype(np.uint8)


def poses(n: int) -> np.ndarray:
    """T_world_cam of a camera driving forward and turning a little."""
    vec = torch.tensor(
        [[0.05 * i, 0.01 * i, 0.5 * i, 0.0, 0.02 * i, 0.0] for i in range(n)], dtype=torch.float64
    )
    return pose_vec_to_mat(vec).numpy()


def make_dataset(root, scenes=("a", "b", "c"), frames=6, val=("c",), cache=False):
    for k, name in enumerate(scenes):
        w = SceneWriter(root / name, K0)
        P = poses(frames)
        for i in range(frames):
            depth = np.full((H0, W0), 5.0 + i, np.float32)
            w.add_frame(ramp_image(100 * k + i), pose=P[i], depth=depth)
        w.close()
        if cache:
            from workbench.data.folders import load_scene
            from workbench.geometry import relative_pose

            sc = load_scene(root / name)
            pairs = snippet_pairs(frames, 3, 1)
            Pt = torch.from_numpy(P)
            est = []
            for t, s in pairs:
                T = relative_pose(Pt[t], Pt[s])
                E = essential_from_pose(T).numpy()
                est.append(
                    EssentialEstimate(0, E, T[:3, :3].numpy(), T[:3, 3].numpy() / T[:3, 3].norm().item(), 100)
                )
            write_essential_cache(sc, 3, 1, pairs, est)
    write_split(root, "train", [s for s in scenes if s not in val])
    write_split(root, "val", list(val))
    return root


def decode(img: torch.Tensor) -> np.ndarray:
    """(3, H, W) in [-1, 1] -> (H, W, 2) original [u, v] encoded by ramp_image."""
    x = (img.numpy() + 1.0) * 127.5
    return np.stack([x[0] / 2.0, x[1] / 5.0], -1)


def test_batch_keys_and_shapes(tmp_path):
    ds = SnippetDataset(make_dataset(tmp_path), "train", 32, 96, augment=True)
    assert len(ds) == 2 * 4
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=3)))
    assert batch["tgt_img"].shape == (3, 3, 32, 96) and batch["tgt_img"].dtype == torch.float32
    assert batch["src_imgs"].shape == (3, 2, 3, 32, 96)
    assert -1.0 <= batch["tgt_img"].min() and batch["tgt_img"].max() <= 1.0
    assert batch["K"].shape == (3, 3, 3)
    assert batch["E_ts"].shape == (3, 2, 3, 3) and not batch["E_valid"].any()
    assert batch["gt_depth"].shape == (3, 1, 32, 96)
    assert batch["gt_T_src_tgt"].shape == (3, 2, 4, 4)
    assert batch["scene_index"].dtype == torch.int64 and batch["tgt_index"].tolist() == [1, 2, 3]


@pytest.mark.parametrize("augment, per_axis", [(False, False), (True, False), (True, True)])
def test_pixels_agree_with_K_after_resize_and_crop(tmp_path, augment, per_axis):
    """The original pixel each output pixel shows (decoded from the ramp) is K0 K_aug^-1 p',
    with one scale for both axes or (per_axis, SfmLearner-Pytorch's) one for each."""
    ds = SnippetDataset(
        make_dataset(tmp_path), "train", 32, 96, augment=augment, scale_max=1.15, scale_per_axis=per_axis
    )
    Ks = []
    for key in [(0, 0), (3, 1), (5, 7)]:
        item = ds[key]
        Ks.append(item["K"])
        K = item["K"].double().numpy()
        v, u = np.mgrid[0:32, 0:96]
        p = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3).T  # (3, N)
        expect = (K0 @ np.linalg.inv(K) @ p)[:2].T.reshape(32, 96, 2)
        for img in [item["tgt_img"], *item["src_imgs"]]:
            got = decode(img)
            inner = (slice(2, -2), slice(2, -2))
            np.testing.assert_allclose(got[inner], expect[inner], atol=0.6)
    if augment:  # the crops differ between items and epochs
        assert not torch.allclose(Ks[0], Ks[1]) or not torch.allclose(Ks[1], Ks[2])


def test_ground_truth_E_stays_valid_after_augmentation(tmp_path):
    ds = SnippetDataset(make_dataset(tmp_path, cache=True), "train", 32, 96, augment=True, essential=True)
    item = ds[(2, 3)]
    assert item["E_valid"].all()
    T = item["gt_T_src_tgt"].double()
    torch.testing.assert_close(item["E_ts"].double(), essential_from_pose(T), atol=1e-5, rtol=0)
    K = item["K"].double()
    # true correspondences: points in front of the target, projected into both original images
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.uniform(-3, 3, (50, 2)), rng.uniform(4, 20, (50, 1))], 1).T  # (3, 50)
    K0t = torch.from_numpy(K0)
    for s in range(2):
        R, t = T[s, :3, :3].numpy(), T[s, :3, 3].numpy()
        p_t = K0 @ X
        p_s = K0 @ (R @ X + t[:, None])
        p_t, p_s = p_t / p_t[2], p_s / p_s[2]
        # the same points in the augmented images (the mapping the pixel test checks)
        A = K.numpy() @ np.linalg.inv(K0)
        q_t, q_s = A @ p_t, A @ p_s
        E = item["E_ts"][s].double().numpy()
        res = np.abs(np.sum((np.linalg.inv(K.numpy()) @ q_s) * (E @ (np.linalg.inv(K.numpy()) @ q_t)), 0))
        assert res.max() < 1e-5
        # normalising with the stale K (not updated by the augmentation) breaks the constraint
        stale = np.linalg.inv(K0t.numpy())
        bad = np.abs(np.sum((stale @ q_s) * (E @ (stale @ q_t)), 0))
        assert bad.max() > 1e-3


def test_augmentation_is_a_function_of_seed_epoch_index(tmp_path):
    ds = SnippetDataset(make_dataset(tmp_path), "train", 32, 96, augment=True, seed=3)
    a, b = ds[(1, 2)], ds[(1, 2)]
    torch.testing.assert_close(a["tgt_img"], b["tgt_img"])
    torch.testing.assert_close(a["K"], b["K"])


def test_sampler_resumes_and_splits(tmp_path):
    s = ResumableSampler(10, batch_size=2, seed=1)
    s.set_epoch(4)
    full = list(s)
    s.set_epoch(4, start_batch=3)
    assert list(s) == full[6:]
    assert sorted(i for i, _ in full) == list(range(10)) and all(e == 4 for _, e in full)
    r0, r1 = (
        ResumableSampler(10, 2, 1, rank=0, world_size=2),
        ResumableSampler(10, 2, 1, rank=1, world_size=2),
    )
    a, b = {i for i, _ in r0}, {i for i, _ in r1}
    assert not (a & b) and len(a) == len(b) == 4
    with pytest.raises(WorkbenchError, match="fewer than one batch"):
        ResumableSampler(3, batch_size=4)


def test_no_snippets_is_a_clear_error(tmp_path):
    make_dataset(tmp_path, frames=2)
    with pytest.raises(WorkbenchError, match="no snippets of length 3"):
        SnippetDataset(tmp_path, "train", 32, 96)


def test_mixed_image_sizes_name_the_file(tmp_path):
    make_dataset(tmp_path)
    import cv2

    cv2.imwrite(str(tmp_path / "a" / "000003.png"), np.zeros((48, 120, 3), np.uint8))
    with pytest.raises(WorkbenchError, match=r"a/000003.png: image size 120x48 differs"):
        SnippetDataset(tmp_path, "train", 32, 96)


def test_missing_cache_says_run_essential(tmp_path):
    make_dataset(tmp_path)
    with pytest.raises(WorkbenchError, match="sfmwb essential"):
        SnippetDataset(tmp_path, "train", 32, 96, essential=True)


def _flipped_key(ds, want: bool, index: int = 2) -> tuple[int, int]:
    """An (index, epoch) whose drawn augmentation is (not) mirrored."""
    for epoch in range(50):
        if bool(ds[(index, epoch)]["flipped"]) == want:
            return index, epoch
    raise AssertionError("no such epoch in 50")


def test_flip_mirrors_pixels_consistently_with_K(tmp_path):
    """A mirrored item shows at p' the original pixel K0 F K^-1 p' (F = diag(-1, 1, 1)): the
    mirrored image is the camera of the mirrored world, K from flip_intrinsics."""
    ds = SnippetDataset(make_dataset(tmp_path), "train", 32, 96, augment=True, flip=True)
    seen = {bool(ds[(3, e)]["flipped"]) for e in range(20)}
    assert seen == {False, True}  # a coin, not always one side
    item = ds[_flipped_key(ds, True)]
    K = item["K"].double().numpy()
    assert K[0, 0] > 0  # the mirrored world's camera, not a negative focal length
    v, u = np.mgrid[0:32, 0:96]
    p = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3).T
    expect = (K0 @ np.diag([-1.0, 1.0, 1.0]) @ np.linalg.inv(K) @ p)[:2].T.reshape(32, 96, 2)
    for img in [item["tgt_img"], *item["src_imgs"]]:
        np.testing.assert_allclose(decode(img)[2:-2, 2:-2], expect[2:-2, 2:-2], atol=0.6)


def test_flip_mirrors_poses_and_E_with_the_world(tmp_path):
    """Mirrored scene points project through K, T and E of the mirrored item exactly where the
    mirrored images show them; E stays essential_from_pose(T) of the mirrored T."""
    root = make_dataset(tmp_path, cache=True)
    plain = SnippetDataset(root, "train", 32, 96, augment=False, essential=True)
    ds = SnippetDataset(root, "train", 32, 96, augment=True, scale_max=1.0, flip=True, essential=True)
    a, b = plain[2], ds[_flipped_key(ds, True)]
    T = b["gt_T_src_tgt"].double()
    torch.testing.assert_close(b["E_ts"].double(), essential_from_pose(T), atol=1e-5, rtol=0)
    assert not torch.allclose(T, a["gt_T_src_tgt"].double())  # x-translation and yaw change sign
    torch.testing.assert_close(b["tgt_img"], a["tgt_img"].flip(-1))
    Ka, Kb = a["K"].double().numpy(), b["K"].double().numpy()
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.uniform(-3, 3, (40, 2)), rng.uniform(4, 20, (40, 1))], 1).T
    Xm = np.diag([-1.0, 1.0, 1.0]) @ X  # the same points in the mirrored world
    for s in range(2):
        Ta = a["gt_T_src_tgt"][s].double().numpy()
        pa = Ka @ (Ta[:3, :3] @ X + Ta[:3, 3:])
        pb = Kb @ (T[s, :3, :3].numpy() @ Xm + T[s, :3, 3:].numpy())
        pa, pb = pa[:2] / pa[2], pb[:2] / pb[2]
        np.testing.assert_allclose(pb[0], 95 - pa[0], atol=1e-9)  # u' = W - 1 - u
        np.testing.assert_allclose(pb[1], pa[1], atol=1e-9)
        qt, qs = np.linalg.inv(Kb) @ (Kb @ Xm), np.linalg.inv(Kb) @ np.vstack([pb, np.ones(40)])
        res = np.abs(np.sum(qs * (b["E_ts"][s].double().numpy() @ qt), 0))
        assert res.max() < 1e-5


def test_no_flip_keeps_the_crops_of_earlier_runs(tmp_path):
    root = make_dataset(tmp_path)
    a = SnippetDataset(root, "train", 32, 96, augment=True, flip=False, seed=5)
    b = SnippetDataset(root, "train", 32, 96, augment=True, flip=True, seed=5)
    compared = 0
    for key in [(i, e) for i in range(len(a)) for e in range(3)]:
        assert not bool(a[key]["flipped"])
        if not bool(b[key]["flipped"]):
            torch.testing.assert_close(a[key]["K"], b[key]["K"])  # the same crop as without flips
            compared += 1
    assert compared > 0


def test_essential_from_poses_where_there_is_no_cache(synth_root):
    """For a recording of a variant whose loss needs no E, E comes from the ground-truth poses
    where the scenes have no five-point cache, and the batch says so (E_source)."""
    from workbench.diagnostics import E_SOURCES
    from workbench.geometry import essential_from_pose

    ds = SnippetDataset(synth_root, "train", 32, 96, essential_from_poses=True)
    item = ds[2]
    assert E_SOURCES[int(item["E_source"])] == "ground-truth poses"
    assert bool(item["E_valid"].all())
    np.testing.assert_allclose(item["E_ts"], essential_from_pose(item["gt_T_src_tgt"]), atol=1e-5)
    plain = SnippetDataset(synth_root, "train", 32, 96)[2]
    assert E_SOURCES[int(plain["E_source"])] == "none" and not bool(plain["E_valid"].any())


def test_resize_nearest_keeps_labels_and_dtype():
    """The one nearest-neighbour resize: labels stay labels (no mixing), dtype kept, no copy
    when the size is right."""
    from workbench.data.resize import resize_nearest

    ids = np.zeros((4, 6), np.uint16)
    ids[:, 3:] = 40000  # above int16, below 2^24
    out = resize_nearest(ids, 8, 12)
    assert out.dtype == np.uint16 and set(np.unique(out)) == {0, 40000}
    assert (out[:, :6] == 0).all() and (out[:, 6:] == 40000).all()
    mask = np.eye(4, dtype=bool)
    assert resize_nearest(mask, 2, 2).dtype == bool and resize_nearest(mask, 4, 4) is mask
    assert resize_nearest(np.full((3, 3), 2.5), 6, 6).dtype == np.float64


def test_a_per_axis_scale_changes_the_aspect_ratio_and_one_scale_keeps_it():
    from workbench.data.dataset import draw_augmentation

    def aspects(per_axis: bool) -> list[float]:
        rng = np.random.default_rng(0)
        drawn = [draw_augmentation(rng, 128, 416, 1.15, flip=True, per_axis=per_axis) for _ in range(200)]
        return [(p.scaled_w / 416) / (p.scaled_h / 128) for p in drawn]

    one = aspects(False)
    assert max(abs(a - 1) for a in one) < 0.01  # rounding only
    both = aspects(True)
    assert np.std(both) > 0.03 and min(both) < 0.95 < 1.05 < max(both)  # about +-10%, as the reference's
