"""The paper's tables: `selfsup-grasp ablate FILE`, every cell a cached, resumable run."""

from __future__ import annotations

import argparse
import sys

from selfsup_grasp.cli.common import Commands, add_out, add_pool, add_quiet, name_and_path, pool_of
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.evaluation.tables import markdown_table


def cmd_ablate(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.tables import AblationSpec, run_table

    specs = [AblationSpec.load(config, args.variant, dict(args.set or [])) for config in args.config]
    for dotted, _ in args.set or []:
        if not any(dotted.partition(".")[0] in spec.sections for spec in specs):
            raise ConfigError(f"--set {dotted}: none of the table files given has a [{dotted.partition('.')[0]}] "
                              f"section")
    command = "selfsup-grasp " + " ".join(sys.argv[1:])
    for spec in specs:  # every file checked before any runs
        header, rows = run_table(spec, args.out, progress=not args.quiet, command=command,
                                 pool=pool_of(args, args.workers))
        print(markdown_table(header, rows))
        print(f"written: {args.out}/{spec.name or spec.table}/table.md (+ .csv), report.md")
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("ablate", cmd_ablate, "the paper's tables from their files in experiments/ablations/, in "
                     "order, sharing the cells under --out")
    p.add_argument("config", nargs="+", help="table files (experiments/ablations/...)")
    p.add_argument("--variant", help="one of the files' [variants.NAME] tables laid over them, e.g. tiny")
    add_out(p)
    p.add_argument("--set", action="append", type=name_and_path, metavar="SECTION.KEY=VALUE",
                   help="set a key of the files' sections (repeatable), e.g. cnn.stage0_dir=runs/stage0 to reuse "
                        "a stage-0 campaign you have")
    add_pool(p, 2)  # every job of the table: campaigns, label sets, robot-test episodes
    add_quiet(p)
