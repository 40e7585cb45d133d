"""The machine a figure or a test run comes from: CPU model, cores, OS, and the versions of the
libraries that decide the numbers. Benchmarks print it beside their figures (speed is
machine-specific), CI prints it at its start, and `python -m workbench.machine` shows it.

Light imports: each library is imported only to read its version, and one that is missing reads
"absent" rather than failing.
"""

from __future__ import annotations

import os
import platform
from functools import lru_cache
from importlib import metadata

__all__ = ["cpu_model", "cpu_model_from_cpuinfo", "describe_machine", "machine_line"]

# distribution names of the libraries whose versions a figure depends on
LIBRARIES = ("torch", "numpy", "opencv-python-headless", "open3d-cpu", "open3d", "rerun-sdk", "viser")


def cpu_model_from_cpuinfo(text: str) -> str | None:
    """The first processor's model in a /proc/cpuinfo text, with its x86 family and model numbers
    where it has them ('AMD EPYC (family 26, model 2)'): a virtual machine's plain 'AMD EPYC'
    names several generations, whose float rounding (and so a training's numbers) and speed
    differ. None where the text names no model."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:  # the first processor's value of each key (ARM puts "Hardware" after the blocks)
            fields.setdefault(key.strip().lower(), value.strip())
    name = fields.get("model name") or fields.get("hardware") or fields.get("cpu model")
    if not name:
        return None
    family, model = fields.get("cpu family"), fields.get("model")
    if family and model and model.isdigit():
        name = f"{name} (family {family}, model {model})"
    return name


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model (:func:`cpu_model_from_cpuinfo` of /proc/cpuinfo on Linux, else
    platform.processor())."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            name = cpu_model_from_cpuinfo(f.read())
        if name:
            return name
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _os_name() -> str:
    try:
        with open("/etc/os-release", encoding="utf-8") as f:
            for line in f:
                if line.startswith("PRETTY_NAME="):
                    return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    return f"{platform.system()} {platform.release()}"


def describe_machine() -> dict:
    """{'cpu', 'cores', 'os', 'python', 'libraries': {distribution: version or 'absent'}}."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            if name != "open3d":  # open3d-cpu and open3d are one library; show the one installed
                versions[name] = "absent"
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "os": _os_name(),
        "python": platform.python_version(),
        "libraries": versions,
    }


def machine_line() -> str:
    """One line: 'machine: AMD EPYC, 2 cores, Debian ...; torch 2.13.0+cpu, numpy ...'."""
    d = describe_machine()
    libs = ", ".join(f"{k} {v}" for k, v in d["libraries"].items())
    return f"machine: {d['cpu']}, {d['cores']} cores, {d['os']}, Python {d['python']}; {libs}"


if __name__ == "__main__":
    print(machine_line())
