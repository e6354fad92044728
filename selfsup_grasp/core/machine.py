"""Where a figure was made: the processor (step times and decision times depend on it) and the
commit of the code that made it."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def code_commit() -> str:
    """The git commit the package runs from ('+' where its tree has changes), or '-' outside a
    checkout (an installed wheel)."""
    here = Path(__file__).resolve().parents[2]  # the checkout above the package
    try:
        commit = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "-"
    return (commit + ("+" if dirty else "")) if commit else "-"


def machine() -> str:
    """The processor and its cores, as the step times depend on them."""
    import platform

    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        lines = cpuinfo.read_text().splitlines()
        names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
        flags = next((line.split(":", 1)[1].split() for line in lines if line.startswith("flags")), [])
        model = (names[0] if names else model) + (" with AVX-512" if "avx512f" in flags else "")
    return f"{model}, {os.cpu_count()} cores"
