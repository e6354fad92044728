"""Training a candidate classifier, top to bottom: physical candidate labels in, a split by
scene, class-balanced binary cross-entropy, the best validation epoch kept, log and curve."""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import balanced_accuracy_score

from selfsup_grasp.core import seeding
from selfsup_grasp.learners.gpd.model import OCCUPANCY_CHANNELS, make_net, save_classifier


def inputs_of(kind: str, labels: dict[str, np.ndarray]) -> np.ndarray:
    if kind == "pointnet":
        return labels["points"].astype(np.float32)
    images = labels["images"].astype(np.float32)
    return images[:, list(OCCUPANCY_CHANNELS)] if kind == "gpd3" else images


def train_classifier(labels: dict[str, np.ndarray], kind: str, out: str | Path, epochs: int = 30,
                     batch_size: int = 64, lr: float = 1e-3, seed: int = 0, val_fraction: float = 0.2,
                     threads: int = 2) -> dict[str, float]:
    """Train `kind` on candidate labels; model.pt holds the best validation epoch (balanced accuracy)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    x, y = inputs_of(kind, labels), labels["labels"].astype(np.float32)
    scenes = np.unique(labels["scene"])
    val_scenes = seeding.SPLIT.rng(seed).choice(scenes, max(1, int(len(scenes) * val_fraction)), replace=False)
    val = np.isin(labels["scene"], val_scenes)
    train_idx, val_idx = np.flatnonzero(~val), np.flatnonzero(val)
    positive = y[train_idx].mean()
    weight = np.where(y > 0.5, 0.5 / max(positive, 1e-6), 0.5 / max(1 - positive, 1e-6)).astype(np.float32)
    net = make_net(kind)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    history, best = [], -1.0
    for epoch in range(epochs):
        net.train()
        order = train_idx[seeding.CANDIDATE_TRAIN.rng(seed, epoch).permutation(len(train_idx))]
        start, total = time.perf_counter(), 0.0
        for b in range(0, len(order), batch_size):
            pick = order[b:b + batch_size]
            logits = net(torch.from_numpy(x[pick]))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, torch.from_numpy(y[pick]), weight=torch.from_numpy(weight[pick]))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(pick)
        net.eval()
        with torch.no_grad():
            predicted = torch.sigmoid(net(torch.from_numpy(x[val_idx]))).numpy() > 0.5
        truth = y[val_idx] > 0.5
        row = {"epoch": epoch + 1, "train_loss": total / len(order), "val_accuracy": float(np.mean(predicted == truth)),
               "val_balanced_accuracy": float(balanced_accuracy_score(truth, predicted)), "seconds": time.perf_counter() - start}
        history.append(row)
        if row["val_balanced_accuracy"] > best:
            best = row["val_balanced_accuracy"]
            save_classifier(net, kind, out / "model.pt", {"epoch": epoch + 1, "val": row,
                                                         "train": int(len(train_idx)), "positives": float(positive)})
    with (out / "log.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)
    return max(history, key=lambda r: r["val_balanced_accuracy"])
