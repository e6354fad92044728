"""Campaigns and the world they run in: the demo, collect / stats / export, label noise, a
picture of random grasps."""

from __future__ import annotations

import argparse
import json
import sqlite3
import time
from dataclasses import replace
from pathlib import Path

from selfsup_grasp.cli.common import (
    Commands,
    add_out,
    add_pool,
    add_quiet,
    add_scene,
    add_seed,
    check_policy,
    overrides,
    pool_of,
    positive,
)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.evaluation.campaign_report import campaign_stats, stats_rows, write_report
from selfsup_grasp.evaluation.tables import markdown_table, write_table
from selfsup_grasp.sim.grasp import PROTOCOLS
from selfsup_grasp.sim.scene import SceneSpec


def load_campaign(args: argparse.Namespace):
    """The campaign file with the command line's overrides, a clear error for a bad value."""
    from selfsup_grasp.pipeline.campaign import CampaignSpec

    campaign = CampaignSpec.load(args.config)
    try:
        return replace(campaign, **overrides(args, "trials", "seed"))
    except ValueError as exc:
        raise ConfigError(f"{args.config}: {exc}") from None


def collect(campaign, out: Path, pool, progress: bool) -> None:
    """Run (or resume) a campaign into `out` on `pool`, write its report and print a summary."""
    from selfsup_grasp.pipeline.campaign import run_campaign

    run = run_campaign(campaign, out, progress=progress, pool=pool)
    with TrialStore.open(out / DB_NAME, readonly=True) as store:
        stats = write_report(store, out)
    print(f"{campaign.name}: +{run.added} trials in {run.seconds:.1f} s "
          f"({run.added / run.seconds if run.seconds else 0:.1f}/s), {run.total} in {out}")
    print(markdown_table(["figure", "value"], stats_rows(stats)[:6]))
    print(f"report: {out}/summary.md, roi_scene_*.png, contact_sheet.png")


def picture(scene: str, seed: int, attempts: int, out: str | Path) -> None:
    from selfsup_grasp.pipeline.label_noise import random_grasps_picture

    path, tried, wins = random_grasps_picture(SceneSpec.load(scene), seed, attempts, out)
    print(f"{path}: {tried} grasps drawn, {wins} succeeded (green), {tried - wins} failed (red)")


def cmd_demo(args: argparse.Namespace) -> int:
    """The quick start: the demo campaign end to end, and a picture of grasps."""
    out = Path(args.out)
    start = time.perf_counter()
    collect(load_campaign(args), out / "campaign", pool_of(args, args.workers), progress=True)
    picture("random_train5", 0, 12, out / "grasps.png")
    print(f"demo done in {time.perf_counter() - start:.0f} s: see {out}/")
    return 0


def cmd_collect(args: argparse.Namespace) -> int:
    """Run (or resume) a collection campaign into --out, then write its report."""
    collect(load_campaign(args), Path(args.out), pool_of(args, args.workers), progress=not args.quiet)
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    with TrialStore.open(Path(args.dir) / DB_NAME, readonly=True) as store:
        stats = campaign_stats(store)
    print(json.dumps(stats, indent=2) if args.json else markdown_table(["figure", "value"], stats_rows(stats)))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    with TrialStore.open(Path(args.dir) / DB_NAME, readonly=True) as store:
        try:
            count = store.count(args.where)
        except sqlite3.Error as exc:
            raise ConfigError(f"--where {args.where!r}: not a valid filter on the trials table ({exc})") from None
        for path in filter(None, (args.csv, args.npz)):
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            written = (store.export_csv if path == args.csv else store.export_npz)(path, args.where)
            print(f"{written}: {count} trials")
    return 0


