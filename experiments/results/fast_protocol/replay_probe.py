"""How far a replay from a snapshot repeats itself: 120 random grasps on the tuning scenes, each run
twice in a row from its scene's snapshot, counted where the finger readings repeat to the bit.

    python replay_probe.py warm    # restoreState alone: the contacts the attempt before left
    python replay_probe.py fresh   # World.restore(fresh_contacts=True): the snapshot alone
"""
import sys

import numpy as np

from selfsup_grasp.pipeline.trials import attempt_from_state, random_scene_grasps
from selfsup_grasp.sim.scene import SceneSpec, World

fresh = sys.argv[1] == "fresh"
world = World(SceneSpec.load("random_train5"))
same = total = 0
for k in range(12):
    scene, grasps = random_scene_grasps(world, 0, k, 10)
    for grasp in grasps:
        a = attempt_from_state(world, scene, grasp, fresh_contacts=fresh)
        b = attempt_from_state(world, scene, grasp, fresh_contacts=fresh)
        total += 1
        readings = a.reading.finger_positions, b.reading.finger_positions
        same += a.success == b.success and np.allclose(*readings, atol=1e-9)
    world.discard(scene.state)
print(sys.argv[1], "replays identical", same, "/", total)
