"""How this process's C heap treats large freed blocks: kept for reuse, not handed back."""

from __future__ import annotations

import ctypes
import ctypes.util

HEAP_BLOCKS_UP_TO = 128 << 20
"""Blocks up to this size (bytes) come from the heap instead of a fresh mapping of their own."""
KEEP_FREED_UP_TO = 512 << 20
"""Freed heap at the top, up to this size (bytes), stays with the process."""
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters


def keep_freed_memory() -> bool:
    """Let freed large blocks be reused. By default glibc gives each block over its mapping
    threshold (128 KB, rising to at most 32 MB as blocks are freed) a mapping of its own, unmaps
    it when freed and trims the heap's free top, so every pass of a net over 800 patches (10-20 MB
    activations) pays the page faults of its memory again; kept, the CNN's 800-patch pass takes
    about half the time (`bench policies`). It changes where memory comes from, never a number
    computed in it; the cost is a process that keeps the memory of its largest step. Returns
    False (and does nothing) where the C library has no `mallopt`."""
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, HEAP_BLOCKS_UP_TO)) and bool(mallopt(_M_TRIM_THRESHOLD, KEEP_FREED_UP_TO))


def resident_megabytes(root: int) -> dict[int, tuple[int, float]]:
    """Resident memory (MB) of process `root` and of every process below it, by pid, with its
    depth below `root` (a local pool's workers are 2: forked by the fork server, which is 1),
    from Linux's /proc; {} where /proc is not there or `root` is gone."""
    from pathlib import Path

    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError):  # a process that ended meanwhile
            continue
        children.setdefault(parent, []).append(int(stat.parent.name))
    depth, frontier = {root: 0}, [root]
    while frontier:
        pid = frontier.pop()
        for child in children.get(pid, []):
            depth[child] = depth[pid] + 1
            frontier.append(child)
    sizes = {}
    for pid in sorted(depth):
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        kb = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")), None)
        if kb is not None:
            sizes[pid] = (depth[pid], kb / 1024)
    return sizes


def open_files(pid: int) -> int:
    """How many file descriptors process `pid` holds (Linux's /proc; 0 where it is gone): a
    count that climbs over a long job is a file left open."""
    import os

    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return 0
