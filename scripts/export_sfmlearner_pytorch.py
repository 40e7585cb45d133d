"""Export one of this project's sequence-folder datasets for SfmLearner-Pytorch's own train.py:
the command line of workbench.study.reference_export (its docstring says what is written).

Errors are one line, `error: <file>: <what>`, exit status 2; a bad input or a killed export
leaves no OUT.

    python scripts/export_sfmlearner_pytorch.py WORK/study/data WORK/ref/data-w0
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.errors import WorkbenchError
from workbench.study.reference_export import export


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", help="sequence-folder dataset (train.txt, val.txt, scene folders)")
    p.add_argument("out", help="folder to create, in SfmLearner-Pytorch's layout")
    p.add_argument("--jpeg-quality", type=int, default=95, help="JPEG quality of the frames (default 95)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    args = p.parse_args(argv)
    try:
        names = export(Path(args.data), Path(args.out), args.jpeg_quality, args.overwrite)
    except WorkbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for split, scenes in names.items():
        print(f"{split}: {len(scenes)} scenes ({', '.join(scenes)})")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
