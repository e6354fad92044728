"""The `selfsup-grasp` command line: one subcommand per job.

Every command that produces results writes them under its `--out` folder (tables as
Markdown + CSV, pictures as PNG) and prints a short summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from selfsup_grasp.core import seeding
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.store import DB_NAME, StoreError
from selfsup_grasp.sim.scene import SceneSpec, World


def _scene(name: str) -> SceneSpec:
    return SceneSpec.load(name)


def cmd_labels(args: argparse.Namespace) -> int:
    """Label noise: random grasps at objects, gripper-sensed label against simulator truth."""
    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.pipeline.label_noise import LabelNoise
    from selfsup_grasp.pipeline.trials import random_attempts

    scene = _scene(args.scene)
    scenes = -(-args.attempts // args.per_scene)
    world = World(scene)
    noise = LabelNoise()
    bar = tqdm(total=scenes * args.per_scene, unit="try", desc="label noise", mininterval=1.0)
    for attempt in random_attempts(world, args.seed, scenes, args.per_scene):
        noise.add(attempt)
        bar.update()
        if attempt.attempt_index == args.per_scene - 1:
            bar.set_postfix(success=f"{noise.success.value:.2f}", agree=f"{noise.agreement.value:.3f}",
                            refresh=False)
    bar.close()
    world.close()
    out = Path(args.out)
    title = f"Label noise: {scene.name}, {noise.attempts} random grasps, seed {args.seed}"
    md, _ = write_table(out, "label_noise", ["figure", "value"], noise.rows(), title=title)
    write_table(out, "label_noise_reasons", ["reason", "count"], noise.reasons.most_common())
    print(md.read_text())
    print(f"written: {md} (+ .csv, label_noise_reasons.md)")
    return 0


def cmd_picture(args: argparse.Namespace) -> int:
    """A head-camera image of one scene with random grasps drawn: green success, red failure."""
    from selfsup_grasp.pipeline.trials import random_attempts, settle_scene
    from selfsup_grasp.viz import GREEN, RED, draw_grasp, save_rgb

    scene = _scene(args.scene)
    world = World(scene)
    image = settle_scene(world, args.seed, 0).frame.rgb.copy()
    attempts = list(random_attempts(world, args.seed, 1, args.attempts))
    for attempt in attempts:
        o = attempt.outcome
        draw_grasp(image, scene.camera.intrinsics, scene.camera.world_from_camera, o.pose.position,
                   o.pose.rotation, GREEN if o.success else RED, world.gripper.spec)
    world.close()
    path = save_rgb(args.out, image, scale=2)
    wins = sum(a.outcome.success for a in attempts)
    print(f"{path}: {len(attempts)} grasps drawn, {wins} succeeded (green), {len(attempts) - wins} failed (red)")
    return 0


def cmd_bench_sim(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.bench import bench_sim

    scene = _scene(args.scene)
    figures = bench_sim(scene, args.scenes, args.per_scene, args.seed)
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"scene {scene.name}: {figures['objects_per_scene']:.0f} objects, "
          f"{args.scenes} scenes x {args.per_scene} attempts, one process")
    print(f"  attempts/s with scene reuse (save/restore): {figures['attempts_per_s_reuse']:.1f}")
    print(f"  attempts/s rebuilding the scene each time:  {figures['attempts_per_s_no_reuse']:.1f}")
    print(f"  render {scene.camera.width}x{scene.camera.height} ({figures['renderer']}): "
          f"{figures['render_ms']:.1f} ms/frame")
    return 0


def _campaign(args: argparse.Namespace):
    from selfsup_grasp.pipeline.campaign import CampaignSpec

    campaign = CampaignSpec.load(args.config)
    overrides = {k: getattr(args, k) for k in ("trials", "workers", "seed", "backend", "ray_address")
                 if getattr(args, k, None) is not None}
    try:
        return replace(campaign, **overrides)
    except ValueError as exc:
        raise ConfigError(f"{args.config}: {exc}") from None


def cmd_collect(args: argparse.Namespace) -> int:
    """Run (or resume) a collection campaign into --out, then write its report."""
    from selfsup_grasp.data.store import DB_NAME, TrialStore
    from selfsup_grasp.evaluation.campaign_report import stats_rows, write_report
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.campaign import run_campaign

    campaign = _campaign(args)
    out = Path(args.out)
    run = run_campaign(campaign, out, progress=not args.quiet)
    with TrialStore.open(out / DB_NAME, readonly=True) as store:
        stats = write_report(store, out)
    print(f"{campaign.name}: +{run.added} trials in {run.seconds:.1f} s "
          f"({run.added / run.seconds if run.seconds else 0:.1f}/s), {run.total} in {out}")
    print(markdown_table(["figure", "value"], stats_rows(stats)[:6]))
    print(f"report: {out}/summary.md, roi_scene_*.png, contact_sheet.png")
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    from selfsup_grasp.data.store import DB_NAME, TrialStore
    from selfsup_grasp.evaluation.campaign_report import campaign_stats, stats_rows
    from selfsup_grasp.evaluation.tables import markdown_table

    with TrialStore.open(Path(args.dir) / DB_NAME, readonly=True) as store:
        stats = campaign_stats(store)
    print(json.dumps(stats, indent=2) if args.json else markdown_table(["figure", "value"], stats_rows(stats)))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    import sqlite3

    from selfsup_grasp.data.store import DB_NAME, TrialStore

    with TrialStore.open(Path(args.dir) / DB_NAME, readonly=True) as store:
        try:
            count = store.count(args.where)
        except sqlite3.Error as exc:
            raise ConfigError(f"--where {args.where!r}: not a valid filter on the trials table ({exc})") from None
        for path in filter(None, (args.csv, args.npz)):
            written = (store.export_csv if path == args.csv else store.export_npz)(path, args.where)
            print(f"{written}: {count} trials")
    return 0


def cmd_bench_collect(args: argparse.Namespace) -> int:
    """Trials/s of a campaign with each worker count, disk bytes per trial, peak memory."""
    import resource
    import tempfile

    from selfsup_grasp.data.store import DB_NAME, TrialStore
    from selfsup_grasp.evaluation.campaign_report import campaign_stats
    from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign

    campaign = CampaignSpec.load(args.config)
    print(f"campaign {campaign.name} ({campaign.scene}), {args.trials} trials, "
          f"{campaign.trials_per_scene} per scene")
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            run = run_campaign(replace(campaign, trials=args.trials, workers=workers), Path(tmp) / "c",
                               progress=False)
            with TrialStore.open(Path(tmp) / "c" / DB_NAME, readonly=True) as store:
                stats = campaign_stats(store)
        peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                   resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
        print(f"  workers={workers}: {run.added / run.seconds:.1f} trials/s ({run.seconds:.1f} s, incl. start-up), "
              f"{stats['bytes_per_trial']:.0f} disk bytes/trial, peak RSS of one process {peak:.0f} MB, "
              f"success {stats['success_rate']['rate']:.2f}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, train

    weights = tuple(args.weights) if args.weights else ()
    config = TrainConfig(data=tuple(args.data), out=args.out, data_weights=weights, preset=args.preset,
                         epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         augment=not args.no_augment, init_from=args.init_from, input=args.input)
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


def cmd_testset(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.campaign import CampaignSpec
    from selfsup_grasp.pipeline.testset import build_testset

    campaign = CampaignSpec.load(args.config)
    if args.trials:
        campaign = replace(campaign, trials=args.trials)
    index = build_testset(campaign, args.out, args.size, args.oracle_points, args.seed, progress=not args.quiet)
    print(f"test set {args.out}: {index['size']} points ({index['positives']} successes, {index['negatives']} "
          f"failures), seed {index['seed']}, oracle labels at {len(index['oracle_trial_ids'])} points")
    return 0


def _check_stores(folders) -> None:
    for folder in folders:
        if not (Path(folder) / DB_NAME).is_file():
            raise ConfigError(f"--data {folder}: no campaign store there (trials.sqlite)")


def _jsonable(value):
    from selfsup_grasp.evaluation.stats import Rate

    if isinstance(value, Rate):
        return {"k": value.k, "n": value.n, "rate": value.value, "interval": list(value.interval)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.astype(int).tolist() if value.dtype == bool else value.tolist()
    return value


def cmd_evaluate(args: argparse.Namespace) -> int:
    from selfsup_grasp.evaluation.grasp_eval import report_rows, score_report, testset_samples, write_report
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.learners.pinto_gupta.train import load_model, predict

    net, meta = load_model(args.model)
    samples, index, oracle = testset_samples(args.test, meta["input"])
    scores = predict(net, samples, np.arange(len(samples)))
    report = score_report(scores, samples, oracle)
    out = Path(args.out or Path(args.model).parent / f"eval_{Path(args.test).name}")
    write_report(report, out, title=f"{args.model} ({meta['input'].upper()} input) on {args.test}")
    from selfsup_grasp.evaluation.pictures import dense_overlay, score_fans
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
    score_fans(samples, scores, out / "test_patches.png")
    image = samples.images[0]
    dense_overlay(image[..., :3], *CnnPolicy(net, meta["patch_px"]).dense_map(image), out / "dense_map.png")
    if args.json:
        print(json.dumps(_jsonable(report)))
    else:
        print(markdown_table(["figure", "value"], [("input", meta["input"].upper()), *report_rows(report)]))
        print(f"written: {out}/evaluation.md, per_angle_bin.md, confusion.md, calibration.png, test_patches.png, "
              f"dense_map.png")
    return 0


def cmd_grasp(args: argparse.Namespace) -> int:
    """One grasp per scene draw for each --policy, on the same seeds (paired)."""
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.robot_tests import GRASP_SUCCESS_HEADER, grasp_success
    from selfsup_grasp.policies.registry import make_policy

    policies = [make_policy(spec) for spec in args.policy]
    rows = grasp_success(policies, args.scene, args.trials, args.seed, out=args.out, progress=not args.quiet)
    print(markdown_table(GRASP_SUCCESS_HEADER, rows))
    return 0


def cmd_bench_policy(args: argparse.Namespace) -> int:
    import torch

    from selfsup_grasp.pipeline.bench import bench_policy
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; decision = MOG ROI + 800 patches x 18 "
          f"angles + choice, median of runs")
    for row in bench_policy(args.decisions):
        print(f"  {row['preset']:5s}: train {row['train_patches_per_s']:7.0f} patches/s | decision: patch mode "
              f"{row['decision_ms_patch']:7.1f} ms, dense mode {row['decision_ms_dense']:7.1f} ms")
    return 0


def cmd_bench_policies(args: argparse.Namespace) -> int:
    """Decision time of every named policy, side by side, on the same frames and threads."""
    import torch

    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.bench import bench_policies

    rows = bench_policies(args.policy, args.scene, decisions=args.decisions)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {args.decisions} decisions on {args.scene} "
          f"frames; processing includes the MOG regions; ms")
    print(markdown_table(["policy", "total median", "total p90", "processing median", "processing p90",
                          "inference median", "inference p90"],
                         [(r["policy"], *(f"{r[k]:.1f}" for k in list(r)[1:])) for r in rows]))
    return 0


# --- S4G ------------------------------------------------------------------------------------------
def cmd_s4g_labels(args: argparse.Namespace) -> int:
    """Label (or resume) an S4G label set: analytic grasps from the complete scene, on the view."""
    from selfsup_grasp.pipeline.s4g_labels import LabelConfig, label_stats, run_labels

    config = LabelConfig.load(args.config)
    overrides = {k: v for k, v in (("scenes", args.scenes), ("workers", args.workers), ("seed", args.seed))
                 if v is not None}
    config = replace(config, **overrides)
    run = run_labels(config, args.out, progress=not args.quiet)
    print(f"{run.added} scenes labelled in {run.seconds:.1f} s ({60 * run.added / max(run.seconds, 1e-9):.1f} "
          f"scenes/min, {run.view_points / max(run.seconds, 1e-9):.0f} labelled points/s, {config.workers} workers); "
          f"{run.total} of {config.scenes} stored in {args.out}")
    for name, value in label_stats(args.out, args.out):
        print(f"  {name}: {value}")
    return 0


def cmd_s4g_stats(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.s4g_labels import label_stats, reject_counts

    for name, value in label_stats(args.labels, args.out):
        print(f"{name}: {value}")
    counts = reject_counts(args.labels)
    print("kept candidate frames by verdict: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


def cmd_s4g_picture(args: argparse.Namespace) -> int:
    """The complete and the view cloud of a labelled scene, feasible grasps drawn by score."""
    from selfsup_grasp.data.label_store import LabelStore
    from selfsup_grasp.evaluation.s4g_pictures import label_picture

    with LabelStore.open(args.labels, readonly=True) as store:
        path = label_picture(store.scene(args.scene), args.out)
    print(f"written: {path}")
    return 0


def cmd_s4g_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.s4g.train import S4GTrainConfig, train

    config = S4GTrainConfig(labels=tuple(args.labels), out=args.out, val=args.val, preset=args.preset,
                            epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, step_epochs=args.step_epochs,
                            seed=args.seed, augment=not args.no_augment)
    final = train(config, progress=not args.quiet, keep_epochs=tuple(args.keep_epochs))
    print(f"model: {args.out}/model.pt, log: {args.out}/log.csv, curve: {args.out}/curve.png")
    print(json.dumps(final))
    return 0


def cmd_s4g_evaluate(args: argparse.Namespace) -> int:
    """Per-point score accuracy and rotation / translation errors on a held-out label set."""
    import torch

    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.learners.s4g.train import evaluate, load_clouds, load_model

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

    from selfsup_grasp.evaluation.s4g_offline import top_grasp_feasibility
    from selfsup_grasp.evaluation.tables import write_table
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
    from selfsup_grasp.pipeline.s4g_labels import LabelConfig, label_consistency

    config = LabelConfig.load(args.config)
    if args.target or args.max_pairs:
        labels = replace(config.labels, **{k: v for k, v in (("target", args.target), ("max_pairs", args.max_pairs))
                                          if v})
        config = replace(config, labels=labels)
    config = replace(config, seed=args.seed, workers=args.workers)
    for name, value in label_consistency(config, args.scenes, progress=not args.quiet).items():
        print(f"{name}: {value:.4g}" if isinstance(value, float) else f"{name}: {value}")
    return 0


def cmd_s4g_agreement(args: argparse.Namespace) -> int:
    """Analytic labels against the gripper's own: execute stored candidate frames in physics."""
    from selfsup_grasp.pipeline.s4g_agreement import agreement_tables, run_agreement

    agreement = run_agreement(args.labels, args.attempts, args.per_scene, args.seed, progress=not args.quiet)
    md = agreement_tables(agreement, args.out, f"Analytic S4G labels vs the gripper's sensing: {len(agreement.rows)} "
                                               f"grasps from {args.labels}")
    print(md.read_text())
    return 0


