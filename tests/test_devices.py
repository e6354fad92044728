"""Where the nets run: `--device auto|cpu|cuda`, a clear error for CUDA where there is none."""

import os

import pytest
import torch

from selfsup_grasp.cli import main
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learning import devices


@pytest.fixture(autouse=True)
def keep_environment(monkeypatch):
    monkeypatch.delenv(devices.DEVICE_ENV, raising=False)


def test_auto_is_cuda_where_present_else_the_cpu():
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert devices.resolve("auto").type == expected and devices.current().type == expected
    assert devices.use("cpu").type == "cpu" and os.environ[devices.DEVICE_ENV] == "cpu"  # workers inherit it
    assert devices.current().type == "cpu"
    with pytest.raises(ConfigError, match="is not one of auto, cpu, cuda"):
        devices.resolve("tpu")


def test_to_moves_tensors_inside_what_holds_them():
    batch = (torch.zeros(2), {"a": [torch.ones(1)], "b": None}, 3)
    moved = devices.to(batch, torch.device("cpu"))
    assert isinstance(moved, tuple) and moved[1]["b"] is None and moved[2] == 3
    assert moved[0] is batch[0]  # on the device already: the very tensor, so CPU results cannot change


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_cuda_where_there_is_none_is_a_clear_error(capsys):
    for command in (["train", "--data", "x", "--out", "y"], ["grasp", "--policy", "random", "--scene", "random_test1"],
                    ["compare", "experiments/compare/quick.toml", "--out", "z"]):
        assert main([*command, "--device", "cuda"]) == 2
        assert "--device cuda: no CUDA device here" in capsys.readouterr().err
