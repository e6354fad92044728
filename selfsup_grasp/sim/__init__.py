"""The PyBullet world: scenes, objects, the gripper, rendering, and the one grasp path.

PyBullet is imported here, once, with its C-level "pybullet build time" banner silenced: every
command (and every worker process) imports the simulator through this package, so none of
them prints it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_stdout(fds: tuple[int, ...] = (1,)) -> Iterator[None]:
    """Silence C-level writes to stdout (file descriptor 1; `fds` names others) for the
    duration, including what C buffers (flushed into the void before they come back)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
            yield
            ctypes.CDLL(None).fflush(None)
    finally:
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


with quiet_stdout((1, 2)):  # the banner is written to stderr
    import pybullet  # noqa: F401  (later imports reuse the module)

