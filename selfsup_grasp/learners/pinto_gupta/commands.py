"""The Pinto-Gupta learner's commands: train, stage, pretrain, the test set, evaluate, the
paper's baselines, and its benchmark."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from selfsup_grasp.cli.common import (
    BENCH,
    Commands,
    add_device,
    add_out,
    add_pool,
    add_portable,
    add_quiet,
    add_seed,
    jsonable,
    non_negative,
    pool_of,
    positive,
)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import markdown_table, write_table
from selfsup_grasp.learners.pinto_gupta import streams


def _check_stores(folders) -> None:
    for folder in folders:
        if not (Path(folder) / DB_NAME).is_file():
            raise ConfigError(f"--data {folder}: no campaign store there ({DB_NAME})")


def cmd_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, train

    weights = tuple(args.weights) if args.weights else ()
    config = TrainConfig(data=tuple(args.data), out=args.out, data_weights=weights, preset=args.preset,
                         epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         augment=not args.no_augment, init_from=args.init_from, input=args.input, heads=args.heads,
                         portable=args.portable)
    _check_stores(config.data)
    if config.init_from and not Path(config.init_from).is_file():
        raise ConfigError(f"--init-from {config.init_from}: no such file")
    final = train(config, progress=not args.quiet)
    print(f"model: {args.out}/model.pt (best validation epoch), log: {args.out}/log.csv, curve: {args.out}/curve.png")
    print(json.dumps(final))
    return 0


def cmd_pretrain(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.pinto_gupta.pretrain import pretrain

    _check_stores(args.data)
    pretrain(args.data, args.out, preset=args.preset, epochs=args.epochs, seed=args.seed)
    print(f"pretrained: {args.out}/model.pt (use: selfsup-grasp train --init-from {args.out}/model.pt ...)")
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.pinto_gupta.jobs.stages import StagesSpec, run_stages

    spec = StagesSpec.load(args.config)
    if args.stage0:
        spec = replace(spec, stage0=args.stage0)
    if args.stage0_model:
        spec = replace(spec, stage0_model=args.stage0_model)
    summaries = run_stages(spec, args.out, progress=not args.quiet, pool=pool_of(args, args.workers))
    header = ["stage", "trials (valid)", "success (gripper-sensed)", "hard negatives", "val balanced acc", "model"]
    rows = [(s.stage, s.valid_trials or "-", str(Rate(s.successes, s.valid_trials)),
             s.hard_negatives if s.stage else "-", f"{s.val_balanced_accuracy:.3f}", s.model) for s in summaries]
    write_table(args.out, "stages", header, rows, title=f"Stages of {spec.name}")
    print(markdown_table(header, rows))
    return 0


def cmd_testset(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.pinto_gupta.jobs.testset import build_testset
    from selfsup_grasp.pipeline.campaign import CampaignSpec

    campaign = CampaignSpec.load(args.config)
    if args.trials:
        campaign = replace(campaign, trials=args.trials)
    index = build_testset(campaign, args.out, args.size, args.oracle_points, args.seed, progress=not args.quiet,
                          pool=pool_of(args, args.workers))
    print(f"test set {args.out}: {index['size']} points ({index['positives']} successes, {index['negatives']} "
          f"failures), seed {index['seed']}, oracle labels at {len(index['oracle_trial_ids'])} points")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from selfsup_grasp.data.testsets import load_testset
    from selfsup_grasp.learners.pinto_gupta.evaluate import report_rows, score_model, write_report
    from selfsup_grasp.learners.pinto_gupta.pictures import dense_overlay, oracle_fans, score_fans
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy

    report, scores, samples, meta = score_model(args.model, args.test)
    out = Path(args.out or Path(args.model).parent / f"eval_{Path(args.test).name}")
    write_report(report, out, title=f"{args.model} ({meta['input'].upper()} input) on {args.test}")
    written = ["evaluation.md", "per_angle_bin.md", "confusion.md", "calibration.png", "test_patches.png"]
    score_fans(samples, scores, out / "test_patches.png")
    if oracle_fans(samples, scores, load_testset(args.test)[1], out / "oracle_fans.png"):
        written.append("oracle_fans.png")
    policy = CnnPolicy.from_model(args.model)
    if policy.net.heads == "18":  # a shared head has no dense mode
        image = samples.images[0]
        dense_overlay(image[..., :3], *policy.dense_map(image), out / "dense_map.png")
        written.append("dense_map.png")
    if args.json:
        print(json.dumps(jsonable(report)))
    else:
        print(markdown_table(["figure", "value"], [("input", meta["input"].upper()), *report_rows(report)]))
        print(f"written: {out}/" + ", ".join(written))
    return 0


def cmd_baselines(args: argparse.Namespace) -> int:
    """Heuristic, HoG + kNN and HoG + SVM on the test set; a Markdown + CSV table."""
    from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_baseline, hog_baselines
    from selfsup_grasp.learners.pinto_gupta.dataset import load_samples
    from selfsup_grasp.learners.pinto_gupta.evaluate import testset_samples

    train = load_samples(args.train)
    if args.max_train and len(train) > args.max_train:
        keep = streams.TRAIN_SUBSAMPLE.rng(args.seed).choice(len(train), args.max_train, replace=False)
        train = train.subset(np.sort(keep))
    test, _, _ = testset_samples(args.test)
    hog_results, models = hog_baselines(train, test, args.seed)
    results = [heuristic_baseline(test), *hog_results]
    header = ["method", "test accuracy", "chosen", "fit s", "predict s"]
    rows = [(r.name, str(Rate(r.correct, r.n)), r.setting, f"{r.fit_seconds:.1f}", f"{r.predict_seconds:.2f}")
            for r in results]
    out = Path(args.out)
    write_table(out, "baselines", header, rows, title=f"Baselines: train {', '.join(args.train)} ({len(train)} "
                f"samples), test {args.test} ({len(test)} points)")
    models.save(out)
    print(markdown_table(header, rows))
    print(f"written: {out}/baselines.md (+ .csv), {out}/hog_models.safetensors (policies knn:{out}, svm:{out})")
    return 0


def cmd_bench_cnn(args: argparse.Namespace) -> int:
    import torch

    from selfsup_grasp.learners.pinto_gupta.jobs.bench import bench_cnn

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; decision = MOG ROI + 800 patches x 18 "
          f"angles + choice, median of runs")
    for row in bench_cnn(args.decisions):
        print(f"  {row['preset']:5s}: train {row['train_patches_per_s']:7.0f} patches/s | decision: patch mode "
              f"{row['decision_ms_patch']:7.1f} ms, dense mode {row['decision_ms_dense']:7.1f} ms")
    return 0


MOVED = ("train", "stage", "baselines", "pretrain", "testset", "evaluate")
"""Commands that were top-level before the learners' command groups: their old spellings stay."""


