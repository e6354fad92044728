"""Does a scene settle the same whatever this process simulated before?

    python experiments/results/refactor_17/carry_over.py [SCENE SEED TARGET COUNT]

Settles scene TARGET (default: scene 115 of random_train5, seed 0) first, then again after each
of scenes 0..COUNT-1, once in the same physics client and once in a new one, and prints in how
many cases it rested differently. Run it under `MALLOC_PERTURB_=255` too: a result that moves
with the heap's contents reads memory it never wrote. See README.md ("The state that carried
over, found").
"""
import hashlib
import sys

from selfsup_grasp.pipeline.trials import settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World

scene, seed, target, count = (sys.argv[1:] + ["random_train5", "0", "115", "40"][len(sys.argv) - 1:])[:4]
seed, target, count = int(seed), int(target), int(count)
spec = SceneSpec.load(scene)


def digest(order: list[int]) -> str:
    world = World(spec)
    for index in order:
        settle_scene(world, seed, index)
    poses = world.object_poses()
    world.close()
    return hashlib.sha256(poses.tobytes()).hexdigest()[:12]


first = digest([target])
same_client = [k for k in range(count) if digest([k, target]) != first]
new_client = []
for k in range(count):
    world = World(spec)
    settle_scene(world, seed, k)
    world.close()
    if digest([target]) != first:
        new_client.append(k)
print(f"{scene} scene {target} (seed {seed}) settled first: {first}")
print(f"after scene k in the same client: {len(same_client)}/{count} differ {same_client}")
print(f"after scene k in a new client:   {len(new_client)}/{count} differ {new_client}")
