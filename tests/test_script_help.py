"""Every script and benchmark answers --help with its docstring's whole first paragraph: generated
from the folders, so a new script is checked without a test of its own."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# run_all.py runs the benchmarks (it has no --help of its own); study.py is `sfmwb study`
_NOT_ARGPARSE = {"benchmarks/run_all.py"}
_DELEGATES = {"scripts/study.py"}
SCRIPTS = sorted(
    str(p.relative_to(ROOT))
    for folder in ("scripts", "benchmarks")
    for p in (ROOT / folder).glob("*.py")
    if str(p.relative_to(ROOT)) not in _NOT_ARGPARSE
)


def _words(text: str) -> str:
    return " ".join(text.split())


def test_the_folders_hold_scripts():
    assert len(SCRIPTS) >= 15, SCRIPTS  # a wrong ROOT would check nothing


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_gives_the_first_paragraph_whole(script):
    proc = subprocess.run(
        [sys.executable, script, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage:"), proc.stdout[:200]
    if script in _DELEGATES:
        return
    doc = ast.get_docstring(ast.parse((ROOT / script).read_text(encoding="utf-8")))
    first = _words(doc.split("\n\n")[0])
    assert first in _words(proc.stdout), f"{script}: --help lacks its summary {first!r}"
    assert first.endswith((".", ")", ":")), f"{script}: its first paragraph stops mid-sentence: {first!r}"
