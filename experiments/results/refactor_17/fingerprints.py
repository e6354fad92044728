"""Fingerprints of every kind of result, recomputed from scratch by the command line of whichever
selfsup-grasp is first on PYTHONPATH: a refactor that changes none of them changed no result.

    PYTHONPATH=<tree> python experiments/results/refactor_17/fingerprints.py WORKDIR [POOL...] > prints.json

POOL (e.g. `--workers 2` or `--workers 2 --backend ray`) goes to every job that runs scenes on
the worker pool: the same prints on any pool. `--first N` stops after the first N prints (the
test suite runs it with 1: the demo campaign's).

It collects the demo campaign's first 40 trials, trains a CNN on them (2 epochs), collects a
stage-1 campaign with that CNN's prior, builds a novel-object test set with oracle replays, labels
4 S4G scenes and trains S4G 2 epochs on them,
labels 3 scenes of GPD-style candidates and trains a classifier 2 epochs, and runs a small
comparison of six policies; then prints a hash of each (timings excluded).
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], check=True, capture_output=True, text=True)


def digest(*parts: object) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def data_print(folder: Path, kind: str) -> str:
    """A folder's training data as its learner fingerprints it (the registry), or, in a tree
    from before the registry could (1f7a7d2 and older), by the store class of that tree. Which
    tree is asked of the package on the path (an editable install would lend a missing module)."""
    import importlib

    import selfsup_grasp

    if (Path(selfsup_grasp.__file__).parent / "learning" / "registry.py").is_file():
        return importlib.import_module("selfsup_grasp.learning.registry").data_fingerprint(folder)
    module, name = {"labels": ("selfsup_grasp.data.label_store", "LabelStore"),
                    "candidates": ("selfsup_grasp.data.candidate_store", "CandidateStore")}[kind]
    with getattr(importlib.import_module(module), name).open(folder, readonly=True) as store:
        return store.fingerprint()


def weights(path: Path) -> str:
    try:  # a data-only model file (issue 48); this script also checks commits from before it
        blob = importlib.import_module("selfsup_grasp.learning.model_files").read(path)
    except (ImportError, AttributeError, ValueError):  # our own file, just made, in the old pickle format
        blob = torch.load(path, map_location="cpu", weights_only=False)
    state = blob.get("state_dict") or blob.get("state")
    return digest(*((k, v.numpy().tobytes()) for k, v in sorted(state.items())))


def log(path: Path) -> str:
    with open(path) as f:
        rows = [{k: v for k, v in r.items() if "second" not in k and not k.endswith("_per_s")}
                for r in csv.DictReader(f)]
    return digest(rows)


def main(work: Path, pool: list[str], first: int | None = None) -> dict[str, str]:
    """Every fingerprint (or the `first` few, each made from nothing), in the order below."""
    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore

    work.mkdir(parents=True, exist_ok=True)
    prints = {}
    cli("collect", "demo", "--out", str(work / "demo"), "--trials", "40", *pool, "--quiet")
    with TrialStore.open(work / "demo" / DB_NAME, readonly=True) as store:
        prints["demo campaign, 40 trials"] = store.fingerprint()
    if first is not None and len(prints) >= first:
        return prints
    cli("train", "--data", str(work / "demo"), "--out", str(work / "cnn"), "--epochs", "2", "--quiet")
    prints["CNN trained 2 epochs: weights"] = weights(work / "cnn" / "model.pt")
    prints["CNN trained 2 epochs: log"] = log(work / "cnn" / "log.csv")
    if first is not None and len(prints) >= first:
        return prints
    prior = f"cnn-prior:{work / 'cnn' / 'model.pt'}?samples=200"
    (work / "stage1.toml").write_text(f'name = "stage1"\nscene = "random_train5"\ntrials = 20\ntrials_per_scene = 10\n'
                                      f'seed = 11\nstage = 1\npolicy = "{prior}"\n')
    cli("collect", str(work / "stage1.toml"), "--out", str(work / "stage1"), *pool, "--quiet")
    with TrialStore.open(work / "stage1" / DB_NAME, readonly=True) as store:
        prints["stage-1 campaign, 20 trials by the CNN's prior"] = store.fingerprint()
    if first is not None and len(prints) >= first:
        return prints
    (work / "novel.toml").write_text('name = "novel"\nscene = "random_test1"\ntrials = 60\ntrials_per_scene = 2\n'
                                     'seed = 9\nsplit = "test"\n')
    cli("testset", str(work / "novel.toml"), "--out", str(work / "test"), "--size", "20", "--oracle-points", "4",
        *pool, "--quiet")
    oracle = np.load(work / "test" / "oracle.npz")
    prints["test set of 20 points, oracle replays at 4"] = digest(
        json.loads((work / "test" / "testset.json").read_text())["trial_ids"], oracle["trial_id"].tobytes(),
        oracle["success"].tobytes())
    if first is not None and len(prints) >= first:
        return prints
    (work / "s4g.toml").write_text('name = "tiny"\nscene = "random_train1to10"\nscenes = 4\nseed = 3\n')
    cli("s4g", "labels", str(work / "s4g.toml"), "--out", str(work / "s4g"), *pool, "--quiet")
    prints["S4G label set, 4 scenes"] = data_print(work / "s4g", "labels")
    if first is not None and len(prints) >= first:
        return prints
    cli("s4g", "train", "--labels", str(work / "s4g"), "--out", str(work / "s4g_net"), "--epochs", "2", "--quiet")
    prints["S4G trained 2 epochs: weights"] = weights(work / "s4g_net" / "model.pt")
    prints["S4G trained 2 epochs: log"] = log(work / "s4g_net" / "log.csv")
    if first is not None and len(prints) >= first:
        return prints
    (work / "gpd.toml").write_text('name = "tiny"\nscene = "random_train5"\nscenes = 4\nper_scene = 4\nseed = 0\n')
    cli("gpd", "labels", str(work / "gpd.toml"), "--out", str(work / "gpd"), *pool, "--quiet")
    prints["candidate labels, 4 scenes (the store's fingerprint)"] = data_print(work / "gpd", "candidates")
    if first is not None and len(prints) >= first:
        return prints
    cli("gpd", "train", "--labels", str(work / "gpd"), "--kind", "gpd3", "--out", str(work / "gpd3"), "--epochs", "2")
    prints["GPD-style classifier 2 epochs: weights"] = weights(work / "gpd3" / "model.pt")
    if first is not None and len(prints) >= first:
        return prints
    (work / "compare.toml").write_text(f"""name = "fingerprint comparison"
