"""`selfsup-grasp reproduce PRESET --out DIR`: every table from nothing, step by step."""

from __future__ import annotations

import argparse

from selfsup_grasp.cli.common import Commands, add_out, add_pool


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


def add_commands(commands: Commands) -> None:
    p = commands.add("reproduce", cmd_reproduce, "every table from nothing: a preset's steps (campaigns, label sets, "
                     "trainings, tables, comparisons) in order, each cached by what it is made from")
    p.add_argument("preset", help="tiny (CI, minutes), small (this laptop, hours), paper, or a plan TOML")
    add_out(p)
    p.add_argument("--dry-run", action="store_true", help="print each step: done / stale / to do, and its time")
    add_pool(p, 2)
    p.add_argument("--quiet", action="store_true")
