"""What the benchmarks say about the machine they ran on (figures are only comparable on one)."""

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else what :mod:`platform` knows) and its cores."""
    try:
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
    except OSError:
        names = []
    name = names[0] if names else (platform.processor() or "unknown CPU")
    return f"{name}, {os.cpu_count()} cores"


def steal_s() -> float | None:
    """CPU s all cores of this virtual machine have lost to the hypervisor since boot (``steal`` of
    ``/proc/stat``: time the vCPUs were ready but not run), or None where the kernel does not say."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except OSError:
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")
