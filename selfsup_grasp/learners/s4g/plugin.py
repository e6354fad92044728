"""S4G's registration: it trains on analytic label sets (the label store), its models are
`kind = "s4g"` files, its policies are the net's and its labels' two ceilings, and its oracle
asks the simulator floor for the labeller's frames on the complete scene."""

from __future__ import annotations

from pathlib import Path

from selfsup_grasp.learners.s4g import streams  # noqa: F401  (registers its random streams)
from selfsup_grasp.learning.registry import DataCost, Learner, register
from selfsup_grasp.policies.registry import PolicyEntry
from selfsup_grasp.policies.registry import register as register_policy

HERE = "selfsup_grasp.learners.s4g"
COMPLETE_FRAMES = "s4g-frames"
"""The privileged truth `s4g-oracle` reads: the labeller's frames on the complete scene."""
VERDICT = "s4g-verdict"
"""The privileged judge a campaign may name: the labeller's verdict on an executed grasp."""


def _label_store(folder: Path):
    """The label store in a folder, opened to read, or None where the folder holds none."""
    from selfsup_grasp.learners.s4g.label_store import LABEL_DB_NAME, LabelStore

    return LabelStore.open(folder, readonly=True) if (folder / LABEL_DB_NAME).is_file() else None


def label_set_cost(folder: Path) -> DataCost | None:
    if (store := _label_store(folder)) is None:
        return None
    with store:
        return DataCost(f"{len(store)} labelled scenes", store.wall_seconds / 60, store.workers_note)


def label_set_fingerprint(folder: Path) -> str | None:
    if (store := _label_store(folder)) is None:
        return None
    with store:
        return store.fingerprint()


def model_policy(path: Path) -> str | None:
    from selfsup_grasp.learning.model_files import field_of

    return "s4g" if field_of(path, "kind") == "s4g" else None


register(Learner("s4g", "S4G: a single-view PointNet++ trained on analytic 6-DoF labels of complete scenes",
                 label_set_cost, model_policy, fingerprint=label_set_fingerprint, tables=f"{HERE}.jobs.tables",
                 commands=f"{HERE}.commands",
                 privileged={COMPLETE_FRAMES: f"{HERE}.jobs.label_sets:complete_frames_provider",
                             VERDICT: f"{HERE}.jobs.label_sets:verdict_provider"}))
for name, entry in {
    "s4g": PolicyEntry(f"{HERE}.policy:S4GPolicy.from_model", "model file",
                       "S4G: PointNet++ grasps on the view cloud, Algorithm 1 (sort, collision check, NMS, sample)"),
    "s4g-oracle": PolicyEntry(f"{HERE}.policy:OraclePolicy", "none",
                              "privileged ceiling: the analytic labeller's best frame on the complete scene"),
    "analytic-view": PolicyEntry(f"{HERE}.policy:AnalyticViewPolicy", "none",
                                 "S4G's labeller on the observed cloud only (normals from the view): no net"),
}.items():
    register_policy(name, entry)
