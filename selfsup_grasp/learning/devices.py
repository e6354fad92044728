"""Where the learners' nets run: a CUDA device where one is present, else the CPU.

One choice per process tree: the CLI's `--device auto|cpu|cuda` (auto the default) is kept in
the environment (`SELFSUP_GRASP_DEVICE`), so the workers a job spawns decide on the same
device. On the CPU nothing moves and every result stays what it was; the paper presets are
meant for a GPU. Training and inference move their nets and batches with `current()`.
"""

from __future__ import annotations

import os
from typing import Any

from selfsup_grasp.core.config import ConfigError

DEVICE_ENV = "SELFSUP_GRASP_DEVICE"
CHOICES = ("auto", "cpu", "cuda")


def resolve(name: str) -> Any:
    """The torch device a choice names; 'cuda' where none is present is a clear error."""
    import torch

    if name not in CHOICES:
        raise ConfigError(f"device {name!r} is not one of {', '.join(CHOICES)}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device here (torch.cuda.is_available() is False); "
                          "use --device cpu or auto")
    if name == "cuda":  # deterministic cuBLAS, as torch.use_deterministic_algorithms asks
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    return torch.device(name)


def use(name: str) -> Any:
    """Choose the device for this process and every worker it starts; returns it."""
    device = resolve(name)
    os.environ[DEVICE_ENV] = name
    return device


def current() -> Any:
    """This process's device (the environment's choice, 'auto' where none was made)."""
    return resolve(os.environ.get(DEVICE_ENV, "auto"))


def to(value: Any, device: Any) -> Any:
    """Tensors, and the dicts and lists that hold them, on `device` (anything else as it is)."""
    if hasattr(value, "to") and hasattr(value, "device"):
        return value.to(device)
    if isinstance(value, dict):
        return {k: to(v, device) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to(v, device) for v in value)
    return value


PORTABLE_ENV = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE"}
"""One kernel path on any x86 processor: ATen's baseline kernels (no AVX2 / AVX-512 variants)
and MKL's conditional-reproducibility path; with oneDNN off (`portable`)."""


def portable() -> None:
    """Train on the one kernel path every x86 processor takes, so that a run gives the same
    weights on another machine (at ~1.3x the time on this one; `bench s4g --train`). The
    environment is set where torch has not loaded yet (the CLI calls this on `--portable`);
    a torch already loaded on another path is a clear error."""
    import sys

    if "torch" not in sys.modules:
        os.environ.update(PORTABLE_ENV)
    import torch

    if torch.backends.cpu.get_cpu_capability() != "DEFAULT" or os.environ.get("MKL_CBWR") != "COMPATIBLE":
        raise ConfigError("portable training needs torch loaded with ATEN_CPU_CAPABILITY=default and "
                          "MKL_CBWR=COMPATIBLE: run it as a command of its own with --portable, or set both before "
                          "Python starts")
    torch.backends.mkldnn.enabled = False
