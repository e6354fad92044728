"""Model files hold only data: every loader refuses a pickle by name without opening it (a
malicious one runs nothing), `convert-model --trust` is the one way in for an old file and keeps
every weight bit, and a damaged or foreign file is one line naming it."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.gpd.model import load_classifier, make_net, save_classifier
from selfsup_grasp.learners.pinto_gupta.baselines import HogModels
from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet, load_alexnet_convs
from selfsup_grasp.learners.pinto_gupta.train import load_model as load_cnn
from selfsup_grasp.learners.pinto_gupta.train import save_model as save_cnn
from selfsup_grasp.learners.s4g.net import S4GNet
from selfsup_grasp.learners.s4g.train import load_model as load_s4g
from selfsup_grasp.learners.s4g.train import save_model as save_s4g
from selfsup_grasp.learning import model_files
from selfsup_grasp.learning.training import TrainingRun


class Payload:
    """What a stranger's pickle may hold: unpickling it runs a shell command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def evil_files(folder: Path) -> dict[str, Path]:
    """A malicious file in each pickle form an old model file took."""
    marker = folder / "ran"
    blob = {"format": "selfsup-grasp-model-1", "kind": "s4g", "payload": Payload(marker)}
    files = {"torch zip": folder / "zip.pt", "raw pickle": folder / "raw.pt", "joblib": folder / "hog_models.joblib"}
    torch.save(blob, files["torch zip"])
    files["raw pickle"].write_bytes(pickle.dumps(blob))
    import joblib

    joblib.dump(blob, files["joblib"])
    return files


LOADERS = {
    "planar CNN": load_cnn,
    "S4G": load_s4g,
    "GPD-style": load_classifier,
    "AlexNet weights": lambda path: load_alexnet_convs(GraspNet("paper"), str(path)),
    "any model (policy_for_model)": lambda path: __import__(
        "selfsup_grasp.learning.registry", fromlist=["policy_for_model"]).policy_for_model(path),
}


@pytest.mark.parametrize("loader", list(LOADERS))
def test_a_malicious_pickle_runs_nothing_in_any_loader(tmp_path, loader):
    for form, path in evil_files(tmp_path).items():
        with pytest.raises(model_files.LegacyModelFile, match=f"{path}: .*old pickle format.*convert-model"):
            LOADERS[loader](path)
        assert not (tmp_path / "ran").exists(), f"{loader} ran the {form} file's code"


def test_a_malicious_pickle_runs_nothing_as_hog_baselines_or_a_checkpoint(tmp_path):
    files = evil_files(tmp_path)
    with pytest.raises(model_files.LegacyModelFile, match="hog_models.joblib: HoG baselines in the old pickle"):
        HogModels.load(tmp_path)
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    os.replace(files["torch zip"], run_folder / "checkpoint.pt")
    with pytest.raises(model_files.LegacyModelFile, match="checkpoint.pt: this training checkpoint is in the old"):
        TrainingRun(run_folder, {"a": 1}, seed=0, threads=1, progress=False).resume(model=torch.nn.Linear(1, 1))
    assert not (tmp_path / "ran").exists()


def test_the_cli_names_a_malicious_model_and_runs_none_of_it(tmp_path, cli):
    path = evil_files(tmp_path)["torch zip"]
    result = cli("grasp", "--policy", f"cnn:{path}", "--scene", "random_test1", "--trials", "1",
                 "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and f"{path}: this " in result.stderr
    assert "convert-model" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "ran").exists() and not (tmp_path / "out").exists()


def test_a_crafted_file_runs_nothing_even_when_trusted(tmp_path, cli):
    """`convert-model --trust` unpickles with restricted unpicklers only: the malicious files
    are refused by name, nothing is run, nothing is written."""
    for form, path in evil_files(tmp_path).items():
        result = cli("convert-model", str(path), str(tmp_path / f"{path.stem}.safetensors"), "--trust")
        assert result.returncode == 2, form
        assert "not a readable pickled model file" in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "ran").exists() and not (tmp_path / f"{path.stem}.safetensors").exists()


