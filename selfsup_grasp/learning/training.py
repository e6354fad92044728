"""What every learner's training loop shares, written once: the run folder, a deterministic torch,
the checkpoint a killed run resumes from, `log.csv`, and progress that honours `--quiet`.

A learner's `train()` reads top to bottom around it:

    run = TrainingRun(config.out, config, seed=config.seed, threads=config.threads, progress=progress)
    history = run.resume(model=net, optimiser=optimiser)
    for epoch in run.epochs(config.epochs, stop_after):
        for batch in run.batches(range(...), epoch, config.epochs):
            ...
        run.end_epoch(epoch, row, model=net, optimiser=optimiser)
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import torch

from selfsup_grasp.core.config import ConfigError, to_dict
from selfsup_grasp.core.files import write_text_atomic
from selfsup_grasp.core.plotting import figure
from selfsup_grasp.learning import devices, model_files

CHECKPOINT = "checkpoint.pt"


class TrainingRun:
    """One training run's folder: `config.json`, `checkpoint.pt` (after every whole epoch), `log.csv`."""

    def __init__(self, out: str | Path, config: Any, seed: int, threads: int, progress: bool = True,
                 same_config: Callable[[dict, dict], bool] | None = None, what: str = "a training run") -> None:
        self.out = Path(out)  # made by `resume`, once the data has loaded: a bad input writes nothing
        self.progress = progress
        self.config_json = json.dumps(to_dict(config), indent=2)
        self._same_config = same_config or (lambda stored, mine: stored == mine)
        self._what = what
        self.history: list[dict] = []
        self.start_epoch = 0
        self.stored: dict[str, Any] = {}
        if getattr(config, "portable", False):
            devices.portable()
        torch.set_num_threads(threads)
        torch.manual_seed(seed)
        torch.use_deterministic_algorithms(True)

    def say(self, message: str) -> None:
        """A progress line, unless the run was asked to be quiet."""
        if self.progress:
            print(message)

    def resume(self, identity: dict[str, Any] | None = None, **stateful: Any) -> list[dict]:
        """Load the last whole epoch into `stateful` (net, optimiser, schedule: anything with
        `load_state_dict`) if the folder holds this run; a run of another config, or one trained on
        other data (`identity`), is an error naming the folder. Returns the history so far."""
        path = self.out / CHECKPOINT
        if not path.exists():
            self.out.mkdir(parents=True, exist_ok=True)
            write_text_atomic(self.out / "config.json", self.config_json)
            return self.history
        ckpt = model_files.read(path, "training checkpoint")
        if not self._same_config(json.loads(ckpt["config"]), json.loads(self.config_json)):
            raise ConfigError(f"{self.out} holds {self._what} with another config; use another --out")
        for key, value in (identity or {}).items():
            if ckpt.get(key) != value:
                raise ConfigError(f"{self.out}: its run was trained on other data ({key} differs); use another --out")
        for name, obj in stateful.items():
            obj.load_state_dict(ckpt[name])
        torch.set_rng_state(ckpt["torch_rng"])
        self.start_epoch, self.history = ckpt["epoch"], ckpt["history"]
        self.stored = ckpt
        return self.history

    def epochs(self, total: int, stop_after: int | None = None) -> range:
        """The epochs left; `stop_after` ends this call after that epoch, as if killed there."""
        return range(self.start_epoch, min(total, stop_after or total))

    def batches(self, starts: Iterable[int], epoch: int, total: int) -> Iterator[int]:
        """An epoch's batches with a progress bar (rate, ETA) that `--quiet` hides."""
        from tqdm import tqdm

        return iter(tqdm(starts, desc=f"epoch {epoch + 1}/{total}", unit="batch", disable=not self.progress,
                         mininterval=1.0, leave=False))

    def end_epoch(self, epoch: int, row: dict[str, Any], extra: dict[str, Any] | None = None,
                  **stateful: Any) -> None:
        """Record the epoch's row, then write the checkpoint whole (a killed run resumes from
        the last whole epoch) and `log.csv`."""
        self.history.append(row)
        state = {name: obj.state_dict() for name, obj in stateful.items()}
        model_files.write(self.out / CHECKPOINT, {**state, "epoch": epoch + 1, "history": self.history,
                                                  "config": self.config_json, "torch_rng": torch.get_rng_state(),
                                                  **(extra or {})})
        write_log(self.out / "log.csv", self.history)


def write_log(path: Path, history: list[dict]) -> None:
    """Rows of dicts as CSV, columns from the last row (the fullest)."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(history[-1]))
    writer.writeheader()
    writer.writerows(history)
    write_text_atomic(path, text.getvalue())


def plot_loss_and_accuracy(out: Path, history: list[dict], loss: str) -> None:
    """`curve.png` of a classifier's run: the training loss (`loss` names it) and the
    validation balanced accuracy, per epoch."""
    epochs = [r["epoch"] for r in history]
    with figure(out / "curve.png", figsize=(6, 3.5)) as (fig, ax):
        ax.plot(epochs, [r["train_loss"] for r in history], "o-", label="train loss")
        ax.set_xlabel("epoch")
        ax.set_ylabel(loss)
        ax2 = ax.twinx()
        ax2.plot(epochs, [r["val_balanced_accuracy"] for r in history], "s-", color="C1", label="val balanced acc")
        ax2.set_ylabel("validation balanced accuracy")
        fig.legend(loc="upper center", ncol=2, fontsize=8)