thumbnails = 1
[[policies]]
name = "random"
spec = "random"
[[policies]]
name = "random SE(3)"
spec = "random-pose"
[[policies]]
name = "heuristic"
spec = "heuristic"
[[policies]]
name = "CNN"
spec = "cnn:{work / 'cnn' / 'model.pt'}?rerank=1"
[[policies]]
name = "S4G"
spec = "s4g:{work / 's4g_net' / 'model.pt'}"
[[policies]]
name = "GPD-style"
spec = "gpd:{work / 'gpd3' / 'model.pt'}"
[[tables]]
scene = "clutter_test5"
runs = 1
seed = 7000
[[tables]]
scene = "random_test1"
runs = 4
seed = 5000
kind = "single"
""")
    cli("compare", str(work / "compare.toml"), "--out", str(work / "compare"), *pool, "--quiet")
    with open(work / "compare" / "comparison.csv") as f:
        rows = [{k: v for k, v in r.items() if " ms " not in k} for r in csv.DictReader(f)]
    prints["comparison of six policies: results (timings excluded)"] = digest(rows)
    prints["comparison: taxonomy"] = digest((work / "compare" / "taxonomy.csv").read_text())
    return prints


if __name__ == "__main__":
    args = sys.argv[2:]
    first = int(args.pop(args.index("--first") + 1)) if "--first" in args else None
    args = [a for a in args if a != "--first"]
    print(json.dumps(main(Path(sys.argv[1]), args or ["--workers", "1"], first), indent=1))