def test_convert_model_needs_trust_and_keeps_every_weight_bit(tmp_path, cli):
    """An old file of each kind (made here as the package made them, with torch.save / joblib)."""
    torch.manual_seed(0)
    cnn, s4g, gpd = GraspNet("small"), S4GNet("small", "anchored"), make_net("pointnet")
    cnn_blob = {"format": "selfsup-grasp-model-1", "preset": {}, "state_dict": cnn.state_dict()}
    old = {"cnn": (tmp_path / "cnn.pt", cnn_blob),
           "s4g": (tmp_path / "s4g.pt", {"kind": "s4g", "preset": s4g.preset.as_dict(), "head": "anchored",
                                         "state": s4g.state_dict(), "epoch": 3}),
           "gpd": (tmp_path / "gpd.pt", {"kind": "candidates:pointnet", "state": gpd.state_dict()})}
    for path, blob in old.values():
        torch.save(blob, path)
    refused = cli("convert-model", str(old["s4g"][0]), str(tmp_path / "new.pt"))
    assert refused.returncode == 2 and "--trust" in refused.stderr and not (tmp_path / "new.pt").exists()
    for name, (path, blob) in old.items():
        new = tmp_path / f"{name}.safetensors"
        assert cli("convert-model", str(path), str(new), "--trust").returncode == 0
        state = model_files.read(new)["state_dict" if name == "cnn" else "state"]
        key = "state_dict" if name == "cnn" else "state"
        assert list(state) == list(blob[key])
        for k, v in blob[key].items():
            assert state[k].dtype == v.dtype and torch.equal(state[k].view(torch.uint8) if v.numel() else state[k],
                                                               v.view(torch.uint8) if v.numel() else v), k
    assert load_s4g(tmp_path / "s4g.safetensors")[0].head == "anchored"
    again = cli("convert-model", str(old["gpd"][0]), str(tmp_path / "gpd.safetensors"), "--trust")
    assert again.returncode == 2 and "exists already" in again.stderr


def test_old_hog_baselines_convert_to_arrays_that_score_alike(tmp_path, cli):
    from sklearn.svm import LinearSVC

    rng = np.random.default_rng(0)
    features, labels, bins = rng.normal(size=(90, 8)), rng.integers(0, 2, 90).astype(bool), np.arange(90) % 18
    svms = {b: LinearSVC(C=1.0).fit(features[bins == b], np.r_[True, False, labels[bins == b][2:]]) for b in range(17)}
    svms[17] = True
    old = object.__new__(HogModels)  # the instance the old joblib held: scikit-learn's SVMs inside
    old.__dict__.update(patch_px=120.0, k=5, c=1.0, features=features, labels=labels, bins=bins, svms=svms)
    import joblib

    joblib.dump(old, tmp_path / "hog_models.joblib")
    converted = tmp_path / "hog_models.safetensors"
    assert cli("convert-model", str(tmp_path / "hog_models.joblib"), str(converted), "--trust").returncode == 0
    models = HogModels.load(tmp_path)
    assert models.svm_constant[17] == 1.0 and np.isnan(models.svm_constant[:17]).all()
    for b in range(17):
        assert np.array_equal(models.svm_weights[b], svms[b].coef_[0]) and models.svm_bias[b] == svms[b].intercept_[0]


