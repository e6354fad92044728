"""The `selfsup-grasp` command line: one subcommand per job.

Every command that produces results writes them under its `--out` folder (tables as
Markdown + CSV, pictures as PNG) and prints a short summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from selfsup_grasp.config import ConfigError, to_dict
from selfsup_grasp.sim.scene import SceneSpec, World


def _scene(name: str) -> SceneSpec:
    return SceneSpec.load(name)


def cmd_labels(args: argparse.Namespace) -> int:
    """Label noise: random grasps at objects, gripper-sensed label against simulator truth."""
    from selfsup_grasp.evaluation.label_noise import LabelNoise
    from selfsup_grasp.evaluation.tables import write_table
    from selfsup_grasp.trials import random_attempts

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
    from selfsup_grasp.trials import random_attempts, settle_scene
    from selfsup_grasp.viz import GREEN, RED, draw_grasp, save_rgb

    scene = _scene(args.scene)
    world = World(scene)
    image = settle_scene(world, args.seed, 0).frame.rgb.copy()
    attempts = list(random_attempts(world, args.seed, 1, args.attempts))
    for attempt in attempts:
        o = attempt.outcome
        draw_grasp(image, scene.camera, o.pose.position, o.pose.rotation, GREEN if o.success else RED,
                   world.gripper.spec)
    world.close()
    path = save_rgb(args.out, image, scale=2)
    wins = sum(a.outcome.success for a in attempts)
    print(f"{path}: {len(attempts)} grasps drawn, {wins} succeeded (green), {len(attempts) - wins} failed (red)")
    return 0


def cmd_bench_sim(args: argparse.Namespace) -> int:
    from selfsup_grasp.bench import bench_sim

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


def cmd_demo(args: argparse.Namespace) -> int:
    """The quick start: a small label-noise run and a picture of grasps, under --out."""
    out = Path(args.out)
    start = time.perf_counter()
    cmd_picture(argparse.Namespace(scene=args.scene, seed=args.seed, attempts=12, out=out / "grasps.png"))
    cmd_labels(argparse.Namespace(scene=args.scene, seed=args.seed, attempts=args.attempts, per_scene=10,
                                  out=out))
    (out / "scene.json").write_text(json.dumps(to_dict(_scene(args.scene)), indent=2))
    print(f"demo done in {time.perf_counter() - start:.0f} s: see {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selfsup-grasp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def scene_arg(p: argparse.ArgumentParser, default: str = "random_train5") -> None:
        p.add_argument("--scene", default=default, help="scene TOML, or a name in envs/ (default %(default)s)")
        p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("demo", help="quick start: random grasps, label noise and a picture")
    scene_arg(p)
    p.add_argument("--attempts", type=_positive, default=200)
    p.add_argument("--out", default="runs/demo")
    p.set_defaults(func=cmd_demo)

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

    bench = sub.add_parser("bench", help="benchmarks that print figures").add_subparsers(dest="what", required=True)
    p = bench.add_parser("sim", help="grasp attempts/s with and without scene reuse; render time")
    scene_arg(p)
    p.add_argument("--scenes", type=_positive, default=10)
    p.add_argument("--per-scene", type=_positive, default=10)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_sim)
    return parser


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"selfsup-grasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("selfsup-grasp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
