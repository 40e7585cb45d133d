"""Write the reference arrays of the default synthetic world that tests/test_synth_motions.py
compares against with tolerances (tests/data/default_world_5190035.npz).

The reference is the world of SynthConfig(scenes=2, frames=5, height=32, width=96, seed=0) as the
code of commit 5190035 (before the motion mix existed) generated it. Its bytes depend on the CPU
(the raycaster's vectorised paths round differently on Intel and AMD), so the test compares what
the files mean (images, depth, motion ids, flow, poses, K, the file list) within tolerances, not
their bytes.

    .venv/bin/python scripts/default_world_reference.py [--code DIR]

--code DIR: a checkout of that commit (`git archive 5190035 | tar -x -C DIR`) to generate with;
without it the current code generates (the test says that it must agree within tolerances).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from workbench.data.synth.world_reference import arrays_of_world, save_reference

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "default_world_5190035.npz"
GENERATE = (  # run with the checkout to generate with on PYTHONPATH
    "import sys;"
    "from workbench.data.synth import SynthConfig, generate;"
    "generate(sys.argv[1], SynthConfig(scenes=2, frames=5, height=32, width=96, seed=0))"
)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--code", default=str(ROOT), help="the checkout whose synth generates the world")
    p.add_argument("--out", default=str(OUT))
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        world = Path(tmp) / "w"
        env = {**os.environ, "PYTHONPATH": str(Path(args.code).resolve())}
        subprocess.run([sys.executable, "-c", GENERATE, str(world)], check=True, cwd=tmp, env=env)
        save_reference(Path(args.out), arrays_of_world(world))
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
