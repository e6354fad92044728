"""The S4G learner's commands (`selfsup-grasp s4g ...`): label sets, their stats, pictures and
consistency, training, held-out and offline evaluation, analytic vs physical labels; and its
benchmark."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

from selfsup_grasp.cli.common import (
    BENCH,
    Commands,
    add_device,
    add_out,
    add_policies,
    add_pool,
    add_portable,
    add_quiet,
    add_scene,
    add_seed,
    add_workers,
    non_negative,
    overrides,
    pool_of,
    positive,
)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.s4g.settings import HEADS, PRECISIONS, TARGETS


def cmd_s4g_labels(args: argparse.Namespace) -> int:
    """Label (or resume) an S4G label set: analytic grasps from the complete scene, on the view."""
    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, label_stats, run_labels

    config = LabelSetSpec.load(args.config)
    config = replace(config, **overrides(args, "scenes", "seed"))
    run = run_labels(config, args.out, progress=not args.quiet, pool=pool_of(args, args.workers))
    print(f"{run.added} scenes labelled in {run.seconds:.1f} s ({60 * run.added / max(run.seconds, 1e-9):.1f} "
          f"scenes/min, {run.view_points / max(run.seconds, 1e-9):.0f} labelled points/s, {args.workers} workers); "
          f"{run.total} of {config.scenes} stored in {args.out}")
    for name, value in label_stats(args.out, args.out):
        print(f"  {name}: {value}")
    return 0


def cmd_s4g_stats(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.s4g.jobs.label_sets import label_stats, reject_counts

    for name, value in label_stats(args.labels, args.out):
        print(f"{name}: {value}")
    counts = reject_counts(args.labels)
    print("kept candidate frames by verdict: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


def cmd_s4g_picture(args: argparse.Namespace) -> int:
    """The complete and the view cloud of a labelled scene, feasible grasps drawn by score."""
    from selfsup_grasp.learners.s4g.label_store import LabelStore
    from selfsup_grasp.learners.s4g.pictures import label_picture

    with LabelStore.open(args.labels, readonly=True) as store:
        path = label_picture(store.scene(args.scene), args.out)
    print(f"written: {path}")
    return 0


def cmd_s4g_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.s4g.train import S4GTrainConfig, train

    config = S4GTrainConfig(labels=tuple(args.labels), out=args.out, val=args.val, preset=args.preset,
                            head=args.head, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                            step_epochs=args.step_epochs, seed=args.seed, augment=not args.no_augment,
                            scenes=args.scenes, threads=args.threads, choices=args.choices,
                            precision=args.precision, portable=args.portable)
    final = train(config, progress=not args.quiet, keep_epochs=tuple(args.keep_epochs))
    print(f"model: {args.out}/model.pt, log: {args.out}/log.csv, curve: {args.out}/curve.png")
    print(json.dumps(final))
    return 0


def cmd_s4g_evaluate(args: argparse.Namespace) -> int:
    """Per-point score accuracy and rotation / translation errors on a held-out label set."""
    import torch

    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.learners.s4g.data import load_clouds
    from selfsup_grasp.learners.s4g.train import evaluate, load_model

    torch.set_num_threads(2)
    net, meta = load_model(args.model)
    clouds = load_clouds([args.labels], net.preset.name)
    if meta["label_identity"].get("labels") != clouds.label_identity.get("labels"):
        raise ConfigError(f"{args.labels}: labels made with another labeller config than {args.model} was trained on")
    metrics = evaluate(net, clouds)
    rows = [(k.replace("_", " "), f"{v:.4g}") for k, v in metrics.items()]
    if args.out:
        write_table(args.out, "s4g_heldout", ["metric", "value"], rows,
                    title=f"S4G net {args.model} on {args.labels} ({len(clouds)} scenes)")
    print("\n".join(f"{k}: {v}" for k, v in rows))
    return 0


def cmd_s4g_offline(args: argparse.Namespace) -> int:
    """Judge S4G policies' top grasps on held-out label sets with the labeller: no physics."""
    import torch

    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.learners.s4g.offline import top_grasp_feasibility
    from selfsup_grasp.policies.registry import make_policy

    torch.set_num_threads(2)
    rows = []
    for spec in args.policy:
        policy = make_policy(spec)
        for folder in args.labels:
            r = top_grasp_feasibility(policy, folder, args.top, args.scenes)
            rows.append((spec, folder, str(r.scenes), str(r.top), str(r.first), str(r.empty),
                         ", ".join(f"{k} {v}" for k, v in r.rejects.items() if v)))
    header = ["policy", "label set", "scenes", f"top-{args.top} feasible", "first feasible", "no grasp",
              "infeasible because"]
    if args.out:
        write_table(args.out, "s4g_offline", header, rows,
                    title=f"Analytic feasibility of S4G policies' top-{args.top} grasps on held-out scenes")
    print("| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    print("\n".join("| " + " | ".join(r) + " |" for r in rows))
    return 0


def cmd_s4g_consistency(args: argparse.Namespace) -> int:
    """How much of a label is the pair sampler's: relabel scenes with another sampler seed."""
    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, label_consistency

    config = LabelSetSpec.load(args.config)
    overrides = {k: v for k, v in (("target", args.target), ("max_pairs", args.max_pairs), ("choices", args.choices))
                 if v}
    if overrides:
        labels = replace(config.labels, **overrides)
        config = replace(config, labels=labels)
    config = replace(config, seed=args.seed)
    for name, value in label_consistency(config, args.scenes, progress=not args.quiet,
                                         pool=pool_of(args, args.workers)).items():
        print(f"{name}: {value:.4g}" if isinstance(value, float) else f"{name}: {value}")
    return 0


def cmd_s4g_calibrate(args: argparse.Namespace) -> int:
    """The labeller's rule sets against physics on uniformly sampled frames of settled scenes."""
    from selfsup_grasp.learners.s4g.jobs.calibration import CalibrationConfig, calibration_tables, run_calibration
    from selfsup_grasp.learners.s4g.labels import LabelSettings

    names = ["executor (default)", "executor, no normal test", "s4g (released)"]
    rules = (LabelSettings(), LabelSettings(normal_cone=0), LabelSettings(rules="s4g"))
    config = CalibrationConfig(scene=args.scene, seed=args.seed, per_scene=args.per_scene, rules=rules,
                               policy=args.policy)
    rows = run_calibration(config, args.scenes, pool_of(args, args.workers or 2), progress=not args.quiet)
    what = f"the grasps {args.policy} keeps" if args.policy else "uniformly sampled frames"
    md = calibration_tables(rows, names, args.out, f"The S4G labeller against physics: {len(rows)} of {what} on "
                                                   f"{args.scenes} scenes of {args.scene} (seed {args.seed})")
    print(md.read_text())
    return 0


def cmd_s4g_agreement(args: argparse.Namespace) -> int:
    """Analytic labels against the gripper's own: execute stored candidate frames in physics."""
    from selfsup_grasp.learners.s4g.jobs.agreement import agreement_tables, run_agreement

    agreement = run_agreement(args.labels, args.attempts, args.per_scene, args.seed, progress=not args.quiet)
    md = agreement_tables(agreement, args.out, f"Analytic S4G labels vs the gripper's sensing: {len(agreement.rows)} "
                                               f"grasps from {args.labels}")
    print(md.read_text())
    return 0


def cmd_s4g_tolerance(args: argparse.Namespace) -> int:
    """How far a grasp centre may miss: labeller-feasible frames executed shifted along each axis."""
    from selfsup_grasp.learners.s4g.jobs.agreement import run_tolerance, tolerance_tables

    rows = run_tolerance(args.labels, args.frames, tuple(args.shifts), args.per_scene, args.seed, args.min_score,
                         progress=not args.quiet)
    frames = sum(r.axis == "none" for r in rows)
    md = tolerance_tables(rows, args.out, f"The executor's tolerance: {frames} labeller-feasible frames of "
                                          f"{args.labels} (score > {args.min_score:.2f}), each executed with its "
                                          f"TCP shifted along its own axes")
    print(md.read_text())
    return 0


def cmd_s4g_stage(args: argparse.Namespace) -> int:
    """Stage 0 on analytic labels, then stages of physical trials chosen by the net, and the
    physical-only contrast (resumable step by step)."""
    from selfsup_grasp.learners.s4g.jobs.stages import S4GStagesSpec, run_s4g_stages, stage_report

    spec = S4GStagesSpec.load(args.config)
    spec = replace(spec, **{name: value for name in ("labels", "stage0", "val")
                            if (value := getattr(args, name)) is not None})
    stages = run_s4g_stages(spec, args.out, progress=not args.quiet, pool=pool_of(args, args.workers))
    for stage in stages:
        print(f"{stage.name}: model {stage.model}" + (f", trials {stage.campaign}" if stage.campaign else "")
              + f" ({stage.analytic_scenes} analytic scenes, {stage.attempts} physical attempts)")
    for path in stage_report(spec, stages, args.out):
        print(f"written: {path}")
    return 0


def cmd_bench_s4g(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.s4g.jobs.bench import bench_s4g

    for line in bench_s4g(args.config, args.scenes, args.workers, args.model, args.decisions, args.train,
                          args.steps):
        print(line)
    return 0


def add_commands(commands: Commands) -> None:
    s4g = commands.group("s4g", "the S4G learner: labels, training, evaluation, analytic vs physical")
    p = s4g.add("labels", cmd_s4g_labels,
                "label or resume an S4G label set (scenes/s, ETA), then its stats")
    p.add_argument("config", help="label-set TOML (experiments/s4g/...)")
    p.add_argument("--out", required=True, help="label-set folder; an existing one is resumed")
    p.add_argument("--scenes", type=positive)
    add_pool(p, 2)
    add_seed(p, None, help="override the label set's seed")
    add_quiet(p)

    p = s4g.add("stats", cmd_s4g_stats,
                "what a label set holds: points, positives, graspable objects")
    p.add_argument("labels")
    p.add_argument("--out", help="also write label_stats.md/.csv here")

    p = s4g.add("picture", cmd_s4g_picture,
                "a labelled scene: complete and view cloud, grasps coloured by score")
    p.add_argument("labels")
    p.add_argument("--scene", type=non_negative, default=0)
    p.add_argument("--out", required=True, help="PNG file")

    p = s4g.add("train", cmd_s4g_train,
                "train S4G's PointNet++ on label sets (resumes)")
    add_device(p)
    add_portable(p)
    p.add_argument("--labels", nargs="+", required=True)
    p.add_argument("--val", help="held-out label set measured every epoch")
    add_out(p)
    p.add_argument("--preset", choices=["small", "small-normals", "paper"], default="small")
    p.add_argument("--head", choices=list(HEADS), default="free",
                   help="free: the TCP offset regressed in the table's frame (default); anchored: the grasp "
                        "centre from the point, in the grasp's frame (issue 47)")
    p.add_argument("--precision", choices=list(PRECISIONS), default="float32",
                   help="bfloat16: the net's layers in bfloat16 while training (weights, heads and loss float32)")
    p.add_argument("--epochs", type=positive, default=80)
    p.add_argument("--batch-size", type=positive, default=2)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--step-epochs", type=positive, default=25)
    p.add_argument("--scenes", type=positive, help="train on the first this many scenes of each label set")
    p.add_argument("--threads", type=positive, default=2, help="torch threads (default %(default)s; 1 for two runs "
                                                                 "side by side on 2 cores)")
    p.add_argument("--choices", type=positive, help="learn from each point's first this many frames (1: the target "
                                                    "alone); default: all the label set keeps")
    add_seed(p)
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--keep-epochs", type=positive, nargs="*", default=[], help="also keep these epochs' models")
    add_quiet(p)

    p = s4g.add("evaluate", cmd_s4g_evaluate,
                "an S4G model on a held-out label set")
    add_device(p)
    p.add_argument("model")
    p.add_argument("--labels", required=True)
    add_seed(p)
    p.add_argument("--out")

    p = s4g.add("offline", cmd_s4g_offline,
                "S4G policies' top grasps judged by the labeller on held-out label sets")
    add_policies(p)
    p.add_argument("--labels", nargs="+", required=True, help="held-out label-set folders")
    p.add_argument("--top", type=positive, default=10)
    p.add_argument("--scenes", type=positive, help="the first this many scenes of each set")
    p.add_argument("--out")

    p = s4g.add("consistency", cmd_s4g_consistency,
                "labels under a reseeded pair sampler: flipped points, moved frames")
    p.add_argument("config", help="label-set TOML (its scene and labeller)")
    p.add_argument("--scenes", type=positive, default=20)
    p.add_argument("--seed", type=non_negative, default=777, help="scene seed (default %(default)s: not a label set's)")
    p.add_argument("--target", choices=list(TARGETS), help="override the label rule")
    p.add_argument("--max-pairs", type=positive, help="override the pairs kept per object")
    p.add_argument("--choices", type=positive, help="override the frames kept per point (the first seed's target "
                                                      "is then also compared with the nearest of the second's)")
    add_pool(p, 2)
    add_quiet(p)

    p = s4g.add("agreement", cmd_s4g_agreement,
                "execute analytic positives and negatives: analytic vs physical labels")
    p.add_argument("labels")
    p.add_argument("--attempts", type=positive, default=1000)
    p.add_argument("--per-scene", type=positive, default=8)
    add_seed(p)
    add_out(p)
    add_quiet(p)

    p = s4g.add("tolerance", cmd_s4g_tolerance,
                "execute feasible frames with the TCP shifted along each axis: success against shift")
    p.add_argument("labels")
    p.add_argument("--frames", type=positive, default=40, help="feasible frames to shift (default %(default)s)")
    p.add_argument("--shifts", type=float, nargs="+", default=[3, 6, 10, 15], help="shift sizes in mm, each "
                                                                                  "tried + and - (default %(default)s)")
    p.add_argument("--per-scene", type=positive, default=2)
    p.add_argument("--min-score", type=float, default=2 / 3, help="frames of a score above this (default: the top "
                                                                   "class, what a policy aims at; 0: any feasible)")
    add_seed(p)
    add_out(p)
    add_quiet(p)

    p = s4g.add("calibrate", cmd_s4g_calibrate,
                "execute uniformly sampled frames: each rule set's precision, recall and AUC against physics")
    add_scene(p, "random_test5")
    p.add_argument("--scenes", type=positive, default=40)
    p.add_argument("--per-scene", type=positive, default=20)
    p.add_argument("--policy", help="an S4G policy spec: execute the grasps it keeps instead of uniform frames")
    add_seed(p, 5000)
    add_out(p)
    add_pool(p, 2)
    add_quiet(p)

    p = s4g.add("stage", cmd_s4g_stage,
                "stages of physical self-supervision on top of analytic labels (resumes)")
    add_device(p)
    p.add_argument("config", help="stages TOML (experiments/s4g/stages_small.toml)")
    p.add_argument("--labels", help="the analytic label-set folder, in place of the file's")
    p.add_argument("--stage0", help="a trained S4G model.pt for stage 0, in place of the file's")
    p.add_argument("--val", help="the held-out label-set folder, in place of the file's")
    add_out(p)
    add_pool(p, 2)
    add_quiet(p)

    p = commands.group("bench", BENCH).add("s4g", cmd_bench_s4g,
                                           "S4G label generation (scenes/min, points/s) and decision time, split")
    add_device(p)
    p.add_argument("--config", default="s4g/labels_small", help="label-set TOML (default %(default)s)")
    p.add_argument("--scenes", type=non_negative, default=20, help="label-set scenes to time (0: none)")
    add_workers(p, 2)
    p.add_argument("--model", help="an S4G model.pt: also time its decisions")
    p.add_argument("--decisions", type=positive, default=20)
    p.add_argument("--train", metavar="LABELS", help="a label-set folder: also time training steps at each precision")
    p.add_argument("--steps", type=positive, default=60, help="training steps a round (default %(default)s)")
