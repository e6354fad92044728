"""The paper's tables: `selfsup-grasp ablate FILE`, every cell a cached, resumable run."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from selfsup_grasp.cli.common import Commands, add_out, add_pool, add_quiet, pool_of
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.evaluation.tables import markdown_table


def cmd_ablate(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.tables import AblationSpec, run_table

    specs = [AblationSpec.load(config, args.variant) for config in args.config]  # every file checked before any runs
    for folder, name in ((args.reuse_stage0, "stage-0 campaign"), (args.reuse_testset, "test set")):
        if folder and not Path(folder).is_dir():
            raise ConfigError(f"{name} to reuse {folder!r}: no such folder")
    command = "selfsup-grasp " + " ".join(sys.argv[1:])
    for spec in specs:
        if args.reuse_stage0:
            spec = replace(spec, stage0_dir=args.reuse_stage0)
        if args.reuse_testset:
            spec = replace(spec, testset_dir=args.reuse_testset)
        header, rows = run_table(spec, args.out, progress=not args.quiet, command=command,
                                 pool=pool_of(args, args.workers))
        print(markdown_table(header, rows))
        print(f"written: {args.out}/{spec.table}/table.md (+ .csv), report.md"
              + (", plot.png" if spec.table == "data_size" else ""))
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("ablate", cmd_ablate, "the paper's tables from their files in experiments/ablations/, in "
                     "order, sharing the cells under --out")
    p.add_argument("config", nargs="+", help="table files (experiments/ablations/...)")
    p.add_argument("--variant", help="one of the files' [variants.NAME] tables laid over them, e.g. tiny")
    add_out(p)
    p.add_argument("--reuse-stage0", dest="reuse_stage0", help="an existing stage-0 campaign folder")
    p.add_argument("--reuse-testset", dest="reuse_testset", help="an existing test-set folder")
    add_pool(p, 2)  # every job of the table: campaigns, label sets, robot-test episodes
    add_quiet(p)
