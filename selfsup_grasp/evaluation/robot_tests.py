"""Robot tests in simulation: grasp success of a policy in the env, against the random policy
on the same scenes and seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfsup_grasp.env import TabletopGraspEnv
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.perception.roi import RoiSettings, union
from selfsup_grasp.policies.learned import LearnedPolicy
from selfsup_grasp.policies.random_policy import random_region_grasp
from selfsup_grasp.sim.scene import SceneSpec
from selfsup_grasp.trials import background_rng, learn_background


def grasp_outcomes(scene: str, trials: int, seed: int, policy: LearnedPolicy | None,
                   progress: bool = True) -> np.ndarray:
    """Success of one grasp per scene draw, seeds seed..seed+trials-1 (`policy` None: the random
    policy); the same seeds give the same scenes to every policy, so outcomes pair up."""
    from tqdm import tqdm

    env = TabletopGraspEnv(scene)
    spec = env.scene_spec
    background = learn_background(env.world, RoiSettings(), background_rng(seed))
    bounds = (spec.workspace.x, spec.workspace.y)
    outcomes = np.zeros(trials, bool)
    for i in tqdm(range(trials), desc=f"{spec.name}: {'learned' if policy else 'random'}", unit="try",
                  mininterval=1.0, leave=False, disable=not progress):
        obs, info = env.reset(seed=seed + i)
        _, regions = background.regions(obs["rgb"])
        rng = np.random.default_rng([seed, i, 3])
        if policy is None:
            grasp = random_region_grasp(rng, obs["depth"], spec.camera, bounds, [r.mask for r in regions])
        else:
            decision = policy.choose(rng, obs["rgb"], obs["depth"], info["intrinsics"], info["extrinsics"], bounds,
                                     union(regions, obs["depth"].shape))
            if decision is None:
                continue
            grasp = decision.grasp
        action = np.clip(np.array(grasp.action, np.float32), env.action_space.low, env.action_space.high)
        _, reward, *_ = env.step(action)
        outcomes[i] = reward > 0
    env.close()
    return outcomes


def learned_policy(model: str, rerank: bool = False, mode: str = "patch") -> LearnedPolicy:
    from selfsup_grasp.learning.train import load_model

    net, meta = load_model(model)
    return LearnedPolicy(net, meta["patch_px"], rerank=rerank, mode=mode)


def grasp_success(model: str, scenes: list[str], trials: int, seed: int, rerank: bool = False,
                  mode: str = "patch", random_baseline: bool = True, out: str | None = None,
                  progress: bool = True) -> list[tuple]:
    """One grasp per scene draw for the learned (and the random) policy; success rates."""
    learned = learned_policy(model, rerank, mode)
    name = f"learned ({mode}{', re-ranked' if rerank else ''})"
    rows = []
    for scene in scenes:
        spec = SceneSpec.load(scene)
        for policy_name, policy in [(name, learned)] + ([("random", None)] if random_baseline else []):
            wins = grasp_outcomes(scene, trials, seed, policy, progress)
            rows.append((spec.name, f"{spec.objects.count[0]}-{spec.objects.count[1]} {spec.objects.split}",
                         policy_name, str(Rate(int(wins.sum()), trials))))
    if out:
        write_table(Path(out), "grasp_success", ["scene", "objects", "policy", "success"], rows,
                    title=f"Grasp success of {model}, {trials} trials per scene, seeds {seed}..{seed + trials - 1}")
    return rows


def clutter_removal(model: str, scene: str, runs: int, seed: int, rerank: bool = True,
                    out: str | None = None) -> list[tuple]:
    """Clear a cluttered table with the learned policy: attempts until clear (or the scene's
    `max_attempts`), per run; what the paper reports (26 attempts for 10 objects)."""
    policy = learned_policy(model, rerank)
    env = TabletopGraspEnv(scene)
    spec = env.scene_spec
    background = learn_background(env.world, RoiSettings(), background_rng(seed))
    bounds = (spec.workspace.x, spec.workspace.y)
    rows = []
    for run in range(runs):
        obs, info = env.reset(seed=seed + run)
        objects, attempts, done = info["objects_left"], 0, False
        rng = np.random.default_rng([seed, run, 4])
        while not done:
            _, regions = background.regions(obs["rgb"])
            decision = policy.choose(rng, obs["rgb"], obs["depth"], info["intrinsics"], info["extrinsics"], bounds,
                                     union(regions, obs["depth"].shape))
            grasp = decision.grasp if decision else random_region_grasp(rng, obs["depth"], spec.camera, bounds, [])
            action = np.clip(np.array(grasp.action, np.float32), env.action_space.low, env.action_space.high)
            obs, _, terminated, truncated, info = env.step(action)
            attempts += 1
            done = terminated or truncated
        rows.append((run, objects, objects - info["objects_left"], attempts, "yes" if terminated else "no"))
    env.close()
    if out:
        write_table(Path(out), "clutter_removal", ["run", "objects", "removed", "attempts", "cleared"], rows,
                    title=f"Clutter removal with {model} on {scene}, seeds {seed}..{seed + runs - 1}")
    return rows


def clutter_summary(rows: list[tuple]) -> str:
    """One line over clutter-removal runs: tables cleared, mean attempts to clear, share removed."""
    cleared = [r[3] for r in rows if r[4] == "yes"]
    removed = sum(r[2] for r in rows) / max(1, sum(r[1] for r in rows))
    mean = f" in {np.mean(cleared):.1f} attempts on average" if cleared else ""
    return f"{len(cleared)}/{len(rows)} cleared{mean}, {100 * removed:.0f}% of objects removed"