def cmd_bench_s4g(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.bench import bench_s4g

    for line in bench_s4g(args.config, args.scenes, args.workers, args.model, args.decisions):
        print(line)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Every policy of a comparison file on the same scenes; the report (HTML, Markdown, CSV)."""
    from selfsup_grasp.pipeline.compare import CompareSpec, run_comparison

    spec = CompareSpec.load(args.config)
    run_comparison(spec, args.out, progress=not args.quiet)
    print(Path(args.out, "comparison.md").read_text())
    print(f"report: {args.out}/report.html (+ comparison.md/.csv, taxonomy.md/.csv, bars.png, pictures/)")
    return 0


def cmd_gpd_labels(args: argparse.Namespace) -> int:
    """Physical labels for candidate classifiers: sampled candidates executed in training scenes."""
    from selfsup_grasp.pipeline.gpd_labels import CandidateLabelConfig, run_candidate_labels

    config = CandidateLabelConfig.load(args.config)
    overrides = {k: v for k, v in (("scenes", args.scenes), ("workers", args.workers)) if v is not None}
    config = replace(config, **overrides)
    n = run_candidate_labels(config, args.out, progress=not args.quiet)
    print(f"{n} labelled candidates in {args.out}")
    return 0


def cmd_gpd_train(args: argparse.Namespace) -> int:
    from selfsup_grasp.learners.gpd.train import CandidateTrainConfig, train

    config = CandidateTrainConfig(labels=args.labels, out=args.out, kind=args.kind, epochs=args.epochs, seed=args.seed)
    best = train(config, progress=not args.quiet)
    print(f"{args.kind}: best epoch {best['epoch']}: val balanced accuracy {best['val_balanced_accuracy']:.3f}; "
          f"model {args.out}/model.pt")
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    from selfsup_grasp.evaluation.tables import markdown_table, write_table
    from selfsup_grasp.pipeline.stages import StagesSpec, run_stages

    spec = StagesSpec.load(args.config)
    summaries = run_stages(spec, args.out, progress=not args.quiet)
    header = ["stage", "trials (valid)", "hard negatives", "val balanced acc", "model"]
    rows = [(s.stage, s.valid_trials or "-", s.hard_negatives if s.stage else "-", f"{s.val_balanced_accuracy:.3f}",
             s.model) for s in summaries]
    write_table(args.out, "stages", header, rows, title=f"Stages of {spec.name}")
    print(markdown_table(header, rows))
    return 0


def cmd_baselines(args: argparse.Namespace) -> int:
    """Heuristic, HoG + kNN and HoG + SVM on the test set; a Markdown + CSV table."""
    from selfsup_grasp.evaluation.grasp_eval import testset_samples
    from selfsup_grasp.evaluation.stats import Rate
    from selfsup_grasp.evaluation.tables import markdown_table, write_table
    from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_baseline, hog_baselines
    from selfsup_grasp.learners.pinto_gupta.dataset import load_samples

    train = load_samples(args.train)
    if args.max_train and len(train) > args.max_train:
        keep = seeding.TRAIN_SUBSAMPLE.rng(args.seed).choice(len(train), args.max_train, replace=False)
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
    print(f"written: {out}/baselines.md (+ .csv), {out}/hog_models.joblib (policies knn:{out}, svm:{out})")
    return 0


def cmd_clutter(args: argparse.Namespace) -> int:
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.robot_tests import (
        CLUTTER_HEADER,
        EpisodeRule,
        clutter_removal,
        clutter_rows,
        clutter_summary,
    )
    from selfsup_grasp.policies.registry import make_policy

    rule = None
    if args.max_attempts or args.max_failures:
        rule = EpisodeRule(args.max_attempts or _scene(args.scene).max_attempts, args.max_failures)
    episodes = clutter_removal(make_policy(args.policy), args.scene, args.runs, args.seed, rule, out=args.out,
                               progress=not args.quiet)
    print(markdown_table(CLUTTER_HEADER, clutter_rows(episodes)))
    print(clutter_summary(episodes))
    return 0


def cmd_ablate(args: argparse.Namespace) -> int:
    from selfsup_grasp.evaluation.tables import markdown_table
    from selfsup_grasp.pipeline.ablations import AblationSpec, run_table

    spec = AblationSpec.load(args.config)
    if args.reuse_stage0:
        spec = replace(spec, stage0_dir=args.reuse_stage0)
    if args.reuse_testset:
        spec = replace(spec, testset_dir=args.reuse_testset)
    for folder, name in ((spec.stage0_dir, "stage-0 campaign"), (spec.testset_dir, "test set")):
        if folder and not Path(folder).is_dir():
            raise ConfigError(f"{name} to reuse {folder!r}: no such folder")
    command = "selfsup-grasp " + " ".join(sys.argv[1:])
    header, rows = run_table(spec, args.out, progress=not args.quiet, command=command)
    print(markdown_table(header, rows))
    print(f"written: {args.out}/{spec.table}/table.md (+ .csv), report.md"
          + (", plot.png" if spec.table == "data_size" else ""))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The quick start: the demo campaign end to end, and a picture of grasps."""
    out = Path(args.out)
    start = time.perf_counter()
    cmd_collect(argparse.Namespace(config=args.config, out=str(out / "campaign"), trials=args.trials,
                                   workers=None, seed=None, backend=None, ray_address=None, quiet=False))
    cmd_picture(argparse.Namespace(scene="random_train5", seed=0, attempts=12, out=out / "grasps.png"))
    print(f"demo done in {time.perf_counter() - start:.0f} s: see {out}/")
    return 0


POLICY_HELP = ("a policy spec NAME[:TARGET][?OPTION=VALUE&...], e.g. random, heuristic, cnn:runs/cnn0/model.pt, "
               "cnn:runs/cnn0/model.pt?rerank=1&mode=dense")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selfsup-grasp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def scene_arg(p: argparse.ArgumentParser, default: str = "random_train5") -> None:
        p.add_argument("--scene", default=default, help="scene TOML, or a name in envs/ (default %(default)s)")
        p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("demo", help="quick start: the demo campaign end to end, and a picture of grasps")
    p.add_argument("--config", default="demo", help="campaign TOML, or a shipped name (default %(default)s)")
    p.add_argument("--trials", type=_positive, default=None)
    p.add_argument("--out", default="runs/demo")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("collect", help="run or resume a collection campaign")
    p.add_argument("config", help="campaign TOML (experiments/...)")
    p.add_argument("--out", required=True, help="campaign folder; an existing one is resumed")
    p.add_argument("--trials", type=_positive)
    p.add_argument("--workers", type=_positive)
    p.add_argument("--seed", type=_non_negative)
    p.add_argument("--backend", choices=["local", "ray"])
    p.add_argument("--ray-address", dest="ray_address", help="Ray cluster address (backend ray)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("stats", help="counts and rates of a campaign store")
    p.add_argument("dir")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_stats)

    p = sub.add_parser("export", help="a campaign's trials as CSV and/or NumPy arrays")
    p.add_argument("dir")
    p.add_argument("--csv")
    p.add_argument("--npz")
    p.add_argument("--where", default="1", help="SQL filter on the trials table, e.g. 'valid = 1'")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("labels", help="label noise: gripper-sensed labels against simulator truth")
    scene_arg(p)
    p.add_argument("--attempts", type=_positive, default=1000)
    p.add_argument("--per-scene", type=_positive, default=10, help="attempts per settled scene")
    p.add_argument("--out", default="runs/label_noise")
    p.set_defaults(func=cmd_labels)

    p = sub.add_parser("picture", help="a scene image with random grasps drawn on it")
    scene_arg(p)
    p.add_argument("--attempts", type=_positive, default=12)
    p.add_argument("--out", default="runs/picture/grasps.png")
    p.set_defaults(func=cmd_picture)

    p = sub.add_parser("train", help="train the grasp net on campaign stores")
    p.add_argument("--data", action="append", required=True, help="campaign folder (repeatable)")
    p.add_argument("--weights", type=float, nargs="+", help="per --data sample weight (aggregation)")
    p.add_argument("--out", required=True)
    p.add_argument("--preset", choices=["small", "medium", "paper"], default="small")
    p.add_argument("--epochs", type=_positive, default=15)
    p.add_argument("--batch-size", dest="batch_size", type=_positive, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=_non_negative, default=0)
    p.add_argument("--init-from", dest="init_from", help="our model.pt, or a local torchvision AlexNet state dict")
    p.add_argument("--no-augment", dest="no_augment", action="store_true")
    p.add_argument("--input", choices=["rgb", "rgbd"], default="rgb",
                   help="rgb (the paper) or rgbd: a fourth channel, the height above the table")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("stage", help="multi-stage learning: random stage 0, then stages chosen by the net")
    p.add_argument("config", help="stages TOML (experiments/stages_small.toml)")
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_stage)

    p = sub.add_parser("baselines", help="heuristic, HoG kNN and HoG SVM baselines on the test set")
    p.add_argument("--train", action="append", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--out", default="runs/baselines")
    p.add_argument("--max-train", dest="max_train", type=_positive, help="subsample the training data")
    p.add_argument("--seed", type=_non_negative, default=0)
    p.set_defaults(func=cmd_baselines)

    p = sub.add_parser("clutter", help="clutter removal with a policy: attempts to clear the table")
    p.add_argument("--policy", required=True, help=POLICY_HELP)
    p.add_argument("--scene", default="clutter_test10")
    p.add_argument("--runs", type=_positive, default=5)
    p.add_argument("--seed", type=_non_negative, default=7000)
    p.add_argument("--max-attempts", dest="max_attempts", type=_positive, help="cap (default: the scene's)")
    p.add_argument("--max-failures", dest="max_failures", type=_positive, help="end after K failures in a row")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out")
    p.set_defaults(func=cmd_clutter)

    p = sub.add_parser("ablate", help="one of the paper's tables from its file in experiments/ablations/")
    p.add_argument("config")
    p.add_argument("--out", required=True)
    p.add_argument("--reuse-stage0", dest="reuse_stage0", help="an existing stage-0 campaign folder")
    p.add_argument("--reuse-testset", dest="reuse_testset", help="an existing test-set folder")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("pretrain", help="our pretraining proxy: predict the MOG foreground of patches")
    p.add_argument("--data", action="append", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--preset", choices=["small", "paper"], default="small")
    p.add_argument("--epochs", type=_positive, default=5)
    p.add_argument("--seed", type=_non_negative, default=0)
    p.set_defaults(func=cmd_pretrain)

    p = sub.add_parser("testset", help="build the balanced novel-object test set with oracle labels")
    p.add_argument("config", help="a campaign TOML on novel objects (experiments/novel_test.toml)")
    p.add_argument("--out", required=True)
    p.add_argument("--size", type=_positive, default=1000, help="balanced test points")
    p.add_argument("--oracle-points", dest="oracle_points", type=_non_negative, default=300)
    p.add_argument("--trials", type=_positive)
    p.add_argument("--seed", type=_non_negative, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_testset)

    p = sub.add_parser("evaluate", help="a model on the test set: accuracy, per-bin, calibration, oracle")
    p.add_argument("--model", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--out")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("grasp", help="one grasp per scene for each policy, on the same seeds: success rates")
    p.add_argument("--policy", action="append", required=True, help=POLICY_HELP + " (repeatable)")
    p.add_argument("--scene", action="append", required=True, help="scene TOML or name (repeatable)")
    p.add_argument("--trials", type=_positive, default=50)
    p.add_argument("--seed", type=_non_negative, default=5000)
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out")
    p.set_defaults(func=cmd_grasp)

    p = sub.add_parser("compare", help="every policy of a comparison file on the same clutter; one HTML report")
    p.add_argument("config", help="comparison TOML (experiments/compare/...)")
    p.add_argument("--out", required=True, help="comparison folder; an existing one is resumed")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_compare)

    gpd = sub.add_parser("gpd", help="GPD- and PointNetGPD-style baselines: candidate labels, classifiers")
    gpd = gpd.add_subparsers(dest="what", required=True)
    p = gpd.add_parser("labels", help="execute sampled candidates in training scenes: physical labels (resumes)")
    p.add_argument("config", help="candidate-label TOML (experiments/gpd/...)")
    p.add_argument("--out", required=True)
    p.add_argument("--scenes", type=_positive)
    p.add_argument("--workers", type=_positive)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_gpd_labels)
    p = gpd.add_parser("train", help="train a candidate classifier: gpd3, gpd12 (images) or pointnet (points)")
    p.add_argument("--labels", required=True)
    p.add_argument("--kind", choices=["gpd3", "gpd12", "pointnet"], required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=_positive, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_gpd_train)

    s4g = sub.add_parser("s4g", help="the S4G learner: labels, training, evaluation, analytic vs physical")
    s4g = s4g.add_subparsers(dest="what", required=True)
    p = s4g.add_parser("labels", help="label or resume an S4G label set (scenes/s, ETA), then its stats")
    p.add_argument("config", help="label-set TOML (experiments/s4g/...)")
    p.add_argument("--out", required=True, help="label-set folder; an existing one is resumed")
    p.add_argument("--scenes", type=_positive)
    p.add_argument("--workers", type=_positive)
    p.add_argument("--seed", type=_non_negative)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_s4g_labels)
    p = s4g.add_parser("stats", help="what a label set holds: points, positives, graspable objects")
    p.add_argument("labels")
    p.add_argument("--out", help="also write label_stats.md/.csv here")
    p.set_defaults(func=cmd_s4g_stats)
    p = s4g.add_parser("picture", help="a labelled scene: complete and view cloud, grasps coloured by score")
    p.add_argument("labels")
    p.add_argument("--scene", type=_non_negative, default=0)
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_s4g_picture)
    p = s4g.add_parser("train", help="train S4G's PointNet++ on label sets (resumes)")
    p.add_argument("--labels", nargs="+", required=True)
    p.add_argument("--val", help="held-out label set measured every epoch")
    p.add_argument("--out", required=True)
    p.add_argument("--preset", choices=["small", "small-normals", "paper"], default="small")
    p.add_argument("--epochs", type=_positive, default=80)
    p.add_argument("--batch-size", type=_positive, default=2)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--step-epochs", type=_positive, default=25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--keep-epochs", type=_positive, nargs="*", default=[], help="also keep these epochs' models")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_s4g_train)
    p = s4g.add_parser("evaluate", help="an S4G model on a held-out label set")
    p.add_argument("model")
    p.add_argument("--labels", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out")
    p.set_defaults(func=cmd_s4g_evaluate)
    p = s4g.add_parser("offline", help="S4G policies' top grasps judged by the labeller on held-out label sets")
    p.add_argument("--policy", action="append", required=True, help=POLICY_HELP + " (repeatable)")
    p.add_argument("--labels", nargs="+", required=True, help="held-out label-set folders")
    p.add_argument("--top", type=_positive, default=10)
    p.add_argument("--scenes", type=_positive, help="the first this many scenes of each set")
    p.add_argument("--out")
    p.set_defaults(func=cmd_s4g_offline)
    p = s4g.add_parser("consistency", help="labels under a reseeded pair sampler: flipped points, moved frames")
    p.add_argument("config", help="label-set TOML (its scene and labeller)")
    p.add_argument("--scenes", type=_positive, default=20)
    p.add_argument("--seed", type=_non_negative, default=777, help="scene seed (default %(default)s: not a label set's)")
    p.add_argument("--target", choices=["vertical", "best"], help="override the label rule")
    p.add_argument("--max-pairs", type=_positive, help="override the pairs kept per object")
    p.add_argument("--workers", type=_positive, default=2)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_s4g_consistency)
    p = s4g.add_parser("agreement", help="execute analytic positives and negatives: analytic vs physical labels")
    p.add_argument("labels")
    p.add_argument("--attempts", type=_positive, default=1000)
    p.add_argument("--per-scene", type=_positive, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_s4g_agreement)

    bench = sub.add_parser("bench", help="benchmarks that print figures").add_subparsers(dest="what", required=True)
    p = bench.add_parser("sim", help="grasp attempts/s with and without scene reuse; render time")
    scene_arg(p)
    p.add_argument("--scenes", type=_positive, default=10)
    p.add_argument("--per-scene", type=_positive, default=10)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_sim)
    p = bench.add_parser("collect", help="campaign trials/s with 1 and 2 workers, bytes/trial, memory")
    p.add_argument("--config", default="demo", help="campaign TOML, or a shipped name (default %(default)s)")
    p.add_argument("--trials", type=_positive, default=400)
    p.add_argument("--workers", type=_positive, nargs="+", default=[1, 2])
    p.set_defaults(func=cmd_bench_collect)
    p = bench.add_parser("policies", help="decision time of named policies side by side (processing, inference)")
    p.add_argument("--policy", action="append", required=True, help=POLICY_HELP + " (repeatable)")
    p.add_argument("--scene", default="random_test5")
    p.add_argument("--decisions", type=_positive, default=20)
    p.set_defaults(func=cmd_bench_policies)
    p = bench.add_parser("policy", help="training patches/s and grasp-decision time, patch and dense mode")
    p.add_argument("--decisions", type=_positive, default=20)
    p.set_defaults(func=cmd_bench_policy)
    p = bench.add_parser("s4g", help="S4G label generation (scenes/min, points/s) and decision time, split")
    p.add_argument("--config", default="s4g/labels_small", help="label-set TOML (default %(default)s)")
    p.add_argument("--scenes", type=_non_negative, default=20, help="label-set scenes to time (0: none)")
    p.add_argument("--workers", type=_positive, default=2)
    p.add_argument("--model", help="an S4G model.pt: also time its decisions")
    p.add_argument("--decisions", type=_positive, default=20)
    p.set_defaults(func=cmd_bench_s4g)
    return parser


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _non_negative(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, StoreError, FileNotFoundError) as exc:
        print(f"selfsup-grasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("selfsup-grasp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
