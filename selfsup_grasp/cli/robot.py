"""Robot tests through the Policy seam: one grasp per scene (`grasp`), clutter removal, and the
side-by-side comparison of every method."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from selfsup_grasp.cli.common import (
    Commands,
    add_device,
    add_policies,
    add_pool,
    add_quiet,
    add_seed,
    check_policy,
    name_and_path,
    pool_of,
    positive,
)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.evaluation.tables import markdown_table


def cmd_grasp(args: argparse.Namespace) -> int:
    """One grasp per scene draw for each --policy, on the same seeds (paired)."""
    from selfsup_grasp.pipeline.robot_tests import GRASP_SUCCESS_HEADER, grasp_success

    policies = [check_policy(spec) for spec in args.policy]  # read once; a bad one is an error before any scene
    rows = grasp_success(policies, args.scene, args.trials, args.seed, out=args.out, progress=not args.quiet,
                         pool=pool_of(args, args.workers))
    print(markdown_table(GRASP_SUCCESS_HEADER, rows))
    return 0


def cmd_ceiling(args: argparse.Namespace) -> int:
    """What any planar grasp of this gripper lifts at the start of each round: the dense oracle
    sweep (points per object x 18 angles, replayed from the round's first scene, labelled by the
    gripper and checked against the truth), the ceiling of a table's declutter rate."""
    from selfsup_grasp.evaluation.stats import Rate
    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.pipeline.ceiling import oracle_bound

    if args.frames and not args.frames_from:
        raise ConfigError(f"--frames {args.frames} needs --frames-from (the learner's frames, e.g. s4g-frames)")
    tried = ([f"one of {args.tilted} tilted grasps"] * bool(args.tilted)
             + [f"one of {args.frames} candidate frames ({args.frames_from})"] * bool(args.frames))
    header = ["scene", "rounds (first scene of each)", "objects", "liftable by a planar grasp", "unliftable",
              "grasps replayed"] + [f"liftable by a planar or {' or '.join(tried)}"] * bool(tried)
    header += ["only a candidate frame lifts it"] * bool(args.frames)
    rows = []
    for scene in args.scene:
        bound = oracle_bound(scene, args.episodes, args.seed, args.points, progress=not args.quiet,
                             pool=pool_of(args, args.workers), tilted=args.tilted, frames=args.frames,
                             frames_from=args.frames_from)
        rows.append((scene, f"{args.episodes} from seed {args.seed}", bound.objects,
                     str(Rate(bound.liftable, bound.objects)), str(bound.unliftable), bound.attempts)
                    + ((str(Rate(bound.liftable_any_pose, bound.objects)),) if tried else ())
                    + ((bound.by_frames,) if args.frames else ()))
    title = (f"Ceiling: {args.points} points per object x 18 angles"
             + (f", then {args.tilted} tilted grasps (up to 60 deg)" if args.tilted else "")
             + (f", then up to {args.frames} candidate frames of {args.frames_from} (best score first)"
                if args.frames else "")
             + (" where none lifted it" if tried else "") + ", replayed from each round's start")
    print(markdown_table(header, rows))
    if args.out:
        write_table(args.out, "ceiling", header, rows, title=title)
    return 0


def cmd_clutter(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.robot_tests import (
        CLUTTER_HEADER,
        clutter_removal,
        clutter_rows,
        clutter_summary,
        episode_rule,
    )

    rule = episode_rule(args.scene, args.max_attempts, args.max_failures)
    policy = check_policy(args.policy)  # read once; a bad one is an error before any scene is simulated
    episodes = clutter_removal(policy, args.scene, args.runs, args.seed, rule, out=args.out,
                               progress=not args.quiet, pool=pool_of(args, args.workers))
    print(markdown_table(CLUTTER_HEADER, clutter_rows(episodes)))
    print(clutter_summary(episodes))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Every policy of a comparison file on the same scenes; the report (HTML, Markdown, CSV)."""
    from selfsup_grasp.pipeline.compare import CompareSpec, run_comparison

    spec = CompareSpec.load(args.config, args.variant)
    if args.path:
        spec = replace(spec, paths={**spec.paths, **dict(args.path)})
    run_comparison(spec, args.out, progress=not args.quiet, pool=pool_of(args, args.workers), timings=args.timings)
    print(Path(args.out, "comparison.md").read_text())
    print(f"report: {args.out}/report.html (+ comparison.md/.csv, taxonomy.md/.csv, bars.png, pictures/)")
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("grasp", cmd_grasp, "one grasp per scene for each policy, on the same seeds: success rates")
    add_device(p)
    add_policies(p)
    p.add_argument("--scene", action="append", required=True, help="scene TOML or name (repeatable)")
    p.add_argument("--trials", type=positive, default=50)
    add_seed(p, 5000)
    add_pool(p, 1)
    add_quiet(p)
    p.add_argument("--out", help="also write the table here")

    p = commands.add("ceiling", cmd_ceiling, "what any planar grasp lifts at the start of each round: the dense "
                     "oracle sweep, a table's ceiling")
    p.add_argument("--scene", action="append", required=True, help="scene TOML or name (repeatable)")
    p.add_argument("--episodes", type=positive, default=100, help="rounds (GIGA's tables: 5 seeds x 20)")
    add_seed(p, 9000)
    p.add_argument("--points", type=positive, default=8, help="points per object, each at the 18 angles")
    p.add_argument("--tilted", type=int, default=0, help="then this many tilted grasps per object none lifted "
                   "(approach up to 60 degrees from vertical): the SE(3) ceiling")
    p.add_argument("--frames", type=int, default=0, help="then up to this many of a learner's candidate frames "
                   "per object none lifted, best score first (with --frames-from)")
    p.add_argument("--frames-from", dest="frames_from", default="",
                   help="the privileged frames to sweep, e.g. s4g-frames (S4G's labeller on the complete scene)")
    add_pool(p, 2)
    add_quiet(p)
    p.add_argument("--out", help="also write ceiling.md/.csv here")

    p = commands.add("clutter", cmd_clutter, "clutter removal with a policy: attempts to clear the table")
    add_device(p)
    add_policies(p, many=False)
    p.add_argument("--scene", default="clutter_test10")
    p.add_argument("--runs", type=positive, default=5)
    add_seed(p, 7000)
    p.add_argument("--max-attempts", dest="max_attempts", type=positive, help="cap (default: the scene's)")
    p.add_argument("--max-failures", dest="max_failures", type=positive, help="end after K failures in a row")
    add_pool(p, 1)
    add_quiet(p)
    p.add_argument("--out", help="also write the episodes and pictures here")

    p = commands.add("compare", cmd_compare, "every policy of a comparison file on the same clutter; one HTML report")
    add_device(p)
    p.add_argument("config", help="comparison TOML (experiments/compare/...)")
    p.add_argument("--out", required=True, help="comparison folder; an existing one is resumed")
    p.add_argument("--path", action="append", type=name_and_path, metavar="NAME=PATH",
                   help="set a [paths] entry of the file (repeatable), e.g. cnn0=runs/cnn0/model.pt")
    p.add_argument("--variant", help="the file's [variants.NAME] table laid over it, e.g. tiny")
    p.add_argument("--timings", help="decision times from `bench policies --compare ... --out DIR` "
                                     "(DIR/decision_times.json): the table's time columns, one process, one at a time")
    add_pool(p, 1)
    add_quiet(p)
