"""Per-round grasp success, paired: S4G + 3 stages against S4G on the same pile and packed rounds
(GIGA protocol), or any two methods' cells: `python paired_gsr.py [BASE MINE]` (cell folder names
under runs/giga_small/cells). Run from the repository root after
`selfsup-grasp compare experiments/compare/giga_small.toml --out runs/giga_small`; output in paired_gsr.txt."""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon


def rounds(cell):
    out = {}
    for f in Path(cell).glob("*.json"):
        e = json.loads(f.read_text())["episode"]
        attempts = [a for a in e["attempts"] if a.get("executed", True)] if isinstance(e["attempts"], list) else []
        wins = sum(bool(a.get("success")) for a in attempts)
        out[int(f.stem)] = (wins, len(attempts))
    return out


for table in ("pile_test_9000_clutter", "packed_test_9000_clutter"):
    first, second = sys.argv[1:3] if len(sys.argv) > 2 else ("s4g", "s4g_3_stages_of_physical_self_supervision")
    base = rounds(f"runs/giga_small/cells/{first}/{table}")
    mine = rounds(f"runs/giga_small/cells/{second}/{table}")
    keys = [k for k in sorted(set(base) & set(mine)) if base[k][1] and mine[k][1]]
    a = np.array([base[k][0] / base[k][1] for k in keys])
    b = np.array([mine[k][0] / mine[k][1] for k in keys])
    p = wilcoxon(b, a, zero_method="zsplit").pvalue
    change = f"{100*a.mean():.1f} -> {100*b.mean():.1f} ({100*(b-a).mean():+.1f})"
    print(table, len(keys), f"per-round grasp success {change}, "
          f"Wilcoxon p = {p:.3g}", "pooled", sum(base[k][0] for k in base), sum(base[k][1] for k in base),
          sum(mine[k][0] for k in mine), sum(mine[k][1] for k in mine))
