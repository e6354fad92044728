"""`selfsup-grasp reproduce PRESET --out DIR`: every table from nothing, step by step."""

from __future__ import annotations

import argparse

from selfsup_grasp.cli.common import Commands, add_out, add_pool
from selfsup_grasp.core.config import ConfigError


def cmd_reproduce(args: argparse.Namespace) -> int:
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.reproduce import Plan, Reproduction, StepFailed

    plan = Plan.load(args.preset)
    reproduction = Reproduction(plan, args.out, args.workers, args.backend)
    if args.dry_run:
        rows = reproduction.status()
        print(f"{plan.name}: {plan.summary}")
        print(markdown_table(["step", "status", "expected (min)", "command"],
                             [(s.name, state, f"{m:.1f}" if m is not None else "-", f"selfsup-grasp {s.run}")
                              for s, state, m in rows]))
        todo = [m for _, state, m in rows if state != "done"]
        known = [m for m in todo if m is not None]
        untimed = len(todo) - len(known)
        print(f"{len(todo)} of {len(rows)} steps to run: about {sum(known):.0f} min for the {len(known)} timed "
              f"before" + (f"; {untimed} never timed (a first run records each)" if untimed else ""))
        return 0
    try:
        ran = reproduction.run(progress=not args.quiet)
    except StepFailed as exc:
        print(f"selfsup-grasp: error: {exc}")
        return 1
    seconds = sum(s for _, what, s in ran if what == "ran")
    print(f"{plan.name}: {sum(what == 'ran' for _, what, _ in ran)} steps ran ({seconds / 60:.1f} min), "
          f"{sum(what == 'fresh' for _, what, _ in ran)} were fresh; index: {args.out}/index.md")
    return 0


def cmd_publish(args: argparse.Namespace) -> int:
    """A finished run's tables, plots and logs into the results folder; with --readme, the README's
    results table rewritten from the run's headline comparisons."""
    import os
    from pathlib import Path

    from selfsup_grasp.pipeline.publish import publish, readme_block, readme_with, results_index

    run, dest = Path(args.run), Path(args.dest)
    try:
        written = publish(run, dest)
        (dest.parent / "README.md").write_text(results_index(dest.parent))
        print(f"{len(written)} files of {run} into {dest}; the index: {dest.parent / 'README.md'}")
        if args.readme:
            readme = Path(args.readme)
            shown = os.path.relpath(dest, readme.resolve().parent)
            readme.write_text(readme_with(readme.read_text(), readme_block(dest, shown), str(readme)))
            print(f"{readme}: results table from {dest}")
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    return 0


def cmd_fingerprints(args: argparse.Namespace) -> int:
    """Every kind of result made from nothing and hashed (timings excluded): run it on the commit
    before a refactor (`--tree`) and after; equal prints, no result changed."""
    import json
    from pathlib import Path

    from selfsup_grasp.pipeline.fingerprints import fingerprints

    pool = ["--workers", str(args.workers)] + (["--backend", args.backend] if args.backend else [])
    prints = fingerprints(Path(args.work), pool, args.first, Path(args.tree).resolve() if args.tree else None)
    text = json.dumps(prints, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("reproduce", cmd_reproduce, "every table from nothing: a preset's steps (campaigns, label sets, "
                     "trainings, tables, comparisons) in order, each cached by what it is made from")
    p.add_argument("preset", help="tiny (CI, minutes), small (this laptop, hours), paper, or a plan TOML")
    add_out(p)
    p.add_argument("--dry-run", action="store_true", help="print each step: done / stale / to do, and its time")
    add_pool(p, 2)
    p.add_argument("--quiet", action="store_true")
    p = commands.add("publish", cmd_publish, "a finished reproduction's tables, plots and logs into a results "
                     "folder (stores and models stay), and the README's results table from it")
    p.add_argument("run", help="the reproduction's folder (reproduce --out)")
    p.add_argument("dest", help="the results folder it is copied to (emptied first)")
    p.add_argument("--readme", help="rewrite this README's results block from the run")
    p = commands.add("fingerprints", cmd_fingerprints, "every kind of result (campaigns, nets, test set, label sets, "
                     "a comparison) made from nothing and hashed: a refactor that keeps them changed no result")
    p.add_argument("work", help="an empty folder for the jobs")
    p.add_argument("--first", type=int, help="stop after the first N prints (1: the demo campaign's)")
    p.add_argument("--tree", help="run the jobs on this checkout's package (PYTHONPATH), hashed by this one")
    p.add_argument("--out", help="also write the prints here (JSON)")
    add_pool(p, 1)
