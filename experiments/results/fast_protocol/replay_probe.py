import sys, numpy as np, pybullet as pb
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.pipeline.trials import random_scene_grasps, attempt_from_state
mode = sys.argv[1]
world = World(SceneSpec.load("random_train5"))
orig_restore = world.restore
def restore(state):
    orig_restore(state)
    if mode == "refilter":
        for body in [world.table, world.floor, world.gripper.body, *(o.body for o in world.objects)]:
            for link in range(-1, pb.getNumJoints(body, physicsClientId=world.client)):
                pb.setCollisionFilterGroupMask(body, link, 1, -1, physicsClientId=world.client)
world.restore = restore
same = total = 0
for k in range(12):
    scene, grasps = random_scene_grasps(world, 0, k, 10)
    for j, g in enumerate(grasps):
        a = attempt_from_state(world, scene, g)
        b = attempt_from_state(world, scene, g)
        total += 1
        same += (a.success == b.success) and np.allclose(a.reading.finger_positions, b.reading.finger_positions, atol=1e-9)
    world.discard(scene.state)
print(mode, "replays identical", same, "/", total)
