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
