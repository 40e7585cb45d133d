"""One of this project's sequence-folder datasets in SfmLearner-Pytorch's layout, for its own
train.py (the study's reference runs; `scripts/export_sfmlearner_pytorch.py` is its command line).

SfmLearner-Pytorch's `datasets/sequence_folders.py` reads, after its data preparation:

    OUT/train.txt, OUT/val.txt    scene folder names, one a line
    OUT/<scene>/*.jpg             the frames (only .jpg is globbed), sorted by name
    OUT/<scene>/cam.txt           the 3x3 K (np.genfromtxt)

:func:`export` writes exactly that from DATA (read through workbench.data.folders: list_scenes /
SceneData): every frame of every scene named in DATA's train.txt and val.txt, re-encoded as JPEG
under its own stem (000000.jpg ...), at the size it has on disk (SfmLearner-Pytorch's train.py
trains at the size of its files; resize beforehand with `sfmwb prepare` if needed), and the
scene's K unchanged. Poses and the ground-truth subfolders (depth/, motion/, flow/) are not
copied: score against DATA itself.

Every frame is checked (whole file, one size per scene) before anything is written, and OUT is
written into a temporary folder beside it that is renamed only when complete: a bad input or a
killed export leaves no OUT (and with `overwrite` the old OUT stays until the new one is whole).
"""

from __future__ import annotations

from pathlib import Path

from workbench.errors import WorkbenchError

__all__ = ["SPLITS", "export"]

SPLITS = ("train", "val")


def export(data: Path, out: Path, jpeg_quality: int = 95, overwrite: bool = False) -> dict[str, list[str]]:
    """Write `data` as SfmLearner-Pytorch sequence folders at `out`. -> {split: scene names}."""
    import cv2
    import numpy as np

    from workbench.atomic import atomic_directory
    from workbench.data.folders import check_scene_images, list_scenes, why_not_written

    data, out = Path(data), Path(out)
    if not 1 <= jpeg_quality <= 100:
        raise WorkbenchError(f"--jpeg-quality must be in 1..100, got {jpeg_quality}")
    if out.exists() and not overwrite:
        raise WorkbenchError(f"{out}: exists (pass --overwrite to replace it)")
    if out.resolve() == data.resolve() or data.resolve() in out.resolve().parents:
        raise WorkbenchError(f"{out}: is inside the input dataset {data}; export somewhere else")

    # Read and check everything first: nothing is written for a dataset with a bad file.
    splits = {split: list_scenes(data, split) for split in SPLITS}
    scenes = {}
    for split in SPLITS:
        for sc in splits[split]:
            if sc.name in scenes:
                continue
            if not sc.image_paths:
                raise WorkbenchError(f"{sc.path}: scene has no frames (.png/.jpg)")
            check_scene_images(sc)
            scenes[sc.name] = sc

    with atomic_directory(out, overwrite=overwrite) as tmp:
        for name, sc in scenes.items():
            dest = tmp / name
            dest.mkdir()
            np.savetxt(dest / "cam.txt", sc.K, fmt="%.17g")
            for i in range(len(sc)):
                bgr = cv2.cvtColor(sc.read_image(i), cv2.COLOR_RGB2BGR)
                path = dest / f"{sc.frame_stem(i)}.jpg"
                if not cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]):
                    raise WorkbenchError(f"{out / name / path.name}: cannot write{why_not_written(tmp)}")
        for split in SPLITS:
            (tmp / f"{split}.txt").write_text("".join(f"{sc.name}\n" for sc in splits[split]))
    return {split: [sc.name for sc in splits[split]] for split in SPLITS}
