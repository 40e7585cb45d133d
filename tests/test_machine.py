"""The machine line that figures, records and CI name: the CPU with its generation."""

from __future__ import annotations

import platform
from pathlib import Path

import pytest

from workbench.machine import cpu_model, cpu_model_from_cpuinfo, machine_line

# two processors of one virtual machine, as the kernel writes them (abridged)
_X86 = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 26
model\t\t: 2
model name\t: AMD EPYC
stepping\t: 1

processor\t: 1
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 17
model name\t: AMD EPYC 9B14
"""

_ARM = """processor\t: 0
BogoMIPS\t: 50.00
CPU implementer\t: 0x41

Hardware\t: BCM2835
Model\t\t: Raspberry Pi 4 Model B Rev 1.4
"""


def test_an_x86_model_carries_its_family_and_model_numbers():
    # the first processor's block, not a mix of two
    assert cpu_model_from_cpuinfo(_X86) == "AMD EPYC (family 26, model 2)"


def test_a_text_without_family_numbers_gives_the_name_alone():
    assert cpu_model_from_cpuinfo("processor\t: 0\nmodel name\t: Some CPU\n") == "Some CPU"
    assert cpu_model_from_cpuinfo(_ARM) == "BCM2835"  # ARM names its SoC after the processor blocks


def test_a_text_that_names_no_model_gives_none():
    assert cpu_model_from_cpuinfo("") is None
    assert cpu_model_from_cpuinfo("processor\t: 0\nflags\t: fpu\n") is None


@pytest.mark.skipif(
    not Path("/proc/cpuinfo").is_file() or platform.machine() not in ("x86_64", "AMD64"),
    reason="an x86 Linux machine's /proc/cpuinfo",
)
def test_this_machine_is_named_with_its_generation():
    text = Path("/proc/cpuinfo").read_text(errors="replace")
    family = next(line.split(":")[1].strip() for line in text.splitlines() if line.startswith("cpu family"))
    assert f"(family {family}, model " in cpu_model()
    assert machine_line().startswith(f"machine: {cpu_model()}, ")
