"""The `selfsup-grasp` command line, in families: one module per family (campaigns, robot tests,
tables, benchmarks, reproduce), each declaring its parsers beside its handlers, then each
learner's command group.

Every command that produces results writes them under its `--out` folder (tables as
Markdown + CSV, pictures as PNG) and prints a short summary. Handlers are thin: the work is in
`pipeline/` (anything that runs the simulator) and `learners/`. A learner's own commands live in
its folder (`learners/<name>/commands.py`) and join through its plugin.
"""

from __future__ import annotations

import argparse
import pkgutil
import signal
import sys
from types import ModuleType

from threadpoolctl import threadpool_limits

from selfsup_grasp.cli.common import Commands
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.memory import keep_freed_memory
from selfsup_grasp.core.plugins import import_reference
from selfsup_grasp.data.trial_store import StoreError
from selfsup_grasp.learning.registry import learners
from selfsup_grasp.pipeline.workers import WorkerDied


def families() -> list[ModuleType]:
    """The command families, each with `add_commands`: every module of this package but `common`,
    then each learner's command module (`Learner.commands`), in the registry's order."""
    ours = [import_reference(f"{__name__}.{m.name}") for m in pkgutil.iter_modules(__path__)
            if m.name not in ("common", "__main__")]
    return ours + [import_reference(learner.commands) for learner in learners().values() if learner.commands]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selfsup-grasp", description="Self-supervised grasp learning in PyBullet: "
                                     "campaigns, learners, robot tests, tables, benchmarks.")
    commands = Commands(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    for family in families():
        family.add_commands(commands)
    return parser


def _terminated(signum: int, frame: object) -> None:
    """SIGTERM ends a job as Ctrl-C does: the pool's workers stopped, the last whole scene stored."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminated)
    keep_freed_memory()
    # NumPy's BLAS on one thread: its calls here are small (a camera transform of every pixel,
    # N x 3 by 3 x 3 products), and its idle threads spin on after each call, taking both cores
    # from the torch pass that follows (an S4G pass after `view_cloud`: 39-107 ms against 12).
    threadpool_limits(1, user_api="blas")
    try:
        if getattr(args, "portable", False):  # before any handler loads torch
            from selfsup_grasp.learning import devices

            devices.portable()
        if getattr(args, "device", None):
            from selfsup_grasp.learning import devices

            devices.use(args.device)
        return args.func(args)
    except (ConfigError, StoreError, FileNotFoundError) as exc:
        print(f"selfsup-grasp: error: {exc}", file=sys.stderr)
        return 2
    except WorkerDied as exc:  # every other task's result is stored: a rerun resumes and retries these
        print(f"selfsup-grasp: error: {exc}. Everything else is stored; the same command resumes and "
              f"tries them again", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("selfsup-grasp: interrupted", file=sys.stderr)
        return 130