def cmd_labels(args: argparse.Namespace) -> int:
    """Label noise: random grasps at objects, gripper-sensed label against simulator truth; with
    --against, the same grasps by a second protocol from the same snapshots, paired."""
    from selfsup_grasp.pipeline.label_noise import compare_protocols, measure_label_noise

    scene, pool = SceneSpec.load(args.scene), pool_of(args, args.workers)
    if args.protocol:
        scene = replace(scene, physics=replace(scene.physics, protocol=args.protocol))
    if args.against:
        pairs = compare_protocols(scene, args.against, args.attempts, args.per_scene, args.seed, not args.quiet, pool,
                                  fresh_contacts=not args.warm_contacts)
        start = "contacts warm from the attempt before" if args.warm_contacts else "each from its snapshot alone"
        title = (f"Grasp protocols paired: {scene.name}, {pairs.noise[pairs.protocols[1]].attempts} random grasps, "
                 f"seed {args.seed}, each by '{pairs.protocols[0]}' and '{args.against}' ({start})")
        md, _ = write_table(args.out, "protocols", ["figure", *pairs.protocols], pairs.rows(), title=title)
        write_table(args.out, "protocol_differences", ["scene", "attempt", *(f"{n} kind" for n in pairs.protocols)],
                    pairs.differences)
        print(md.read_text())
        print(f"written: {md} (+ .csv, protocol_differences.md)")
        return 0
    noise = measure_label_noise(scene, args.attempts, args.per_scene, args.seed, not args.quiet, pool)
    title = f"Label noise: {scene.name}, {noise.attempts} random grasps, seed {args.seed}"
    md, _ = write_table(args.out, "label_noise", ["figure", "value"], noise.rows(), title=title)
    write_table(args.out, "label_noise_reasons", ["reason", "count"], noise.reasons.most_common())
    print(md.read_text())
    print(f"written: {md} (+ .csv, label_noise_reasons.md)")
    return 0


def cmd_picture(args: argparse.Namespace) -> int:
    """A head-camera image of one scene with random grasps drawn (green success, red failure);
    with --policy, each policy's first grasp on the same scene draws, side by side."""
    if not args.policy:
        picture(args.scene, args.seed, args.attempts, args.out)
        return 0
    from selfsup_grasp.pipeline.grasp_pictures import first_grasps_sheet

    policies = [check_policy(spec) for spec in args.policy]  # read once; a bad one is an error before any scene
    path = first_grasps_sheet(args.scene, policies, args.seed, args.scenes, args.out, pool_of(args, args.workers))
    print(f"{path}: the first grasp of {len(args.policy)} policies on {args.scenes} scenes")
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("demo", cmd_demo, "quick start: the demo campaign end to end, and a picture of grasps")
    p.add_argument("--config", default="demo", help="campaign TOML, or a shipped name (default %(default)s)")
    p.add_argument("--trials", type=positive, default=None)
    add_pool(p, 2)
    add_out(p, "runs/demo")

    p = commands.add("collect", cmd_collect, "run or resume a collection campaign")
    p.add_argument("config", help="campaign TOML (experiments/...)")
    add_out(p, help="campaign folder; an existing one is resumed")
    p.add_argument("--trials", type=positive)
    add_pool(p, 2)
    add_seed(p, None, help="override the campaign's seed")
    add_quiet(p)

    p = commands.add("stats", cmd_stats, "counts and rates of a campaign store")
    p.add_argument("dir")
    p.add_argument("--json", action="store_true")

    p = commands.add("export", cmd_export, "a campaign's trials as CSV and/or NumPy arrays")
    p.add_argument("dir")
    p.add_argument("--csv")
    p.add_argument("--npz")
    p.add_argument("--where", default="1", help="SQL filter on the trials table, e.g. 'valid = 1'")

    p = commands.add("label-noise", cmd_labels, "label noise: gripper-sensed labels against simulator truth")
    add_scene(p)
    add_seed(p)
    p.add_argument("--attempts", type=positive, default=1000)
    p.add_argument("--per-scene", type=positive, default=10, help="attempts per settled scene")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS), help="grasp protocol (default: the scene's)")
    p.add_argument("--against", choices=sorted(PROTOCOLS),
                   help="also run every grasp by this protocol from the same snapshot; the labels paired")
    p.add_argument("--warm-contacts", action="store_true",
                   help="with --against: each attempt starts from the contacts the one before it left, as a "
                        "campaign's do (the replay noise of the 2026-12-17 table), not from its snapshot alone")
    add_pool(p, 1)
    add_quiet(p)
    add_out(p, "runs/label_noise")
    commands.alias("labels", commands, "label-noise")

    p = commands.add("picture", cmd_picture, "a scene image with random grasps drawn on it")
    add_scene(p)
    add_seed(p)
    p.add_argument("--attempts", type=positive, default=12)
    p.add_argument("--out", default="runs/picture/grasps.png", help="PNG file (default %(default)s)")
    p.add_argument("--policy", action="append",
                   help="draw this policy's first grasp instead (repeatable: side by side)")
    p.add_argument("--scenes", type=positive, default=3, help="with --policy: scene draws, one row each")
    add_pool(p, 1)
