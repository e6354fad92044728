"""Training the grasp net, top to bottom: data, split by scene, loop, checkpoints, curves.

Each patch is trained only through the head of the angle that was executed. Successes and
failures get equal total weight; a data folder's weight (aggregation: Gamma) multiplies its
samples' weights. Deterministic on CPU given the seed (and the thread count).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import balanced_accuracy_score

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.core.files import Digest
from selfsup_grasp.learners.pinto_gupta import streams
from selfsup_grasp.learners.pinto_gupta.dataset import (
    balance_weights,
    load_samples,
    make_batch,
    patch_tensor,
    split_by_scene,
)
from selfsup_grasp.learners.pinto_gupta.graspnet import (
    HEADS,
    PRESETS,
    SHARED,
    GraspNet,
    NetPreset,
    executed_head_loss,
    load_alexnet_convs,
)
from selfsup_grasp.learning import devices, model_files
from selfsup_grasp.learning.model_files import flush_subnormal_weights
from selfsup_grasp.learning.training import TrainingRun, plot_loss_and_accuracy
from selfsup_grasp.perception.depth import NetInput


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    data: tuple[str, ...]
    """Campaign folders to train on."""
    out: str
    """Run folder: checkpoint.pt, model.pt, log.csv, curve.png, config.json."""
    data_weights: tuple[float, ...] = ()
    """Per-folder sample weights (e.g. Gamma = 3 for the newest stage); empty: all 1."""
    preset: str = "small"
    epochs: int = 15
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    val_fraction: float = 0.1
    augment: bool = True
    """Rotate each patch by a random angle and relabel its grasp angle."""
    init_from: str | None = None
    """A model.pt of ours (fine-tuning, our pretraining) or a torchvision AlexNet state dict."""
    threads: int = 2
    portable: bool = added(False)
    """One kernel path on any x86 processor (`devices.portable`): the same weights on another machine."""
    max_train: int | None = None
    """Train on this many training samples at most (drawn by the seed): the data-size ablation."""
    input: NetInput = "rgb"
    """'rgb' (the paper) or 'rgbd': a fourth channel, the height above the table (mm)."""
    heads: str = added("18")
    """'18' (the paper: a head per angle bin, each taught by its own trials) or 'shared' (one
    head on patches turned so the grasp closes along the horizontal: every trial teaches it)."""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"preset {self.preset!r} is not one of {', '.join(PRESETS)}")
        if self.epochs <= 0 or self.batch_size <= 0 or self.lr <= 0:
            raise ConfigError("epochs, batch_size and lr must be > 0")
        if self.data_weights and len(self.data_weights) != len(self.data):
            raise ConfigError(f"{len(self.data_weights)} data weights for {len(self.data)} data folders")
        if not 0 < self.val_fraction < 1:
            raise ConfigError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.input not in ("rgb", "rgbd"):
            raise ConfigError(f"input must be 'rgb' or 'rgbd', got {self.input!r}")
        if self.heads not in HEADS:
            raise ConfigError(f"heads must be one of {', '.join(HEADS)}, got {self.heads!r}")


def model_version(net: GraspNet) -> str:
    """A short content hash of the weights: the 'model version' recorded with each trial."""
    return Digest(*(value.detach().cpu().numpy() for value in net.state_dict().values())).hex(12)


def save_model(net: GraspNet, path: Path, patch_px: float, extra: dict) -> str:
    version = model_version(net)
    heads = {"heads": net.heads} if net.heads != "18" else {}  # the paper's files stay as they were
    model_files.write(path, {"format": "selfsup-grasp-model-1", "preset": asdict(net.preset),
                             "outputs": net.fc8.out_features, "input": "rgbd" if net.channels == 4 else "rgb", **heads,
                             "state_dict": net.state_dict(), "patch_px": patch_px, "version": version, **extra})
    return version


def load_model(path: str | Path) -> tuple[GraspNet, dict]:
    """A model saved by `save_model`, in eval mode, and its metadata."""
    data = model_files.read(path, "planar CNN model file")
    if data.get("kind") == "s4g" or str(data.get("kind", "")).startswith("candidates:"):
        raise ConfigError(f"{path}: a model of another learner ({data['kind']}), not a planar CNN: use it with its "
                          f"own policy ({'s4g' if data['kind'] == 's4g' else 'gpd'}:{path})")
    if data.get("format") != "selfsup-grasp-model-1":
        raise ConfigError(f"{path}: not a planar CNN model (field 'format' is {data.get('format')!r}, expected "
                          f"'selfsup-grasp-model-1')")
    model_files.require(data, path, preset=dict, state_dict=dict, patch_px=(int, float))
    data.setdefault("input", "rgb")  # models before RGB-D
    if data["input"] not in ("rgb", "rgbd"):
        raise ConfigError(f"{path}: field 'input' is {data['input']!r}, expected 'rgb' or 'rgbd'")
    try:
        preset = NetPreset(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["preset"].items()})
        net = GraspNet(preset, outputs=data.get("outputs", ANGLE_BINS), channels=4 if data["input"] == "rgbd" else 3,
                       heads=data.get("heads", "18"))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: field 'preset' or 'heads' does not describe a planar CNN ({exc})") from None
    model_files.load_weights(net, data["state_dict"], path, "the planar CNN its header describes")
    data["subnormal_weights_flushed"] = flush_subnormal_weights(net)
    net.eval()
    return net, data


def initialise(net: GraspNet, path: str) -> str:
    """Weights from `path`: our model file (all layers that fit) or a torchvision AlexNet."""
    if model_files.field_of(path, "format") == "selfsup-grasp-model-1":
        data = model_files.read(path)
        own = net.state_dict()
        fits = {k: v for k, v in data["state_dict"].items() if k in own and own[k].shape == v.shape}
        net.load_state_dict(fits, strict=False)
        return f"{len(fits)} tensors from {path}"
    return f"{load_alexnet_convs(net, path)} AlexNet conv layers from {path}"


@torch.no_grad()
def predict(net: GraspNet, samples, index: np.ndarray, batch_size: int = 512) -> np.ndarray:
    """Success probabilities of all 18 angle bins for samples (N x 18): the 18 heads, or the
    shared head on each sample's patch turned to each bin's centre."""
    net.eval()
    if net.heads == SHARED:
        return np.stack([executed_scores(net, samples, index, -bin_centre(b), batch_size)
                         for b in range(ANGLE_BINS)], axis=1) if len(index) else np.zeros((0, ANGLE_BINS))
    out, device = [], net.fc8.weight.device
    for start in range(0, len(index), batch_size):
        x, _, _ = make_batch(samples, index[start:start + batch_size], net.preset.input_px)
        out.append(torch.sigmoid(net(x.to(device))).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, ANGLE_BINS))


@torch.no_grad()
def executed_scores(net: GraspNet, samples, index: np.ndarray, turn: float | None = None,
                    batch_size: int = 512) -> np.ndarray:
    """The shared head's probability for each sample's patch turned by `turn` (rad; None: by
    -theta, so that the executed grasp closes along the horizontal)."""
    out, device = [], net.fc8.weight.device
    for start in range(0, len(index), batch_size):
        pick = index[start:start + batch_size]
        turns = -samples.theta[pick] if turn is None else np.full(len(pick), turn)
        x = patch_tensor(samples, pick, net.preset.input_px, turns).to(device)
        out.append(torch.sigmoid(net(x)).cpu().numpy()[:, 0])
    return np.concatenate(out) if out else np.zeros(0)


def train(config: TrainConfig, progress: bool = True, stop_after: int | None = None) -> dict:
    """Train (or resume) a run; returns the last epoch's metrics. `stop_after` ends this call
    after that epoch (as if killed there): calling again resumes."""
    run = TrainingRun(config.out, config, seed=config.seed, threads=config.threads, progress=progress,
                      same_config=_same_config)
    out = run.out
    samples = load_samples(list(config.data), list(config.data_weights) or None, net_input=config.input)
    train_idx, val_idx = split_by_scene(samples, config.val_fraction, config.seed)
    if config.max_train and len(train_idx) > config.max_train:
        keep = streams.MAX_TRAIN.rng(config.seed).choice(len(train_idx), config.max_train, replace=False)
        train_idx = train_idx[np.sort(keep)]
    weights = balance_weights(samples, train_idx)
    device = devices.current()
    net = GraspNet(config.preset, channels=4 if config.input == "rgbd" else 3, heads=config.heads).to(device)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    note = initialise(net, config.init_from) if config.init_from else "from scratch"
    history = run.resume(model=net, optimiser=optimiser)
    best = run.stored.get("best", -1.0)
    if run.start_epoch:
        note = f"resumed at epoch {run.start_epoch}"
    run.say(f"train: {len(train_idx)} samples, val: {len(val_idx)} ({len(np.unique(samples.image))} scenes), "
            f"positives {samples.label[train_idx].mean():.2f}, preset {config.preset}, {note}")

    for epoch in run.epochs(config.epochs, stop_after):
        net.train()
        rng = seeding.EPOCH.rng(config.seed, epoch)
        order = rng.permutation(len(train_idx))
        start, total, seen = time.perf_counter(), 0.0, 0
        for b in run.batches(range(0, len(order), config.batch_size), epoch, config.epochs):
            pick = order[b:b + config.batch_size]
            x, bins, labels = make_batch(samples, train_idx[pick], net.preset.input_px,
                                         rng if config.augment else None, shared=net.heads == SHARED)
            x, bins, labels, w = devices.to((x, bins, labels, torch.from_numpy(weights[pick])), device)
            loss = executed_head_loss(net(x), bins, labels, w)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(pick)
            seen += len(pick)
        seconds = time.perf_counter() - start
        metrics = evaluate_samples(net, samples, val_idx)
        row = {"epoch": epoch + 1, "train_loss": total / seen, "val_accuracy": metrics["accuracy"],
               "val_balanced_accuracy": metrics["balanced_accuracy"], "patches_per_s": seen / seconds,
               "seconds": seconds}
        run.say(f"epoch {epoch + 1}: loss {row['train_loss']:.4f}, val acc {row['val_accuracy']:.3f} "
                f"(balanced {row['val_balanced_accuracy']:.3f}), {row['patches_per_s']:.0f} patches/s")
        if metrics["balanced_accuracy"] > best:
            best = metrics["balanced_accuracy"]
            save_model(net, out / "model.pt", samples.patch_px,
                       {"trained_on": list(config.data), "data_weights": list(config.data_weights),
                        "epoch": epoch + 1, "val": metrics, "init": note})
        run.end_epoch(epoch, row, {"best": best}, model=net, optimiser=optimiser)
        plot_loss_and_accuracy(out, history, "weighted BCE")
    return history[-1] if history else {}


def _same_config(stored: dict, mine: dict) -> bool:
    """The stored run's config is this one; a field added since (e.g. `input`) matches its default."""
    defaults = {f.name: f.default for f in fields(TrainConfig)}
    return all(stored.get(k, defaults[k]) == v for k, v in mine.items()) and set(stored) <= set(mine)


def evaluate_samples(net: GraspNet, samples, index: np.ndarray) -> dict:
    """Accuracy of the executed angle's head at threshold 0.5 (plain and class-balanced)."""
    if len(index) == 0:
        return {"accuracy": float("nan"), "balanced_accuracy": float("nan"), "n": 0}
    if net.heads == SHARED:
        chosen = executed_scores(net, samples, index)
    else:
        scores = predict(net, samples, index)
        chosen = scores[np.arange(len(index)), samples.angle_bin[index]]
    labels = samples.label[index] > 0.5
    return {"accuracy": float(np.mean((chosen > 0.5) == labels)),
            "balanced_accuracy": float(balanced_accuracy_score(labels, chosen > 0.5)), "n": int(len(index))}
