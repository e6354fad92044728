"""Pinto-Gupta's registration: it trains on campaigns (the trial store), its models are
`selfsup-grasp-model-1` files, and its policies are the CNN's and the paper's baselines'."""

from __future__ import annotations

from pathlib import Path

from selfsup_grasp.learners.pinto_gupta import streams  # noqa: F401  (registers its random streams)
from selfsup_grasp.learning.registry import DataCost, Learner, register
from selfsup_grasp.policies.registry import PolicyEntry
from selfsup_grasp.policies.registry import register as register_policy

HERE = "selfsup_grasp.learners.pinto_gupta"


def _trial_store(folder: Path):
    """The campaign's trial store in a folder, opened to read, or None where the folder holds none."""
    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore

    return TrialStore.open(folder / DB_NAME, readonly=True) if (folder / DB_NAME).is_file() else None


def campaign_cost(folder: Path) -> DataCost | None:
    if (store := _trial_store(folder)) is None:
        return None
    with store:
        return DataCost(f"{store.count()} trials", store.wall_seconds / 60, store.workers_note)


def campaign_fingerprint(folder: Path) -> str | None:
    if (store := _trial_store(folder)) is None:
        return None
    with store:
        return store.fingerprint()


def model_policy(path: Path) -> str | None:
    from selfsup_grasp.learning.model_files import field_of

    return "cnn" if field_of(path, "format") == "selfsup-grasp-model-1" else None


register(Learner("pinto_gupta", "the 18-head patch CNN trained on its own planar trials (Pinto & Gupta 2016)",
                 campaign_cost, model_policy, fingerprint=campaign_fingerprint, tables=f"{HERE}.jobs.tables",
                 commands=f"{HERE}.commands"))
for name, entry in {
    "cnn": PolicyEntry(f"{HERE}.policy:CnnPolicy.from_model", "model file",
                       "the patch CNN's best (patch, angle) in the reachable ROI"),
    "cnn-prior": PolicyEntry(f"{HERE}.policy:PriorSamplingPolicy.from_model", "model file",
                             "a stage-k trial: (patch, angle) drawn in proportion to the CNN's prior"),
    "svm": PolicyEntry(f"{HERE}.baselines:SvmPolicy", "folder",
                       "HoG + 18 linear SVMs scoring 800 patches x 18 angles (a `baselines --out` folder)"),
    "knn": PolicyEntry(f"{HERE}.baselines:KnnPolicy", "folder",
                       "HoG + kNN within the angle class, scoring 800 patches x 18 angles"),
    "heuristic": PolicyEntry(f"{HERE}.baselines:HeuristicPolicy", "none",
                             "grasp across the smallest width (PCA) of a holdable foreground region"),
}.items():
    register_policy(name, entry)
