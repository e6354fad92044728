"""Tuning probe: the standard protocol against a variant of it, paired from the same snapshots
with fresh contacts (`compare_protocols`), one process. The variant's fields are a JSON object of
`sim.grasp.GraspProtocol` fields:

    python variant_probe.py '{"squeeze_steps": 10}' 2000 random_train5 100
"""
import json
import sys
from collections import Counter
from dataclasses import replace

import numpy as np

from selfsup_grasp.pipeline.label_noise import compare_protocols
from selfsup_grasp.sim.grasp import PROTOCOL, PROTOCOLS
from selfsup_grasp.sim.scene import SceneSpec

fields, attempts, scene, seed = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
PROTOCOLS["variant"] = replace(PROTOCOL, **fields)
pairs = compare_protocols(SceneSpec.load(scene), "variant", attempts, 10, seed, progress=False, pool=1)
flips = Counter((a, b) for _, _, a, b in pairs.differences).most_common(3)
print(f"{sys.argv[1]} on {scene} seed {seed}: labels agree {pairs.agreement}; steps (median) "
      f"{np.median(pairs.steps['standard']):.0f} -> {np.median(pairs.steps['variant']):.0f}; "
      f"variant's label agrees with truth {pairs.noise['variant'].agreement}; most flips {flips}")
