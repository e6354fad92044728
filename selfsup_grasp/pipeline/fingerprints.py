"""Fingerprints of every kind of result, each made from nothing through the command line: a
refactor that changes none of them changed no result (`selfsup-grasp fingerprints WORK`).

It collects the demo campaign's first 40 trials, trains a CNN on them (2 epochs), collects a
stage-1 campaign with that CNN's prior, builds a novel-object test set with oracle replays, labels
4 S4G scenes and trains S4G 2 epochs on them, labels 4 scenes of GPD-style candidates and trains a
classifier 2 epochs, and runs a small comparison of six policies; then hashes each (timings
excluded). With `tree`, the jobs run on another checkout's package (`PYTHONPATH=tree`) and are
fingerprinted by this one's, so two commits are measured by the same yardstick.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from selfsup_grasp.core.files import Digest


def digest(*parts: object) -> str:
    return Digest(repr(parts)).hex(16)


def weights(path: Path) -> str:
    """A model file's weights, to the bit (read as data: `model_files`)."""
    from selfsup_grasp.learning.model_files import read

    blob = read(path)
    state = blob.get("state_dict") or blob.get("state")
    return digest(*((k, v.numpy().tobytes()) for k, v in sorted(state.items())))


def log(path: Path) -> str:
    """A training log without its timings."""
    with open(path) as f:
        rows = [{k: v for k, v in r.items() if "second" not in k and not k.endswith("_per_s")}
                for r in csv.DictReader(f)]
    return digest(rows)


class _Enough(Exception):
    """The first N prints are made."""


def fingerprints(work: Path, pool: list[str], first: int | None = None, tree: Path | None = None) -> dict[str, str]:
    """Every fingerprint (or the `first` few, each made from nothing), in the order below."""
    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
    from selfsup_grasp.learning.registry import data_fingerprint

    env = os.environ | ({"PYTHONPATH": str(tree)} if tree else {})
    prints: dict[str, str] = {}

    def cli(*args: str) -> None:
        subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], check=True, capture_output=True,
                       text=True, env=env)

    def put(name: str, value: str) -> None:
        prints[name] = value
        if first is not None and len(prints) >= first:
            raise _Enough

    def store_print(folder: Path) -> str:
        with TrialStore.open(folder / DB_NAME, readonly=True) as store:
            return store.fingerprint()

    work.mkdir(parents=True, exist_ok=True)
    try:
        cli("collect", "demo", "--out", str(work / "demo"), "--trials", "40", *pool, "--quiet")
        put("demo campaign, 40 trials", store_print(work / "demo"))
        cli("train", "--data", str(work / "demo"), "--out", str(work / "cnn"), "--epochs", "2", "--quiet")
        prints["CNN trained 2 epochs: weights"] = weights(work / "cnn" / "model.pt")
        put("CNN trained 2 epochs: log", log(work / "cnn" / "log.csv"))
        prior = f"cnn-prior:{work / 'cnn' / 'model.pt'}?samples=200"
        (work / "stage1.toml").write_text(f'name = "stage1"\nscene = "random_train5"\ntrials = 20\n'
                                          f'trials_per_scene = 10\nseed = 11\nstage = 1\npolicy = "{prior}"\n')
        cli("collect", str(work / "stage1.toml"), "--out", str(work / "stage1"), *pool, "--quiet")
        put("stage-1 campaign, 20 trials by the CNN's prior", store_print(work / "stage1"))
        (work / "novel.toml").write_text('name = "novel"\nscene = "random_test1"\ntrials = 60\n'
                                         'trials_per_scene = 2\nseed = 9\nsplit = "test"\n')
        cli("testset", str(work / "novel.toml"), "--out", str(work / "test"), "--size", "20", "--oracle-points", "4",
            *pool, "--quiet")
        oracle = np.load(work / "test" / "oracle.npz")
        put("test set of 20 points, oracle replays at 4", digest(
            json.loads((work / "test" / "testset.json").read_text())["trial_ids"], oracle["trial_id"].tobytes(),
            oracle["success"].tobytes()))
        (work / "s4g.toml").write_text('name = "tiny"\nscene = "random_train1to10"\nscenes = 4\nseed = 3\n')
        cli("s4g", "labels", str(work / "s4g.toml"), "--out", str(work / "s4g"), *pool, "--quiet")
        put("S4G label set, 4 scenes", data_fingerprint(work / "s4g"))
        cli("s4g", "train", "--labels", str(work / "s4g"), "--out", str(work / "s4g_net"), "--epochs", "2", "--quiet")
        prints["S4G trained 2 epochs: weights"] = weights(work / "s4g_net" / "model.pt")
        put("S4G trained 2 epochs: log", log(work / "s4g_net" / "log.csv"))
        (work / "gpd.toml").write_text('name = "tiny"\nscene = "random_train5"\nscenes = 4\nper_scene = 4\nseed = 0\n')
        cli("gpd", "labels", str(work / "gpd.toml"), "--out", str(work / "gpd"), *pool, "--quiet")
        put("candidate labels, 4 scenes (the store's fingerprint)", data_fingerprint(work / "gpd"))
        cli("gpd", "train", "--labels", str(work / "gpd"), "--kind", "gpd3", "--out", str(work / "gpd3"),
            "--epochs", "2")
        put("GPD-style classifier 2 epochs: weights", weights(work / "gpd3" / "model.pt"))
        (work / "compare.toml").write_text(COMPARISON.format(cnn=work / "cnn" / "model.pt",
                                                             s4g=work / "s4g_net" / "model.pt",
                                                             gpd=work / "gpd3" / "model.pt"))
        cli("compare", str(work / "compare.toml"), "--out", str(work / "compare"), *pool, "--quiet")
        with open(work / "compare" / "comparison.csv") as f:
            rows = [{k: v for k, v in r.items() if " ms " not in k} for r in csv.DictReader(f)]
        prints["comparison of six policies: results (timings excluded)"] = digest(rows)
        put("comparison: taxonomy", digest((work / "compare" / "taxonomy.csv").read_text()))
    except _Enough:
        pass
    return prints


COMPARISON = """name = "fingerprint comparison"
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
spec = "cnn:{cnn}?rerank=1"
[[policies]]
name = "S4G"
spec = "s4g:{s4g}"
[[policies]]
name = "GPD-style"
spec = "gpd:{gpd}"
[[tables]]
scene = "clutter_test5"
runs = 1
seed = 7000
[[tables]]
scene = "random_test1"
runs = 4
seed = 5000
kind = "single"
"""