def add_commands(root: Commands) -> None:
    commands = root.group("pinto-gupta", "the Pinto-Gupta learner: the patch CNN, its stages, baselines and test set")
    p = commands.add("train", cmd_train, "train the grasp net on campaign stores")
    add_device(p)
    add_portable(p)
    p.add_argument("--data", action="append", required=True, help="campaign folder (repeatable)")
    p.add_argument("--weights", type=float, nargs="+", help="per --data sample weight (aggregation)")
    add_out(p)
    p.add_argument("--preset", choices=["small", "medium", "paper"], default="small")
    p.add_argument("--epochs", type=positive, default=15)
    p.add_argument("--batch-size", dest="batch_size", type=positive, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    add_seed(p)
    p.add_argument("--init-from", dest="init_from", help="our model.pt, or a local torchvision AlexNet state dict")
    p.add_argument("--no-augment", dest="no_augment", action="store_true")
    p.add_argument("--input", choices=["rgb", "rgbd"], default="rgb",
                   help="rgb (the paper) or rgbd: a fourth channel, the height above the table")
    p.add_argument("--heads", choices=["18", "shared"], default="18",
                   help="18 (the paper: a head per angle bin) or shared (one head on patches turned to the grasp)")
    add_quiet(p)

    p = commands.add("stage", cmd_stage, "multi-stage learning: random stage 0, then stages chosen by the net")
    p.add_argument("config", help="stages TOML (experiments/stages_small.toml)")
    p.add_argument("--stage0", action="append",
                   help="an existing stage-0 campaign folder, in place of the file's (repeatable: one per family)")
    p.add_argument("--stage0-model", help="a model trained on exactly the stage-0 campaigns: stage 1 starts from it")
    add_out(p)
    add_pool(p, 2)
    add_quiet(p)

    p = commands.add("baselines", cmd_baselines, "heuristic, HoG kNN and HoG SVM baselines on the test set")
    p.add_argument("--train", action="append", required=True)
    p.add_argument("--test", required=True)
    add_out(p, "runs/baselines")
    p.add_argument("--max-train", dest="max_train", type=positive, help="subsample the training data")
    add_seed(p)

    p = commands.add("pretrain", cmd_pretrain, "our pretraining proxy: predict the MOG foreground of patches")
    p.add_argument("--data", action="append", required=True)
    add_out(p)
    p.add_argument("--preset", choices=["small", "paper"], default="small")
    p.add_argument("--epochs", type=positive, default=5)
    add_seed(p)

    p = commands.add("testset", cmd_testset, "build the balanced novel-object test set with oracle labels")
    p.add_argument("config", help="a campaign TOML on novel objects (experiments/novel_test.toml)")
    add_out(p)
    p.add_argument("--size", type=positive, default=1000, help="balanced test points")
    p.add_argument("--oracle-points", dest="oracle_points", type=non_negative, default=300)
    p.add_argument("--trials", type=positive)
    add_seed(p)
    add_pool(p, 2)
    add_quiet(p)

    p = commands.add("evaluate", cmd_evaluate, "a model on the test set: accuracy, per-bin, calibration, oracle")
    add_device(p)
    p.add_argument("--model", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--out", help="output folder (default: beside the model)")
    p.add_argument("--json", action="store_true")

    bench = root.group("bench", BENCH)
    p = bench.add("cnn", cmd_bench_cnn, "the patch CNN: training patches/s and decision time, patch and dense")
    add_device(p)
    p.add_argument("--decisions", type=positive, default=20)
    bench.alias("policy", bench, "cnn")
    for name in MOVED:
        root.alias(name, commands, name)
