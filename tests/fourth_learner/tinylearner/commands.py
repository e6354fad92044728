"""The tiny learner's command group: `selfsup-grasp tiny collect` and `tiny train`."""

from __future__ import annotations

import argparse
from pathlib import Path

from selfsup_grasp.cli.common import Commands, add_out, add_pool, pool_of, positive


def cmd_collect(args: argparse.Namespace) -> int:
    from tinylearner.jobs import TinyData, collect

    print(f"tiny collect: {collect(TinyData(scenes=args.scenes), Path(args.out), pool_of(args, args.workers))} tries")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from tinylearner.policy import train

    print(f"tiny train: {train(Path(args.data), Path(args.out))}")
    return 0


def add_commands(commands: Commands) -> None:
    tiny = commands.group("tiny", "the tiny learner: its tries and its one-number model")
    p = tiny.add("collect", cmd_collect, "tries at a few angles on settled scenes (resumes)")
    add_out(p)
    p.add_argument("--scenes", type=positive, default=2)
    add_pool(p, 1)
    p = tiny.add("train", cmd_train, "the mean angle of the tries that lifted")
    p.add_argument("--data", required=True)
    add_out(p)
