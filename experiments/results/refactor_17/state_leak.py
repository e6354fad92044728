"""Does a scene settle the same after others were simulated in the same process?

    python experiments/results/refactor_17/state_leak.py loadonly|steptarget|stepother

Settles scene 115 of `random_train5` (seed 0) in a fresh process, then again in a new physics
client after each of scenes 0..29 was loaded (loadonly), settled and stepped 800 more steps
(stepother), or after scene 115 itself was stepped on (steptarget); prints the scenes after
which scene 115 rested differently. See README.md ("The state that carries over").
"""
import sys
from dataclasses import replace

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.pipeline.trials import settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World

spec = SceneSpec.load("random_train5")
target = 115
mode = sys.argv[1]


def poses():
    w = World(spec)
    settle_scene(w, 0, target)
    p = w.object_poses()
    w.close()
    return p[:, :3]


ref = poses()
bad = []
nostep = replace(spec, physics=replace(spec.physics, settle_steps=0))
for s in range(30):
    if mode == "loadonly":
        w = World(nostep)
        w.sample_scene(seeding.SCENE.rng(0, s))
    elif mode == "steptarget":  # step the target scene itself longer
        w = World(spec)
        settle_scene(w, 0, target)
        w.step(800)
    elif mode == "stepother":
        w = World(spec)
        settle_scene(w, 0, s)
        w.step(800)
    w.close()
    if np.abs(poses() - ref).max() > 0:
        bad.append(s)
print(mode, bad)
