"""Benchmarks that print figures (speed is measured here, never asserted by a test): the
simulator, campaigns, and every policy's decisions side by side (one timing loop)."""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from selfsup_grasp.cli.common import (
    BENCH,
    POLICY_HELP,
    Commands,
    add_device,
    add_pool,
    add_scene,
    add_seed,
    name_and_path,
    pool_of,
    positive,
)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.sim.scene import SceneSpec

DECISION_TIMES = "decision_times.json"
"""What `bench policies --out` writes and `compare --timings` reads."""


def cmd_bench_sim(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.bench import bench_sim
    from selfsup_grasp.sim.grasp import PHASES

    scene = SceneSpec.load(args.scene)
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
    print("  one attempt by phase (medians): " + ", ".join(
        f"{name} {figures[f'{name}_steps']:.0f} steps {figures[f'{name}_ms']:.1f} ms" for name in PHASES
        if f"{name}_ms" in figures))
    print(f"  one attempt: {figures['attempt_steps']:.0f} steps in {figures['attempt_ms']:.1f} ms; PyBullet's raw "
          f"stepping on the same scenes {figures['raw_step_ms']:.3f} ms/step, so {figures['limit_ratio']:.2f}x the "
          f"limit of its steps")
    return 0


def cmd_bench_collect(args: argparse.Namespace) -> int:
    """Trials/s of a campaign with each worker count, disk bytes per trial, peak memory."""
    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
    from selfsup_grasp.evaluation.campaign_report import campaign_stats
    from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign

    campaign = CampaignSpec.load(args.config)
    print(f"campaign {campaign.name} ({campaign.scene}), {args.trials} trials, "
          f"{campaign.trials_per_scene} per scene")
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            run = run_campaign(replace(campaign, trials=args.trials), Path(tmp) / "c", progress=False,
                               pool=workers)
            with TrialStore.open(Path(tmp) / "c" / DB_NAME, readonly=True) as store:
                stats = campaign_stats(store)
        peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                   resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
        print(f"  workers={workers}: {run.added / run.seconds:.1f} trials/s ({run.seconds:.1f} s, incl. start-up), "
              f"{stats['bytes_per_trial']:.0f} disk bytes/trial, peak RSS of one process {peak:.0f} MB, "
              f"success {stats['success_rate']['rate']:.2f}")
    return 0


def cmd_bench_policies(args: argparse.Namespace) -> int:
    """Decision time of every named policy (or every policy of a comparison file), one at a time in
    this one process, on the same frames and threads; with --out, the figures a comparison's time
    columns are read from (`compare --timings`)."""
    import torch

    from selfsup_grasp.core.files import write_json_atomic
    from selfsup_grasp.core.machine import machine
    from selfsup_grasp.evaluation.tables import markdown_table, write_table
    from selfsup_grasp.pipeline.bench import bench_policies

    named = [(spec, spec) for spec in args.policy or []]
    if args.compare:
        from selfsup_grasp.pipeline.compare import CompareSpec

        compare = CompareSpec.load(args.compare, args.variant)
        compare = replace(compare, paths={**compare.paths, **dict(args.path or [])})
        named += [(p.name, compare.fill(p.spec)) for p in compare.policies]
    if not named:
        raise ConfigError("bench policies: name policies (--policy SPEC) or a comparison file (--compare FILE)")
    alone = (lambda spec: _alone(spec, args)) if args.alone else None
    rows = bench_policies([spec for _, spec in named], args.scene, decisions=args.decisions, after_each=alone)
    note = (f"`bench policies`, {args.decisions} decisions on {args.scene} frames, one policy at a time in one "
            f"process; {machine()}, {torch.get_num_threads()} torch threads, "
            f"{time.strftime('%Y-%m-%d')}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {args.decisions} decisions on {args.scene} "
          f"frames; processing includes the MOG regions; ms")
    columns = ["total", "processing", "inference", "regions (MOG)"] + (["alone"] if args.alone else [])
    header = ["policy", *(f"{c} {q}" for c in columns for q in ("median", "p90")), "its stages (medians)"]
    table = [(name, *(f"{r[f'{c}_{q}']:.1f}" for c in columns for q in ("median", "p90")),
              ", ".join(f"{k[:-7]} {v:.1f}" for k, v in r.items() if k.endswith("_median")
                        and k[:-7] not in columns) or "-") for (name, _), r in zip(named, rows)]
    if args.alone:
        note += "; alone: the same policy in a process of its own right after"
        header.append("beside others / alone (median)")
        table = [(*row, f"{r['total_median'] / r['alone_median']:.2f}") for row, r in zip(table, rows)]
    print(markdown_table(header, table))
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        write_json_atomic(Path(args.out) / DECISION_TIMES, {"note": note, "methods": {
            name: {k: v for k, v in r.items()} for (name, _), r in zip(named, rows)}})
        write_table(args.out, "decision_times", header, table, title=f"Decision times: {note}")
    return 0


def _alone(spec: str, args: argparse.Namespace) -> dict[str, float]:
    """One policy's total decision time (median, p90) in a `bench policies` process of its own."""
    import subprocess
    import sys

    with tempfile.TemporaryDirectory() as tmp:
        run = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", "bench", "policies", "--policy", spec,
                              "--scene", args.scene, "--decisions", str(args.decisions), "--out", tmp],
                             capture_output=True, text=True)
        if run.returncode:
            last = (run.stderr.strip().splitlines() or ["no message"])[-1]
            raise ConfigError(f"bench policies --alone: {spec} failed in a process of its own: {last}")
        figures = json.loads((Path(tmp) / DECISION_TIMES).read_text())["methods"][spec]
    return {"alone_median": figures["total_median"], "alone_p90": figures["total_p90"]}


