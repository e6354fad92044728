"""Training S4G's net, top to bottom: label sets in, a fixed point sample and its indices per
scene, rotations about the vertical, S4G's loss, held-out metrics, checkpoints and curves.

S4G's release has no training loop; this is ours: Adam (lr 1e-3), the learning rate halved
every `step_epochs` (S4G: 20 of its epochs), batch 2 at the paper preset. Deterministic on
CPU given the seed and the thread count; a killed run resumes from its last whole epoch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.core.gripper_boxes import rotation_distance
from selfsup_grasp.core.plotting import figure
from selfsup_grasp.learners.s4g import streams
from selfsup_grasp.learners.s4g.data import CloudSamples, load_clouds, make_batch
from selfsup_grasp.learners.s4g.net import PRESETS, S4GNet, feasible_logit, s4g_loss
from selfsup_grasp.learners.s4g.physical import add_trials
from selfsup_grasp.learners.s4g.settings import HEADS, PRECISIONS
from selfsup_grasp.learning import devices, model_files
from selfsup_grasp.learning.training import TrainingRun


@dataclass(frozen=True)
class S4GTrainConfig:
    labels: tuple[str, ...]
    """Label-set folders to train on (one labeller config)."""
    out: str
    val: str | None = None
    """A held-out label set (novel objects) measured after every epoch."""
    preset: str = "small"
    head: str = added("free")
    """How the net places the grasp centre: 'free' (regressed in the table's frame) or 'anchored'
    (from the point, in the grasp's frame; `net.HEADS`). Measured level on every held-out figure
    and behind on the robot at 400 scenes (issue 47), so not the default."""
    precision: str = added("float32")
    """'bfloat16': the net's matrix products in bfloat16 while training (autocast; this processor's
    AVX-512 BF16 units), the weights, heads and loss float32 (`settings.PRECISIONS`)."""
    epochs: int = 80
    """An epoch of 400 scenes is 200 steps at batch 2, ~18 s on 2 cores: the curve still falls at 40."""
    batch_size: int = 2
    """S4G's batch: at a fixed budget of CPU time, four times the steps of batch 8, which learnt slower."""
    lr: float = 1e-3
    step_epochs: int = 25
    seed: int = 0
    threads: int = 2
    portable: bool = added(False)
    """One kernel path on any x86 processor (`devices.portable`): the same weights on another machine."""
    augment: bool = True
    """Rotate each cloud and its labels by a random angle about the vertical."""
    scenes: int | None = None
    """Train on the first this many scenes of each label set (None: all)."""
    trials: tuple[str, ...] = added(())
    """Campaign folders of SE(3) trials run on the first label set's scenes (`s4g stage`): each
    trial's gripper label overrides the analytic one around its grasp (`physical.apply_trials`)."""
    gamma: float = added(3.0)
    """The weight of a hard negative: a failed trial its chooser scored at least `hard_score`."""
    hard_score: float = added(0.5)
    physical_only: bool = added(False)
    """Learn from the trials alone: a point no trial labels carries no loss, a scene without
    trials is left out (the physical-only contrast)."""
    init: str | None = added(None)
    """A model file to start from (stage k fine-tunes stage k-1's net)."""
    choices: int | None = added(None)
    """Learn from each point's first this many choices of frame (1: its target alone, the paired
    contrast to learning the nearest of all); None: all the label set keeps."""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"preset {self.preset!r} is not one of {', '.join(PRESETS)}")
        if self.head not in HEADS:
            raise ConfigError(f"head {self.head!r} is not one of {', '.join(HEADS)}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"precision {self.precision!r} is not one of {', '.join(PRECISIONS)}")
        if not self.labels:
            raise ConfigError("train needs at least one label set (--labels)")
        if self.epochs <= 0 or self.batch_size <= 0 or self.lr <= 0 or self.step_epochs <= 0:
            raise ConfigError("epochs, batch_size, lr and step_epochs must be > 0")
        if self.physical_only and not self.trials:
            raise ConfigError("physical_only needs trial folders (trials)")
        if self.gamma <= 0:
            raise ConfigError(f"gamma must be > 0, got {self.gamma}")
        if self.choices is not None and self.choices < 1:
            raise ConfigError(f"choices must be >= 1 (or None: all), got {self.choices}")


@torch.no_grad()
def evaluate(net: S4GNet, samples: CloudSamples, batch_size: int = 8) -> dict[str, float]:
    """On every real point: score-class accuracy, feasible-vs-not accuracy, and the ranking of
    P(feasible) (ROC AUC, average precision) beside the base rate; on labelled positives the
    median rotation error (degrees, flip-symmetric) and grasp-centre error (mm; also its 90th
    percentile and the median along each of the label frame's axes), to the nearest of the
    point's choices and to its target (the first choice; the same where a set keeps one)."""
    from sklearn.metrics import average_precision_score, roc_auc_score

    net.eval()
    device = next(net.parameters()).device
    truth, predicted, feasible = [], [], []
    rot_err, trans_err, target_rot, target_trans, axis_err = [], [], [], [], []
    for b in range(0, len(samples), batch_size):
        pick = np.arange(b, min(len(samples), b + batch_size))
        xyz, idx, classes, _, rotations, offsets, real, normals, _ = make_batch(samples, pick, None)
        out = devices.to(net(*devices.to((xyz, idx, normals), device)), "cpu")
        real = real.numpy()
        classes = classes.numpy()[real]
        truth.append(classes)
        predicted.append(out["logits"].argmax(-1).numpy()[real])
        feasible.append(torch.sigmoid(feasible_logit(out["logits"])).numpy()[real])
        positive = classes > 0
        if positive.any():
            truth_r, truth_t = rotations.numpy()[real][positive], offsets.numpy()[real][positive]
            turn = np.degrees(rotation_distance(out["rotations"].numpy()[real][positive][:, None], truth_r))
            shift = 1000 * np.linalg.norm(out["offsets"].numpy()[real][positive][:, None] - truth_t, axis=-1)
            nearest = np.argmin(turn, axis=1)[:, None]  # the choice the net's rotation is nearest
            rot_err.append(np.take_along_axis(turn, nearest, 1)[:, 0])
            trans_err.append(np.take_along_axis(shift, nearest, 1)[:, 0])
            miss = (out["offsets"].numpy()[real][positive] - np.take_along_axis(truth_t, nearest[..., None], 1)[:, 0])
            frame = np.take_along_axis(truth_r, nearest[..., None, None], 1)[:, 0]
            axis_err.append(1000 * np.abs(np.einsum("pji,pj->pi", frame, miss)))
            target_rot.append(turn[:, 0]), target_trans.append(shift[:, 0])
    truth, predicted, feasible = np.concatenate(truth), np.concatenate(predicted), np.concatenate(feasible)
    both = 0 < (truth > 0).sum() < len(truth)
    return {"class_accuracy": float(np.mean(predicted == truth)),
            "feasible_accuracy": float(np.mean((feasible > 0.5) == (truth > 0))),
            "positive_share": float(np.mean(truth > 0)),
            "feasible_auc": float(roc_auc_score(truth > 0, feasible)) if both else float("nan"),
            "feasible_ap": float(average_precision_score(truth > 0, feasible)) if both else float("nan"),
            "rotation_error_deg": _median(rot_err), "translation_error_mm": _median(trans_err),
            "translation_error_p90_mm": _percentile(trans_err, 90),
            **{f"translation_error_{axis}_mm": _median([e[:, i] for e in axis_err])
               for i, axis in enumerate(("approach", "closing", "normal"))},
            "target_rotation_error_deg": _median(target_rot), "target_translation_error_mm": _median(target_trans)}


def _median(parts: list[np.ndarray]) -> float:
    return _percentile(parts, 50)


def _percentile(parts: list[np.ndarray], q: float) -> float:
    return float(np.percentile(np.concatenate(parts), q)) if parts else float("nan")


def save_model(net: S4GNet, path: Path, extra: dict) -> None:
    head = {} if net.head == "free" else {"head": net.head}  # a free net's file as before issue 47
    model_files.write(path, {"kind": "s4g", "preset": net.preset.as_dict(), **head, "state": net.state_dict(), **extra})


def head_of(path: str | Path) -> str:
    """The grasp head a model file was trained with, from its header alone (a file without one is
    a free-offset net, as every net before issue 47)."""
    return model_files.field_of(path, "head") or "free"


def load_model(path: str | Path, preset: str | None = None, head: str | None = None) -> tuple[S4GNet, dict]:
    """An S4G model file; `preset` and `head` (if given) must be the ones it was trained with
    (a file without a head is a free-offset net, as every net before issue 47)."""
    blob = model_files.read(path, "S4G model file")
    if blob.get("kind") != "s4g":
        hint = f" (a planar CNN: use it as cnn:{path})" if blob.get("format") == "selfsup-grasp-model-1" else ""
        raise ConfigError(f"{path}: not an S4G model (field 'kind' is {blob.get('kind')!r}, expected 's4g'){hint}")
    model_files.require(blob, path, preset=dict, state=dict)
    model_files.require(blob["preset"], path, name=str)
    stored = blob["preset"]["name"]
    if stored in PRESETS:  # fields added since the model was saved take their defaults
        blob["preset"] = {**PRESETS[stored].as_dict(), "normals": False, **blob["preset"]}
    if preset is not None and preset != stored:
        raise ConfigError(f"{path}: an S4G model of preset {stored!r}, asked for preset {preset!r}")
    if stored not in PRESETS or PRESETS[stored].as_dict() != _tuples(blob["preset"]):
        raise ConfigError(f"{path}: preset {stored!r} of this model differs from this selfsup-grasp's {stored!r} "
                          f"preset; retrain it")
    stored_head = blob.get("head", "free")
    if head is not None and head != stored_head:
        raise ConfigError(f"{path}: an S4G model with the {stored_head!r} grasp head, asked for the {head!r} head")
    if stored_head not in HEADS:
        raise ConfigError(f"{path}: grasp head {stored_head!r} is not one of {', '.join(HEADS)}")
    net = S4GNet(stored, stored_head)
    model_files.load_weights(net, blob["state"], path, f"S4G's {stored} net with the {stored_head} head")
    net.eval()
    return net, blob


def _tuples(value):
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def train(config: S4GTrainConfig, progress: bool = True, stop_after: int | None = None,
          keep_epochs: tuple[int, ...] = ()) -> dict:
    """Train (or resume) a run; returns the last epoch's metrics. `stop_after` ends this call
    after that epoch (as if killed there): calling again resumes. The models of `keep_epochs`
    are kept beside the last (`model_e{N}.pt`), to compare a net at several points of its curve."""
    run = TrainingRun(config.out, config, seed=config.seed, threads=config.threads, progress=progress,
                      what="an S4G training run")
    out = run.out
    data = load_clouds(config.labels, config.preset, config.scenes, config.choices)
    physical = add_trials(data, config.labels[0], config) if config.trials else None
    val = load_clouds([config.val], config.preset) if config.val else None
    device = devices.current()
    net = (S4GNet(config.preset, config.head) if config.init is None
           else load_model(config.init, config.preset, config.head)[0]).to(device)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    schedule = torch.optim.lr_scheduler.StepLR(optimiser, config.step_epochs, 0.5)
    state = {"model": net, "optimiser": optimiser, "schedule": schedule}
    history = run.resume({"label_identity": data.label_identity}, **state)
    scenes = len(data)
    larger = sum(len(s.points) > PRESETS[config.preset].points for s in data.scenes)
    run.say(f"s4g train: {scenes} scenes on a {1000 * PRESETS[config.preset].voxel:.0f} mm grid into "
            f"{PRESETS[config.preset].points} points ({larger} with more, redrawn each epoch), positives "
            f"{data.positive_share:.2f}, preset {config.preset}, indices {1000 * data.index_seconds / scenes:.1f} ms "
            f"per cloud" + (f", resumed at epoch {run.start_epoch}" if run.start_epoch else "")
            + (f"; {physical.trials} physical trials set {physical.points} point labels ({physical.flipped_to_positive}"
               f" negatives made positive, {physical.flipped_to_negative} positives made negative, "
               f"{physical.hard_negatives} hard negatives x {config.gamma:g})" if physical else ""))
    for epoch in run.epochs(config.epochs, stop_after):
        net.train()
        rng = streams.S4G_EPOCH.rng(config.seed, epoch)
        start = time.perf_counter()
        if epoch:
            data.draw(rng)
        order = rng.permutation(scenes)
        totals, batches = {"loss": 0.0}, 0
        for b in run.batches(range(0, scenes, config.batch_size), epoch, config.epochs):
            xyz, idx, classes, scores, rotations, offsets, real, normals, weights = devices.to(make_batch(
                data, order[b:b + config.batch_size], rng if config.augment else None), device)
            with torch.autocast(device.type, torch.bfloat16, enabled=config.precision == "bfloat16"):
                predicted = net(xyz, idx, normals)
            loss, parts = s4g_loss(predicted, classes, scores, rotations, offsets, real, weights)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            totals["loss"] += loss.item()
            for k, v in parts.items():
                totals[k] = totals.get(k, 0.0) + v
            batches += 1
        schedule.step()
        seconds = time.perf_counter() - start
        row = {"epoch": epoch + 1, **{f"train_{k}": v / batches for k, v in totals.items()},
               **{f"share_{k}": v / max(totals["loss"], 1e-12) for k, v in totals.items() if k != "loss"},
               "scenes_per_s": scenes / seconds, "seconds": seconds}
        if val is not None:
            row.update({f"val_{k}": v for k, v in evaluate(net, val).items()})
        run.say(f"epoch {epoch + 1}: " + ", ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "epoch"))
        meta = {"epoch": epoch + 1, "trained_on": list(config.labels), "label_identity": data.label_identity,
                "metrics": row}
        save_model(net, out / "model.pt", meta)
        if epoch + 1 in keep_epochs:
            save_model(net, out / f"model_e{epoch + 1}.pt", meta)
        run.end_epoch(epoch, row, {"label_identity": data.label_identity}, **state)
        _plot_curve(out, history)
    return history[-1] if history else {}


def _plot_curve(out: Path, history: list[dict]) -> None:
    epochs = [r["epoch"] for r in history]
    with figure(out / "curve.png", 1, 3, figsize=(12, 3.5)) as (fig, axes):
        for key, style in (("train_loss", "o-"), ("train_feasible", "s--"), ("train_class", "^--"),
                           ("train_rotation", "v--"), ("train_translation", "d--")):
            axes[0].plot(epochs, [r[key] for r in history], style, label=key.replace("_", " "))
        axes[0].set_xlabel("epoch")
        axes[0].set_title("training loss (weighted terms)")
        axes[0].legend(fontsize=8)
        if "val_class_accuracy" in history[-1]:
            axes[1].plot(epochs, [r["val_feasible_auc"] for r in history], "o-", label="P(feasible) ROC AUC")
            axes[1].plot(epochs, [r["val_feasible_ap"] for r in history], "s-", label="average precision")
            axes[1].plot(epochs, [r["val_feasible_accuracy"] for r in history], "^-", label="feasible-or-not accuracy")
            axes[1].plot(epochs, [r["val_positive_share"] for r in history], "k:", label="base rate (positives)")
            axes[1].set_title("held-out feasibility")
            axes[1].legend(fontsize=8)
            axes[2].plot(epochs, [r["val_rotation_error_deg"] for r in history], "o-", label="rotation (deg)")
            axes[2].plot(epochs, [r["val_translation_error_mm"] for r in history], "s-", label="translation (mm)")
            axes[2].set_title("held-out median errors on positives")
            axes[2].legend(fontsize=8)
        for ax in axes:
            ax.set_xlabel("epoch")
