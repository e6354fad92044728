"""The GPD-style learners' commands (`selfsup-grasp gpd ...`): physical candidate labels and the
candidate classifiers."""

from __future__ import annotations

import argparse
from dataclasses import replace

from selfsup_grasp.cli.common import (
    Commands,
    add_device,
    add_out,
    add_pool,
    add_portable,
    add_quiet,
    add_seed,
    overrides,
    pool_of,
    positive,
)


def cmd_gpd_labels(args: argparse.Namespace) -> int:
    """Physical labels for candidate classifiers: sampled candidates executed in training scenes."""
    from selfsup_grasp.learners.gpd.jobs.candidate_labels import CandidateLabelSpec, run_candidate_labels

    config = replace(CandidateLabelSpec.load(args.config), **overrides(args, "scenes"))
    n = run_candidate_labels(config, args.out, progress=not args.quiet, pool=pool_of(args, args.workers))
    print(f"{n} labelled candidates in {args.out}")
    return 0


def cmd_gpd_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.gpd.train import CandidateTrainConfig, train

    config = CandidateTrainConfig(labels=args.labels, out=args.out, kind=args.kind, epochs=args.epochs, seed=args.seed,
                                  portable=args.portable)
    best = train(config, progress=not args.quiet)
    print(f"{args.kind}: best epoch {best['epoch']}: val balanced accuracy {best['val_balanced_accuracy']:.3f}; "
          f"model {args.out}/model.pt, log and curve beside it")
    return 0


def add_commands(commands: Commands) -> None:
    gpd = commands.group("gpd", "GPD- and PointNetGPD-style baselines: candidate labels, classifiers")
    p = gpd.add("labels", cmd_gpd_labels, "execute sampled candidates in training scenes: physical labels (resumes)")
    p.add_argument("config", help="candidate-label TOML (experiments/gpd/...)")
    add_out(p)
    p.add_argument("--scenes", type=positive)
    add_pool(p, 2)
    add_quiet(p)
    p = gpd.add("train", cmd_gpd_train, "train a candidate classifier: gpd3, gpd12 (images) or pointnet (points); "
                "resumes")
    add_device(p)
    add_portable(p)
    p.add_argument("--labels", required=True)
    p.add_argument("--kind", choices=["gpd3", "gpd12", "pointnet"], required=True)
    add_out(p)
    p.add_argument("--epochs", type=positive, default=30)
    add_seed(p)
    add_quiet(p)
