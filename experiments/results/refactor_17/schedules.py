"""Every scene-parallel job, long enough to meet the scenes that once carried state over, on
three schedules: one worker, two, and two Ray actors of a local Ray. Prints each result's
fingerprint per schedule; a job whose three agree is schedule-independent at this length.

    PYTHONPATH=. python experiments/results/refactor_17/schedules.py WORKDIR > schedules.json

The jobs: the demo campaign's first 1200 trials (scenes 0..119 of random_train5: scene 115 drew
random_urdfs/168 before it was redrawn), 120 scenes of `s4g/labels_small` (115 again), 30 pile
scenes of `s4g/labels_pile` (boxes, cylinders and capsules of many sizes, which the labeller's
cache once mixed up) and 120 scenes of GPD-style candidate labels (`gpd/labels_small`, 4 a scene).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from fingerprints import candidate_digest  # noqa: E402

SCHEDULES = {"1 worker": ["--workers", "1"], "2 workers": ["--workers", "2"],
             "2 Ray actors": ["--workers", "2", "--backend", "ray"]}


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], check=True, capture_output=True, text=True)


def main(work: Path) -> dict[str, dict[str, str]]:
    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
    from selfsup_grasp.learners.s4g.label_store import LabelStore

    work.mkdir(parents=True, exist_ok=True)
    (work / "pile.toml").write_text('name = "pile"\nscene = "pile_train"\nscenes = 30\nseed = 0\n'
                                    '[labels]\ngeometry = "amodal"\n')
    (work / "drop.toml").write_text('name = "drop"\nscene = "random_train5"\nscenes = 120\nseed = 0\n'
                                    '[labels]\ngeometry = "amodal"\n')
    (work / "gpd.toml").write_text('name = "gpd"\nscene = "random_train5"\nscenes = 120\nper_scene = 4\nseed = 0\n')
    prints: dict[str, dict[str, str]] = {}
    for name, options in SCHEDULES.items():
        out = work / name.replace(" ", "_")
        cli("collect", "demo", "--out", str(out / "demo"), "--trials", "1200", "--quiet", *options)
        with TrialStore.open(out / "demo" / DB_NAME, readonly=True) as store:
            prints.setdefault("demo campaign, 1200 trials (scenes 0..119)", {})[name] = store.fingerprint()
        for label_set in ("drop", "pile"):
            cli("s4g", "labels", str(work / f"{label_set}.toml"), "--out", str(out / label_set), "--quiet", *options)
            with LabelStore.open(out / label_set, readonly=True) as store:
                key = "S4G labels, 120 drop scenes" if label_set == "drop" else "S4G labels, 30 pile scenes"
                prints.setdefault(key, {})[name] = store.fingerprint()
        cli("gpd", "labels", str(work / "gpd.toml"), "--out", str(out / "gpd"), "--quiet", *options)
        prints.setdefault("GPD-style candidate labels, 120 scenes", {})[name] = candidate_digest(out / "gpd")
        print(f"{name}: done", file=sys.stderr, flush=True)
    return prints


if __name__ == "__main__":
    result = main(Path(sys.argv[1]))
    for job, by_schedule in result.items():
        print(f"{job}: {'the same on every schedule' if len(set(by_schedule.values())) == 1 else 'DIFFERS'}",
              file=sys.stderr)
    print(json.dumps(result, indent=1))
