"""A fourth learner, added as ARCHITECTURE.md says: a tiny trainer and policy registered from
here reach `compare` and `bench policies` without an edit to either; and the registries' errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners import registry as learners
from selfsup_grasp.policies import registry as policies
from selfsup_grasp.policies.base import Decision, Observation, Policy

DATA_FILE = "tiny_labels.json"


class TinyPolicy(Policy):
    """Grasps the middle of the biggest foreground region, at the angle its 'model' learnt."""

    def __init__(self, theta: float, shift: float = 0.0):
        super().__init__()
        self.theta, self.shift = theta, shift

    @classmethod
    def from_model(cls, path: str | Path, **options) -> "TinyPolicy":
        return cls(json.loads(Path(path).read_text())["theta"], **options)

    def act(self, observation: Observation) -> Decision:
        regions = [r for r in (observation.reachable(m) for m in observation.regions) if r.any()]
        if not regions:
            return Decision(None, reason="nothing in reach")
        rows, cols = np.nonzero(max(regions, key=np.sum))
        return Decision(observation.planar_grasp(float(cols.mean()) + self.shift, float(rows.mean()),
                                                 theta=self.theta), score=0.5)


def tiny_train(data: Path, out: Path) -> Path:
    """The tiny learner's training: the mean of its labels' angles; log.csv as every learner writes."""
    angles = json.loads((data / DATA_FILE).read_text())
    out.mkdir(parents=True, exist_ok=True)
    (out / "model.json").write_text(json.dumps({"theta": float(np.mean(angles))}))
    (out / "log.csv").write_text("epoch,seconds\n1,90\n")
    return out / "model.json"


def tiny_data_cost(folder: Path) -> learners.DataCost | None:
    if not (folder / DATA_FILE).is_file():
        return None
    return learners.DataCost(f"{len(json.loads((folder / DATA_FILE).read_text()))} tiny labels", 1.5)


@pytest.fixture
def tiny_learner(tmp_path):
    learners.learners(), policies.policies()  # our own plugins first, as any run would load them
    learners.register(learners.Learner("tiny", "a learner of the test's own", tiny_data_cost,
                                       lambda path: "tiny" if path.suffix == ".json" else None))
    policies.register("tiny", policies.PolicyEntry(f"{__name__}:TinyPolicy.from_model", "model file",
                                                   "the tiny learner's grasp"))
    data = tmp_path / "data"
    data.mkdir()
    (data / DATA_FILE).write_text(json.dumps([0.0, 0.2, 0.4]))
    try:
        yield data, tiny_train(data, tmp_path / "net")
    finally:
        del learners.LEARNERS["tiny"], policies.POLICIES["tiny"]


def test_a_fourth_learner_reaches_compare_and_bench_without_an_edit(tiny_learner, tmp_path):
    from selfsup_grasp.pipeline.bench import bench_policies
    from selfsup_grasp.pipeline.compare import CompareSpec, run_comparison

    data, model = tiny_learner
    assert learners.policy_for_model(model) == "tiny" and learners.data_cost(data).size == "3 tiny labels"
    (tmp_path / "c.toml").write_text(f"""
name = "with a fourth learner"
thumbnails = 1
[paths]
tiny = "{model}"
[[policies]]
name = "tiny learner"
spec = "tiny:{{tiny}}?shift=0.5"
data = "{data}"
model = "{{tiny}}"
[[policies]]
name = "random"
spec = "random"
[[tables]]
scene = "exact_box_cylinder"
runs = 2
seed = 5000
kind = "single"
""")
    run_comparison(CompareSpec.load(tmp_path / "c.toml"), tmp_path / "out", progress=False)
    with open(tmp_path / "out" / "comparison.csv") as f:
        rows = {r["method"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"tiny learner", "random"}
    tiny = rows["tiny learner"]
    assert tiny["success"].endswith("/2)") and not tiny["success"].endswith("(0/2)")  # the box's middle lifts
    assert (tiny["training data"], tiny["data collection (wall)"], tiny["training time"]) == (
        "3 tiny labels", "1.5 min", "1.5 min")
    [row] = bench_policies([f"tiny:{model}"], scene="exact_box_cylinder", frames=1, decisions=2)
    assert row["policy"] == f"tiny:{model}" and row["total_median"] >= row["processing_median"] > 0


def test_the_registries_name_what_they_do_not_know(tmp_path):
    (tmp_path / "x.bin").write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="no learner recognises this model file"):
        learners.policy_for_model(tmp_path / "x.bin")
    with pytest.raises(ConfigError, match="no learner recognises the data"):
        learners.data_cost(tmp_path)
    with pytest.raises(ConfigError, match="no learner provides privileged 'x-ray'"):
        learners.privileged_provider("x-ray")
    with pytest.raises(ValueError, match="registered already"):
        learners.register(learners.learners()["s4g"])
    with pytest.raises(ValueError, match="registered already"):
        policies.register("cnn", policies.policies()["cnn"])


def test_each_learner_recognises_its_own_model_files(tmp_path):
    import torch

    for blob, name in (({"format": "selfsup-grasp-model-1"}, "cnn"), ({"kind": "s4g"}, "s4g"),
                       ({"kind": "candidates:gpd12"}, "gpd")):
        torch.save(blob, tmp_path / f"{name}.pt")
        assert learners.policy_for_model(tmp_path / f"{name}.pt") == name
