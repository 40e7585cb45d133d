"""Run every benchmark in this folder, one after the other, each in its own process.

    .venv/bin/python benchmarks/run_all.py            # all of them
    .venv/bin/python benchmarks/run_all.py train_step  # those whose name contains a word

Each benchmark prints its own command line and its medians; this script adds nothing but the
sequence and the exit status of each, so the numbers are the scripts' own. `learning.py` (about an
hour of training) runs only when named: `run_all.py learning`.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LONG = {"learning"}  # run only when asked for by name


def main(argv: list[str]) -> int:
    scripts = sorted(
        p
        for p in HERE.glob("*.py")
        if p.name not in ("run_all.py", "__init__.py") and not p.name.startswith("_")
    )
    if argv:
        scripts = [p for p in scripts if any(w in p.stem for w in argv)]
    else:
        scripts = [p for p in scripts if p.stem not in LONG]
    failed = []
    for script in scripts:
        print(f"\n=== {script.name} ===", flush=True)
        t0 = time.perf_counter()
        # each in its own process, run from the checkout
        rc = subprocess.call([sys.executable, "-m", f"{HERE.name}.{script.stem}"], cwd=HERE.parent)
        print(f"=== {script.name}: exit {rc}, {time.perf_counter() - t0:.0f} s ===", flush=True)
        if rc != 0:
            failed.append(script.name)
    if failed:
        print("failed: " + ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