def test_damaged_and_foreign_files_are_named(tmp_path):
    net = S4GNet("small")
    save_s4g(net, tmp_path / "s4g.pt", {"epoch": 1})
    whole = (tmp_path / "s4g.pt").read_bytes()
    cases = {
        "empty.pt": (b"", "an empty file"),
        "truncated.pt": (whole[: len(whole) // 2], "not a readable S4G model file"),
        "text.pt": (b"hello, I am not a model", "not a readable S4G model file"),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ConfigError, match=f"{name}: {message}"):
            load_s4g(tmp_path / name)
    with pytest.raises(ConfigError, match="missing.pt: no such S4G model file"):
        load_s4g(tmp_path / "missing.pt")
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(ConfigError, match="without selfsup-grasp's header"):
        load_s4g(tmp_path / "plain.safetensors")
    with pytest.raises(ConfigError, match=r"s4g.pt: a model of another learner \(s4g\), not a planar CNN.*\(s4g:"):
        load_cnn(tmp_path / "s4g.pt")
    blob = model_files.read(tmp_path / "s4g.pt")
    model_files.write(tmp_path / "no_state.pt", {k: v for k, v in blob.items() if k != "state"})
    with pytest.raises(ConfigError, match="no_state.pt: the model file has no field 'state'"):
        load_s4g(tmp_path / "no_state.pt")
    model_files.write(tmp_path / "wide.pt", {**blob, "state": {**blob["state"], "score.1.bias": torch.zeros(7)}})
    with pytest.raises(ConfigError, match=r"wide.pt: its weights do not fit .*'score.1.bias' of shape \(7,\)"):
        load_s4g(tmp_path / "wide.pt")
    save_classifier(make_net("gpd3"), "gpd3", tmp_path / "gpd3.pt", {})
    model_files.write(tmp_path / "as12.pt", {**model_files.read(tmp_path / "gpd3.pt"), "kind": "candidates:gpd12"})
    with pytest.raises(ConfigError, match="as12.pt: its weights do not fit the gpd12 classifier"):
        load_classifier(tmp_path / "as12.pt")


def test_a_planar_model_of_another_input_or_size_is_named(tmp_path):
    save_cnn(GraspNet("small", channels=4), tmp_path / "rgbd.pt", 120.0, {})
    blob = model_files.read(tmp_path / "rgbd.pt")
    model_files.write(tmp_path / "said_rgb.pt", {**blob, "input": "rgb"})
    with pytest.raises(ConfigError, match=r"said_rgb.pt: its weights do not fit the planar CNN .*of shape"):
        load_cnn(tmp_path / "said_rgb.pt")
    model_files.write(tmp_path / "bad_input.pt", {**blob, "input": "depth"})
    with pytest.raises(ConfigError, match="bad_input.pt: field 'input' is 'depth', expected 'rgb' or 'rgbd'"):
        load_cnn(tmp_path / "bad_input.pt")
    model_files.write(tmp_path / "bad_px.pt", {**blob, "patch_px": "wide"})
    with pytest.raises(ConfigError, match="bad_px.pt: field 'patch_px' is a str, expected int or float"):
        load_cnn(tmp_path / "bad_px.pt")


def test_the_package_unpickles_in_one_place_only():
    """`model_files._unpickle` (behind `convert-model --trust`) is the one call that opens a
    pickle, and only restricted ones; the worker pool's `pickle.dumps` only tests whether an
    error can travel."""
    import re

    package = Path(__file__).parents[1] / "selfsup_grasp"
    loads = re.compile(r"\b(torch\.load|joblib\.load|pickle\.loads?|np\.load\([^)]*allow_pickle=True)")
    found = {str(p.relative_to(package)): len(loads.findall(p.read_text())) for p in package.rglob("*.py")}
    # torch's weights-only unpickler (joblib's is subclassed there, restricted to `_DATA_GLOBALS`)
    assert {k: v for k, v in found.items() if v} == {"learning/model_files.py": 1}


def test_a_data_file_whose_header_length_reads_like_a_pickle_is_still_data(tmp_path):
    """A safetensors file begins with its header's length: one of 640 bytes begins 0x80 0x02, a
    pickle's protocol-2 opening; it must read as the data it is."""
    path = tmp_path / "m.pt"
    for pad in range(800):
        model_files.write(path, {"kind": "s4g", "pad": "x" * pad, "w": torch.ones(2)})
        if path.read_bytes()[:2] == b"\x80\x02":
            break
    assert path.read_bytes()[:2] == b"\x80\x02"
    assert torch.equal(model_files.read(path)["w"], torch.ones(2)) and model_files.field_of(path, "kind") == "s4g"