def cmd_bench_choices(args: argparse.Namespace) -> int:
    """What each policy decides on the same frames, as one digest a policy (not a speed: the check
    that a faster decision is the same decision; run it before and after)."""
    from threadpoolctl import threadpool_limits

    from selfsup_grasp.pipeline.bench import bench_frames, decision_digest

    threadpool_limits(1, user_api="blas")  # as the command line's policies run
    frames = bench_frames(args.scene, args.frames, args.seed)
    digests = {spec: decision_digest(spec, frames, args.decisions, args.seed) for spec in args.policy}
    text = json.dumps(digests, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


def cmd_bench_workers(args: argparse.Namespace) -> int:
    from selfsup_grasp.pipeline.bench import bench_worker_death

    pool = pool_of(args, args.workers)
    figures = bench_worker_death(pool)
    print(f"{pool.backend} pool of {pool.workers}: " + ", ".join(f"{k} {v:.1f}" for k, v in figures.items()))
    return 0


def cmd_bench_soak(args: argparse.Namespace) -> int:
    """Runs any selfsup-grasp command and samples the resident memory of its driver and of every
    local worker below it (from its first worker to its last), so that a leak shows as a rising
    column (issue 37's soak). A Ray pool's actors are the raylet's, not the driver's: not seen."""
    import subprocess
    import sys
    import time

    from selfsup_grasp.core.memory import open_files, resident_megabytes
    from selfsup_grasp.evaluation.tables import markdown_table, write_table

    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        raise ConfigError("bench soak: name the command to run after --, e.g. -- collect demo --out runs/soak")
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", *command])
    samples = []  # (seconds, driver MB, worker MBs, driver's open files, the most a worker holds)
    while proc.poll() is None:
        sizes = resident_megabytes(proc.pid)
        below = [pid for pid, (depth, _) in sizes.items() if depth >= 2]  # below the fork server
        workers = sorted(sizes[pid][1] for pid in below)  # none where the job runs in the driver (--workers 1)
        if proc.pid in sizes:
            samples.append((time.perf_counter() - start, sizes[proc.pid][1], workers or [0.0],
                            open_files(proc.pid), max((open_files(pid) for pid in below), default=0)))
        time.sleep(args.every)
    if proc.returncode != 0 or not samples:
        print(f"bench soak: the command ended with {proc.returncode} after {len(samples)} samples")
        return proc.returncode or 1
    working = [s for s in samples if s[2] != [0.0]] or samples  # start to end of the workers' life, where they ran
    picks = {"start": working[0], "middle": working[len(working) // 2], "end": working[-1]}
    rows = [(name, f"{s[0] / 60:.1f}", f"{s[1]:.0f}", " / ".join(f"{m:.0f}" for m in s[2]), str(s[3]), str(s[4]))
            for name, s in picks.items()]
    rows.append(("peak", "-", f"{max(s[1] for s in samples):.0f}", f"{max(max(s[2]) for s in samples):.0f}",
                 str(max(s[3] for s in samples)), str(max(s[4] for s in samples))))
    header = ["when", "minutes", "driver RSS (MB)", "worker RSS (MB)", "driver open files", "worker open files (most)"]
    title = f"Soak of `selfsup-grasp {' '.join(command)}`: {len(samples)} samples every {args.every:g} s"
    print(title)
    print(markdown_table(header, rows))
    if args.out:
        write_table(args.out, "soak", header, rows, title=title)
        series = [(f"{t:.0f}", f"{d:.0f}", f"{max(w):.0f}", str(fd), str(wfd)) for t, d, w, fd, wfd in samples]
        write_table(args.out, "soak_series", ["seconds", "driver MB", "largest worker MB", "driver open files",
                                              "worker open files (most)"], series, title=title)
    return 0


def add_commands(commands: Commands) -> None:
    bench = commands.group("bench", BENCH)
    p = bench.add("sim", cmd_bench_sim, "grasp attempts/s with and without scene reuse; render time")
    add_scene(p)
    add_seed(p)
    p.add_argument("--scenes", type=positive, default=10)
    p.add_argument("--per-scene", type=positive, default=10)
    p.add_argument("--json", action="store_true")
    p = bench.add("collect", cmd_bench_collect, "campaign trials/s with 1 and 2 workers, bytes/trial, memory")
    p.add_argument("--config", default="demo", help="campaign TOML, or a shipped name (default %(default)s)")
    p.add_argument("--trials", type=positive, default=400)
    p.add_argument("--workers", type=positive, nargs="+", default=[1, 2])
    p = bench.add("workers", cmd_bench_workers, "how fast the worker pool gets over a worker killed mid-task "
                  "(local processes or Ray actors)")
    add_pool(p, 2)

    p = bench.add("soak", cmd_bench_soak, "run a command, sampling the memory of its driver and each worker "
                  "(start, middle, end, peak)")
    p.add_argument("--every", type=float, default=5.0, help="seconds between samples (default %(default)s)")
    p.add_argument("--out", help="also write soak.md/.csv and soak_series.md/.csv here")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the selfsup-grasp command to soak")
    p = bench.add("choices", cmd_bench_choices, "each policy's decisions on the same frames as one digest (the "
                  "action, scores, every candidate): a speed-up that keeps it changed no choice")
    p.add_argument("policy", nargs="+", help=POLICY_HELP)
    add_scene(p, "clutter_test5")
    p.add_argument("--frames", type=positive, default=20)
    p.add_argument("--decisions", type=positive, default=100)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--out", help="also write the digests here (JSON)")
    p = bench.add("policies", cmd_bench_policies, "decision time of named policies (or a comparison file's), one at "
                  "a time in one process: processing by stage, inference")
    add_device(p)
    p.add_argument("--policy", action="append", help=POLICY_HELP + " (repeatable)")
    p.add_argument("--compare", help="also every policy of this comparison file, by its name there")
    p.add_argument("--variant", help="with --compare: the file's [variants.NAME]")
    p.add_argument("--path", action="append", type=name_and_path, metavar="NAME=PATH",
                   help="with --compare: set a [paths] entry (repeatable)")
    p.add_argument("--out", help="write decision_times.json (for compare --timings) and .md/.csv here")
    add_scene(p, "random_test5")
    p.add_argument("--decisions", type=positive, default=20)
    p.add_argument("--alone", action="store_true",
                   help="also time each policy in a process of its own, right after its turn in this one")
