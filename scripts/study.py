"""`scripts/study.py run|status|report STUDY ...`: the same as `sfmwb study run|status|report STUDY
...` (workbench.commands.study; the study format: the docstring of workbench.study), kept for the
command lines written with it.

    python scripts/study.py run docs/results/kitchen --work WORK/kitchen --budget-min 100
    python scripts/study.py report docs/results/kitchen
"""

from __future__ import annotations

import sys

from workbench.cli import main as sfmwb


def main(argv: list[str]) -> int:
    return sfmwb(["study", *argv])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
