"""Scene 115 of random_train5 settled after each of 30 grasp tasks on other scenes, on the
worker pool: with each task in a fork of the prepared worker (the default), and without.

    python experiments/results/refactor_17/fork_probe.py WORKERS [nofork]
"""
import sys, numpy as np
from selfsup_grasp.pipeline.workers import map_tasks, Pool
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.pipeline.trials import settle_scene, random_attempts
class W:
    def __init__(self, scene): self.world = World(SceneSpec.load(scene))
    def run(self, task):
        kind, s = task
        if kind == "attempts":
            for a in random_attempts(self.world, 0, 1, 4, first_scene=s): pass
            return task, None
        settle_scene(self.world, 0, s); return task, self.world.object_poses()
    def close(self): self.world.close()
if __name__ == "__main__":
  tasks = [t for s in range(30) for t in (("attempts", s), ("settle", 115))]
  pool = Pool(int(sys.argv[1]), one_here=False, fork_each_task=len(sys.argv) < 3)
  out = list(map_tasks(W, "random_train5", tasks, pool))
  poses = [p for (k, s), p in out if k == "settle"]
  print("settles", len(poses), "distinct", len({p.tobytes() for p in poses}), poses[0][:, :3].sum())
