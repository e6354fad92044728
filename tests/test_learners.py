"""A fourth learner, added as ARCHITECTURE.md says, from one folder and one entry point
(`tests/fourth_learner/tinylearner/`: a data job on the pool, a store, a table kind, a command
group and a policy): the command line, `compare`, `ablate` and `bench policies` reach it without
an edit to any of them; and the registries' errors."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learning import registry as learners
from selfsup_grasp.policies import registry as policies

FOURTH = Path(__file__).parent / "fourth_learner"


def installed(site: Path) -> dict[str, str]:
    """An environment in which the tiny learner is installed as a package of its own would be:
    its folder on the path and its entry point in a distribution's metadata."""
    info = site / "tinylearner-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tinylearner\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[selfsup_grasp.learners]\ntiny = tinylearner.plugin\n")
    path = os.pathsep.join([str(site), str(FOURTH), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path}


def cli(env: dict[str, str], *args: str) -> str:
    run = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], env=env, capture_output=True, text=True)
    assert run.returncode == 0, f"selfsup-grasp {' '.join(args)}: {run.stderr[-2000:]}"
    return run.stdout


@pytest.mark.slow
def test_a_fourth_learner_from_one_folder_and_one_entry_point_reaches_every_command(tmp_path):
    env = installed(tmp_path / "site")
    assert "tiny" in cli(env, "--help") and "collect" in cli(env, "tiny", "--help")
    assert "tiny tries" not in cli(env, "--help")  # the registries name it; nothing else was edited

    # its data job, on two workers, resumable like every scene job
    data, net = tmp_path / "data", tmp_path / "net"
    first = cli(env, "tiny", "collect", "--out", str(data), "--scenes", "2", "--workers", "2")
    assert first.strip() == "tiny collect: 6 tries"
    assert cli(env, "tiny", "collect", "--out", str(data), "--scenes", "2") == first  # nothing to add
    model = cli(env, "tiny", "train", "--data", str(data), "--out", str(net)).split(": ", 1)[1].strip()

    # compare: its row, with its data's cost read through its plugin
    (tmp_path / "c.toml").write_text(f"""
name = "with a fourth learner"
thumbnails = 1
[[policies]]
name = "tiny learner"
spec = "tiny:{model}"
data = "{data}"
[[policies]]
name = "random"
spec = "random"
[[tables]]
scene = "exact_box_cylinder"
runs = 2
seed = 5000
kind = "single"
""")
    cli(env, "compare", str(tmp_path / "c.toml"), "--out", str(tmp_path / "compare"), "--quiet")
    with open(tmp_path / "compare" / "comparison.csv") as f:
        rows = {r["method"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"tiny learner", "random"}
    assert rows["tiny learner"]["training data"] == "6 tiny attempts"
    assert rows["tiny learner"]["success"].endswith("/2)") and not rows["tiny learner"]["success"].endswith("(0/2)")

    # ablate: its table kind, from a table file with its own section
    (tmp_path / "t.toml").write_text('table = "tiny_vs_random"\nvariant = "small"\n[tiny]\ntrials = 2\n')
    cli(env, "ablate", str(tmp_path / "t.toml"), "--out", str(tmp_path / "tables"), "--quiet")
    with open(tmp_path / "tables" / "tiny_vs_random" / "table.csv") as f:
        table = {r["policy"]: r["success"] for r in csv.DictReader(f)}
    assert set(table) == {"tiny", "random"} and table["tiny"].endswith("/2)")

    # bench: its policy's decision time
    bench = cli(env, "bench", "policies", "--policy", f"tiny:{model}", "--scene", "exact_box_cylinder",
                "--decisions", "2")
    assert f"tiny:{model}" in bench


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
    from selfsup_grasp.learning import model_files

    for blob, name in (({"format": "selfsup-grasp-model-1"}, "cnn"), ({"kind": "s4g"}, "s4g"),
                       ({"kind": "candidates:gpd12"}, "gpd")):
        model_files.write(tmp_path / f"{name}.pt", blob)
        assert learners.policy_for_model(tmp_path / f"{name}.pt") == name
