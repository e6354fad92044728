"""The GPD-style learners' registration: they train on physical candidate labels, their models
are `kind = "candidates:..."` files, their policy classifies sampled candidates."""

from __future__ import annotations

from pathlib import Path

from selfsup_grasp.learners.gpd import streams  # noqa: F401  (registers its random streams)
from selfsup_grasp.learning.registry import DataCost, Learner, register
from selfsup_grasp.policies.registry import PolicyEntry
from selfsup_grasp.policies.registry import register as register_policy


def _candidate_store(folder: Path):
    """The candidate store in a folder, opened to read, or None where the folder holds none."""
    from selfsup_grasp.learners.gpd.candidate_store import CandidateStore

    return CandidateStore.open(folder, readonly=True) if (folder / CandidateStore.FILE_NAME).is_file() else None


def candidate_labels_cost(folder: Path) -> DataCost | None:
    if (store := _candidate_store(folder)) is None:
        return None
    with store:
        return DataCost(f"{store.candidates()} executed candidates", store.wall_seconds / 60, store.workers_note)


def candidate_labels_fingerprint(folder: Path) -> str | None:
    if (store := _candidate_store(folder)) is None:
        return None
    with store:
        return store.fingerprint()


def model_policy(path: Path) -> str | None:
    from selfsup_grasp.learning.model_files import field_of

    kind = field_of(path, "kind")
    return "gpd" if isinstance(kind, str) and kind.startswith("candidates:") else None


register(Learner("gpd", "GPD- and PointNetGPD-style classifiers of candidates sampled on the view cloud",
                 candidate_labels_cost, model_policy, fingerprint=candidate_labels_fingerprint,
                 commands="selfsup_grasp.learners.gpd.commands"))
register_policy("gpd", PolicyEntry("selfsup_grasp.learners.gpd.policy:CandidatePolicy.from_model", "model file",
                                   "GPD / PointNetGPD style: candidates on the view cloud, the classifier's best "
                                   "(3 or 12 channel images, or points)"))
