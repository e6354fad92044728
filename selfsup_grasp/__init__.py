"""selfsup-grasp: Pinto & Gupta's self-supervised grasp learner in PyBullet.

Importing the package registers the Gymnasium envs:
`selfsup_grasp/TabletopGrasp-v0` (planar x, y, theta) and
`selfsup_grasp/TabletopGrasp6DoF-v0` (SE(3) grasp poses).
"""

import gymnasium

__version__ = "0.1.0"

gymnasium.register(id="selfsup_grasp/TabletopGrasp-v0", entry_point="selfsup_grasp.env:TabletopGraspEnv")
gymnasium.register(id="selfsup_grasp/TabletopGrasp6DoF-v0", entry_point="selfsup_grasp.env:TabletopGrasp6DoFEnv")
