"""Training, the test set and evaluation end to end on a tiny campaign (seconds, not minutes)."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.pinto_gupta.dataset import load_samples, split_by_scene
from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, load_model, train
from selfsup_grasp.learning import model_files
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

CONFIG = """
name = "{name}"
scene = "{scene}"
trials = {trials}
trials_per_scene = 10
seed = {seed}
"""


def write(tmp: Path, name: str, scene: str, trials: int, seed: int) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(CONFIG.format(name=name, scene=scene, trials=trials, seed=seed))
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("data")
    run_campaign(CampaignSpec.load(write(tmp, "train", "random_train1", 80, 1)), tmp / "train", progress=False)
    return tmp



def test_validation_split_is_by_scene(data):
    samples = load_samples([data / "train"])
    train_idx, val_idx = split_by_scene(samples, 0.25, seed=0)
    assert len(train_idx) + len(val_idx) == len(samples) and len(val_idx) > 0
    assert not set(samples.image[train_idx]) & set(samples.image[val_idx])


def test_training_is_deterministic_and_resumes(data, tmp_path):
    def config(name):
        return TrainConfig(data=(str(data / "train"),), out=str(tmp_path / name), epochs=3, batch_size=32)

    def weights(name):
        return model_files.read(tmp_path / name / "checkpoint.pt")["model"]

    train(config("straight"), progress=False)
    train(config("same"), progress=False)
    train(config("killed"), progress=False, stop_after=2)  # as if killed after epoch 2
    assert model_files.read(tmp_path / "killed" / "checkpoint.pt")["epoch"] == 2
    train(config("killed"), progress=False)  # resumes at epoch 3
    a, b, c = weights("straight"), weights("same"), weights("killed")
    assert all(torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]) for k in a)
    with pytest.raises(ConfigError, match="another config"):
        train(TrainConfig(**{**config("straight").__dict__, "lr": 0.01}), progress=False)
    net, meta = load_model(tmp_path / "straight" / "model.pt")
    assert meta["patch_px"] > 30 and len(meta["version"]) == 12
    for name in ("log.csv", "curve.png", "config.json"):
        assert (tmp_path / "straight" / name).exists()


def test_testset_evaluate_and_grasp_commands(data, tmp_path, cli):
    novel = write(tmp_path, "novel", "random_test1", 60, 2)
    result = cli("testset", str(novel), "--out", str(tmp_path / "test"), "--size", "20", "--oracle-points", "3",
                 "--quiet")
    assert result.returncode == 0, result.stderr
    index = json.loads((tmp_path / "test" / "testset.json").read_text())
    assert index["positives"] == index["negatives"] > 0
    oracle = np.load(tmp_path / "test" / "oracle.npz")
    assert oracle["success"].shape == (3, 18)
    result = cli("train", "--data", str(data / "train"), "--out", str(tmp_path / "m"), "--epochs", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    result = cli("evaluate", "--model", str(tmp_path / "m" / "model.pt"), "--test", str(tmp_path / "test"), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["n"] == index["size"] and report["oracle"]["points"] == 3
    from selfsup_grasp.learners.pinto_gupta.evaluate import score_model

    direct, scores, _, _ = score_model(tmp_path / "m" / "model.pt", tmp_path / "test")
    assert (report["accuracy"]["k"], report["accuracy"]["n"]) == (direct.accuracy.k, direct.accuracy.n)
    assert report["correct"] == direct.correct.astype(int).tolist() and scores.shape == (index["size"], 18)
    for name in ("evaluation.md", "per_angle_bin.md", "confusion.md", "calibration.png", "test_patches.png",
                 "dense_map.png"):
        assert (tmp_path / "m" / "eval_test" / name).exists(), name
    result = cli("baselines", "--train", str(data / "train"), "--test", str(tmp_path / "test"), "--out",
                 str(tmp_path / "b"))
    assert result.returncode == 0, result.stderr
    table = (tmp_path / "b" / "baselines.md").read_text()
    assert "heuristic" in table and "kNN" in table and "linear SVMs" in table
    model = tmp_path / "m" / "model.pt"
    baselines = tmp_path / "b"
    result = cli("grasp", "--policy", f"cnn:{model}?rerank=1", "--policy", f"svm:{baselines}",
                 "--policy", f"knn:{baselines}?samples=100", "--scene", "random_test1", "--trials", "1")
    assert result.returncode == 0, result.stderr
    for name in (f"cnn:{model}?rerank=1", f"svm:{baselines}", f"knn:{baselines}?samples=100"):
        assert f"| {name} |" in result.stdout, name
    from selfsup_grasp.learners.pinto_gupta.baselines import HogModels, SvmPolicy, svm_fit

    m = SvmPolicy(baselines).models  # scikit-learn's SVMs, stacked into the file's arrays, score as they do
    fits = svm_fit(m.features, m.labels, m.bins, m.c)
    HogModels.fitted(m.patch_px, m.k, m.c, m.features, m.labels, m.bins, fits).save(tmp_path / "refit")
    svm = SvmPolicy(tmp_path / "refit")
    features = np.random.default_rng(0).uniform(0, 0.4, (50, 900)).astype(np.float32)
    one_by_one = np.array([[float(f) if isinstance(f := fits.get(b, False), bool)
                            else 1 / (1 + np.exp(-f.decision_function(features[i:i + 1])[0])) for b in range(18)]
                           for i in range(50)])
    assert np.allclose(svm.scores(features), one_by_one, rtol=0, atol=1e-12)  # stacked: the same scores


def test_testset_refuses_training_objects(tmp_path, cli):
    result = cli("testset", str(write(tmp_path, "seen", "random_train1", 10, 3)), "--out", str(tmp_path / "t"))
    assert result.returncode == 2 and "must be novel objects" in result.stderr


def test_bad_model_file_is_a_clear_error(tmp_path, cli):
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"not a model")
    result = cli("evaluate", "--model", str(bad), "--test", str(tmp_path))
    assert result.returncode == 2 and f"{bad}: not a readable" in result.stderr


def test_the_shared_head_scores_every_angle_on_turned_patches(data, tmp_path):
    from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
    from selfsup_grasp.learners.pinto_gupta.dataset import make_batch, patch_tensor
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
    from selfsup_grasp.learners.pinto_gupta.train import executed_scores, predict
    from selfsup_grasp.perception.patches import extract_patch

    config = TrainConfig(data=(str(data / "train"),), out=str(tmp_path / "shared"), epochs=1, heads="shared")
    train(config, progress=False)
    net, meta = load_model(tmp_path / "shared" / "model.pt")
    assert net.heads == "shared" and net.fc8.out_features == 1 and meta["heads"] == "shared"
    samples = load_samples([data / "train"])
    index = np.arange(6)
    x, bins, _ = make_batch(samples, index, net.preset.input_px, shared=True)  # no rng: turned by -theta exactly
    i = int(index[2])
    turned = extract_patch(samples.images[samples.image[i]], samples.u[i], samples.v[i], samples.patch_px,
                           net.preset.input_px, -float(samples.theta[i]))
    assert torch.equal(x[2], torch.from_numpy(turned).permute(2, 0, 1).float() / 255) and not bins.any()
    scores = predict(net, samples, index)
    assert scores.shape == (6, ANGLE_BINS) and len(np.unique(scores[0])) > 1  # the angle matters
    at_bin_5 = torch.sigmoid(net(patch_tensor(samples, index, net.preset.input_px, np.full(6, -bin_centre(5)))))
    assert np.allclose(scores[:, 5], at_bin_5.detach().numpy()[:, 0], atol=1e-6)
    assert np.allclose(executed_scores(net, samples, index, -bin_centre(5)), scores[:, 5], atol=1e-6)
    policy = CnnPolicy.from_model(tmp_path / "shared" / "model.pt", samples=40, coarse=3, refine=4)
    image = samples.images[0]
    centres = np.c_[np.linspace(100, 200, 5), np.full(5, 120.0)]
    assert np.allclose(policy.score_patches(image, centres), policy.score_patches(image, centres, np.arange(18)))
    region = np.zeros(image.shape[:2], bool)
    region[100:140, 120:200] = True
    policy.reset(0)
    found, coarse = policy.candidates(region, image)
    refined = np.count_nonzero(coarse, axis=1) == ANGLE_BINS
    assert refined.sum() == 4 and np.all(np.count_nonzero(coarse[~refined], axis=1) <= 3)
    dense = CnnPolicy.from_model(tmp_path / "shared" / "model.pt", mode="dense", refine_lattice=True)
    dense.reset(0)
    centres, scores = dense.candidates(region, image)  # 18 turned crops, the best refined on their patches
    u, v = np.round(centres).astype(int).T
    assert region[v, u].all() and scores.shape == (len(centres), ANGLE_BINS) and np.all(scores > 0)
    with pytest.raises(ValueError, match="lattice must divide the net's stride"):
        CnnPolicy.from_model(tmp_path / "shared" / "model.pt", mode="dense", lattice=3)
    with pytest.raises(ConfigError, match="heads must be one of"):
        TrainConfig(data=(str(data / "train"),), out=str(tmp_path / "x"), heads="9")
