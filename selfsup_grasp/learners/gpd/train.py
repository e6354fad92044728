"""Training a candidate classifier, top to bottom: physical candidate labels in, a split by
scene, class-balanced binary cross-entropy, the best validation epoch kept, log and curve;
resumable after any whole epoch, deterministic given the seed."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import balanced_accuracy_score

from selfsup_grasp.core import seeding
from selfsup_grasp.core.config import ConfigError, added, from_dict, load_toml
from selfsup_grasp.learners.gpd import streams
from selfsup_grasp.learners.gpd.data import load_candidate_labels
from selfsup_grasp.learners.gpd.model import KINDS, OCCUPANCY_CHANNELS, make_net, save_classifier
from selfsup_grasp.learning import devices
from selfsup_grasp.learning.training import TrainingRun, plot_loss_and_accuracy


@dataclass(frozen=True)
class CandidateTrainConfig:
    """A classifier's training run (a TOML file or `gpd train`'s options)."""

    labels: str
    """A candidate-label folder (`selfsup-grasp gpd labels`)."""
    out: str
    kind: str = "gpd12"
    """gpd3 / gpd12 (occupancy and normal images) or pointnet (points)."""
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    val_fraction: float = 0.2
    threads: int = 2
    portable: bool = added(False)
    """One kernel path on any x86 processor (`devices.portable`): the same weights on another machine."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"classifier kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.epochs <= 0 or self.batch_size <= 0 or self.lr <= 0 or not 0 < self.val_fraction < 1:
            raise ConfigError("epochs, batch_size and lr must be > 0 and val_fraction in (0, 1)")

    @classmethod
    def load(cls, path: str | Path, **overrides) -> "CandidateTrainConfig":
        return from_dict(cls, {**load_toml(path), **overrides}, where=str(path))


def inputs_of(kind: str, labels: dict[str, np.ndarray]) -> np.ndarray:
    if kind == "pointnet":
        return labels["points"].astype(np.float32)
    images = labels["images"].astype(np.float32)
    return images[:, list(OCCUPANCY_CHANNELS)] if kind == "gpd3" else images


def train(config: CandidateTrainConfig, progress: bool = True, stop_after: int | None = None) -> dict[str, float]:
    """Train (or resume) a classifier; model.pt holds the best validation epoch (balanced
    accuracy), which is returned. `stop_after` ends this call after that epoch (as if killed)."""
    run = TrainingRun(config.out, config, seed=config.seed, threads=config.threads, progress=progress,
                      what="a candidate-classifier run")
    labels = load_candidate_labels(config.labels)
    x, y = inputs_of(config.kind, labels), labels["labels"].astype(np.float32)
    scenes = np.unique(labels["scene"])
    val_scenes = seeding.SPLIT.rng(config.seed).choice(scenes, max(1, int(len(scenes) * config.val_fraction)),
                                                       replace=False)
    val = np.isin(labels["scene"], val_scenes)
    train_idx, val_idx = np.flatnonzero(~val), np.flatnonzero(val)
    if not len(train_idx) or not len(val_idx):
        raise ConfigError(f"{config.labels}: {len(train_idx)} candidates to train on and {len(val_idx)} to validate "
                          f"on after the split by scene; label more scenes")
    positive = y[train_idx].mean()
    weight = np.where(y > 0.5, 0.5 / max(positive, 1e-6), 0.5 / max(1 - positive, 1e-6)).astype(np.float32)
    device = devices.current()
    net = make_net(config.kind).to(device)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    history = run.resume(model=net, optimiser=optimiser)
    best = run.stored.get("best", -1.0)
    run.say(f"{config.kind}: {len(y)} candidates ({100 * y.mean():.1f}% lifted), {len(train_idx)} to train on"
            + (f", resumed at epoch {run.start_epoch}" if run.start_epoch else ""))
    for epoch in run.epochs(config.epochs, stop_after):
        net.train()
        order = train_idx[streams.CANDIDATE_TRAIN.rng(config.seed, epoch).permutation(len(train_idx))]
        start, total = time.perf_counter(), 0.0
        for b in run.batches(range(0, len(order), config.batch_size), epoch, config.epochs):
            pick = order[b:b + config.batch_size]
            inputs, target, w = devices.to((torch.from_numpy(x[pick]), torch.from_numpy(y[pick]),
                                            torch.from_numpy(weight[pick])), device)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(inputs), target, weight=w)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(pick)
        net.eval()
        with torch.no_grad():
            predicted = torch.sigmoid(net(torch.from_numpy(x[val_idx]).to(device))).cpu().numpy() > 0.5
        truth = y[val_idx] > 0.5
        row = {"epoch": epoch + 1, "train_loss": total / len(order), "val_accuracy": float(np.mean(predicted == truth)),
               "val_balanced_accuracy": float(balanced_accuracy_score(truth, predicted)),
               "seconds": time.perf_counter() - start}
        run.say(f"epoch {epoch + 1}: loss {row['train_loss']:.4f}, val balanced accuracy "
                f"{row['val_balanced_accuracy']:.3f}")
        if row["val_balanced_accuracy"] > best:
            best = row["val_balanced_accuracy"]
            save_classifier(net, config.kind, run.out / "model.pt", {"epoch": epoch + 1, "val": row,
                                                                     "train": int(len(train_idx)),
                                                                     "positives": float(positive)})
        run.end_epoch(epoch, row, {"best": best}, model=net, optimiser=optimiser)
        plot_loss_and_accuracy(run.out, history, "balanced BCE")
    return max(history, key=lambda r: r["val_balanced_accuracy"]) if history else {}
