"""NAME=PATH option values: one split (workbench.named_paths) and one error naming the option and
the value; `sfmwb app` refuses a bad one before it loads anything."""

from __future__ import annotations

from pathlib import Path

import pytest
from support.cli_faults import fails

from workbench.errors import WorkbenchError
from workbench.named_paths import split_named_path


def test_split_at_the_first_equals_sign():
    assert split_named_path("ours=runs/a/best.pt", "--model") == ("ours", Path("runs/a/best.pt"))
    # a path may hold '=' (a run folder named by its settings); a name cannot
    assert split_named_path("ours=runs/lr=1e-4/best.pt") == ("ours", Path("runs/lr=1e-4/best.pt"))


@pytest.mark.parametrize(
    "text, why",
    [
        ("runs/best.pt", "no '='"),
        ("=runs/best.pt", "the name before '=' is empty"),
        ("  =runs/best.pt", "the name before '=' is empty"),
        ("ours=", "the path after '=' is empty"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_option_and_the_value(text, why):
    with pytest.raises(WorkbenchError) as e:
        split_named_path(text, "--eval")
    assert str(e.value) == f"--eval {text!r}: expected NAME=PATH ({why})"
    with pytest.raises(WorkbenchError) as e:
        split_named_path(text)
    assert str(e.value) == f"{text!r}: expected NAME=PATH ({why})"


def test_app_refuses_a_model_without_a_name(capsys, tmp_path, synth_root):
    """Exit 2 and one line naming --model and the value; no prediction cache is started."""
    run = tmp_path / "run"
    run.mkdir()
    ckpt = run / "best.pt"
    ckpt.write_bytes(b"not read")
    line = fails(capsys, "app", "--data", synth_root, "--model", str(ckpt), needles=("--model", str(ckpt)))
    assert "NAME=PATH" in line
    assert sorted(p.name for p in run.iterdir()) == ["best.pt"]  # no app_cache/ beside it
