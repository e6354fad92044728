"""The S4G tables (S4G in the robot tests; its ablations: amodal against visible labels, NMS,
near-vertical approaches) and their cells: label sets and trained S4G nets."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from selfsup_grasp.core.config import ConfigError, to_dict
from selfsup_grasp.core.files import content_hash
from selfsup_grasp.evaluation.stats import PairedComparison
from selfsup_grasp.learning.registry import policy_for_model
from selfsup_grasp.pipeline.cells import CELL_FILE
from selfsup_grasp.pipeline.tables import (
    AblationSpec,
    Cells,
    TableResult,
    rate_text,
    section,
    table,
)


@section("s4g")
@dataclass(frozen=True)
class S4GSettings:
    """The S4G tables' part of a table file (`[s4g]`): label sets, the net, the robot tests."""

    labels: str
    """Label-set TOML on training objects (amodal)."""
    scenes: int
    """Scenes labelled for the main net."""
    val: str
    """Held-out label-set TOML on novel objects (measured every epoch)."""
    val_scenes: int
    robot_seed: int
    robot_scenes: list[str] = field(default_factory=lambda: ["random_test1", "random_test5"])
    robot_trials: int = 200
    epochs: int = 20
    preset: str = "small"
    batch_size: int = 8
    options: str = ""
    """The S4G policy's options in the robot tests (e.g. 'top=10&beta=5')."""
    random: str = "random-pose"
    """The SE(3) random baseline's policy spec."""
    baseline: str = "cnn-stage0"
    """The planar column's model: a model cell another learner's table module offers
    (`pipeline.tables.model_cell`)."""
    baseline_options: str = "rerank=1"
    """Its policy's options (the paper's choice: re-ranking); the policy is the one the model's own
    learner names for it (`registry.policy_for_model`), so this learner names no other."""
    baseline_name: str = "CNN stage 0"
    visible_labels: str | None = None
    """Table s4g_ablations: the visible-cloud labeller's TOML (same scenes and seed as `labels`)."""
    ablation_scenes: int = 300
    """Table s4g_ablations: scenes both label kinds train their nets on."""
    ablation_scene: str = "random_test5"
    ablation_trials: int = 200
    labels_dir: str | None = None
    """An existing label-set folder of `labels` (at least `scenes` scenes) to reuse instead of
    out/cells/s4g_labels/ (a reproduction's own step: `--set s4g.labels_dir=DIR`)."""
    val_dir: str | None = None
    """An existing label-set folder of `val` to reuse, as `labels_dir`."""
    model: str | None = None
    """An S4G net (model.pt) trained on `labels` to reuse as the robot test's net instead of
    training one in out/cells/ (the ablations' nets are still trained)."""

    def need_visible(self) -> str:
        if self.visible_labels is None:
            raise ConfigError("table 's4g_ablations' needs 'visible_labels' in its [s4g] table")
        return self.visible_labels


def s4g_label_set(cells: Cells, config: str, scenes: int, made: str | None = None) -> Path:
    """A label set (cell `s4g_labels/<name>`), labelled or resumed to `scenes` scenes; or the
    folder `made` where one is named (made elsewhere, e.g. by a reproduction's step)."""
    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, run_labels

    if made is not None:
        return _made_label_set(Path(made), LabelSetSpec.load(config), scenes)
    labels = replace(LabelSetSpec.load(config), scenes=scenes)
    folder = cells.out / "cells" / "s4g_labels" / labels.name
    cells.cached(folder, {"labels": labels.identity(), "scenes": scenes},
                lambda: run_labels(labels, folder, progress=cells.progress, pool=cells.pool).total)
    return folder


def s4g_model(cells: Cells, name: str, labels: list[Path], val: Path, scenes: int) -> Path:
    """An S4G net trained on the first `scenes` scenes of label sets (cell `s4g_<name>`),
    resumed or reused."""
    from selfsup_grasp.learners.s4g.train import S4GTrainConfig
    from selfsup_grasp.learners.s4g.train import train as train_s4g

    s4g = cells.spec.need("s4g")
    folder = cells.out / "cells" / f"s4g_{name}"
    config = S4GTrainConfig(labels=tuple(map(str, labels)), val=str(val), out=str(folder), preset=s4g.preset,
                            epochs=s4g.epochs, batch_size=s4g.batch_size, seed=cells.spec.seed, scenes=scenes)
    key = {"config": to_dict(config), "labels": [_label_key(f) for f in labels]}
    cells.cached(folder, key, lambda: train_s4g(config, progress=cells.progress))
    return folder / "model.pt"


def _label_key(folder: Path) -> object:
    """What a net's cell keys a label set by: the cell's own key where the tables made it (as
    before), the folder's content where it was made elsewhere."""
    cell = folder / CELL_FILE
    return json.loads(cell.read_text())["key"]["labels"] if cell.is_file() else content_hash(folder)


def _made_label_set(folder: Path, wanted, scenes: int) -> Path:
    """A label set made elsewhere, checked to be the one the table names, with enough scenes."""
    from selfsup_grasp.core.config import from_dict
    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec

    config = folder / "config.json"
    if not config.is_file():
        raise ConfigError(f"[s4g]: {folder} is not a label-set folder (no config.json)")
    made = from_dict(LabelSetSpec, json.loads(config.read_text()), where=str(config))
    if made.identity() != wanted.identity() or made.scenes < scenes:
        raise ConfigError(f"[s4g]: {folder} holds {made.scenes} scenes of {made.name!r}; the table wants "
                          f"{scenes} of {wanted.name!r} made alike")
    return folder


def _existing(path: str, what: str) -> Path:
    if not Path(path).exists():
        raise ConfigError(f"[s4g]: {path!r} is not {what} (no such file or folder)")
    return Path(path)


def _s4g_main(spec: AblationSpec, cells: Cells) -> tuple[S4GSettings, Path, Path]:
    s4g = spec.need("s4g")
    val = s4g_label_set(cells, s4g.val, s4g.val_scenes, s4g.val_dir)
    labels = s4g_label_set(cells, s4g.labels, s4g.scenes, s4g.labels_dir)
    if s4g.model is not None:
        return s4g, _existing(s4g.model, "an S4G model file"), val
    return s4g, s4g_model(cells, f"amodal_{s4g.scenes}", [labels], val, s4g.scenes), val


def _s4g_spec(options: str) -> str:
    return "s4g:{model}" + (f"?{options}" if options else "")


@table("s4g_robot")
def s4g_robot_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """S4G against the random SE(3) policy and the stage-0 CNN, one grasp per novel-object scene,
    the same scene draws for all (paired); the S4G net's held-out label metrics below."""
    s4g, model, val = _s4g_main(spec, cells)
    baseline = cells.model(s4g.baseline)
    baseline_spec = f"{policy_for_model(baseline)}:{{model}}" + (f"?{s4g.baseline_options}" if s4g.baseline_options
                                                                  else "")
    header = ["robot test", "S4G", "random SE(3)", s4g.baseline_name, "S4G vs random SE(3) (paired)",
              f"S4G vs {s4g.baseline_name} (paired)", "paper"]
    rows = []
    for scene in s4g.robot_scenes:
        a = cells.policy_grasps(_s4g_spec(s4g.options), model, scene, s4g.robot_trials, s4g.robot_seed)
        r = cells.policy_grasps(s4g.random, None, scene, s4g.robot_trials, s4g.robot_seed)
        c = cells.policy_grasps(baseline_spec, baseline, scene, s4g.robot_trials, s4g.robot_seed)
        rows.append((f"{scene}: one grasp per scene, {s4g.robot_trials} scenes", rate_text(a), rate_text(r),
                     rate_text(c),
                     str(PairedComparison.of(r, a)), str(PairedComparison.of(c, a)), paper.get(scene, "-")))
    own = model.resolve().is_relative_to(cells.out.resolve())  # a net made elsewhere: its folder is not ours
    metrics = cells.cached(model.parent / "heldout" if own else cells.out / "cells" / "s4g_heldout",
                           {"model": content_hash(model), "val": str(val)},
                           lambda: _s4g_heldout(model, val, spec.seed))
    rows.append((f"S4G net on held-out novel-object labels ({s4g.val_scenes} scenes)",
                 f"score class {100 * metrics['class_accuracy']:.1f}%, feasible-or-not "
                 f"{100 * metrics['feasible_accuracy']:.1f}% (positives {100 * metrics['positive_share']:.1f}%), "
                 f"rotation {metrics['rotation_error_deg']:.1f} deg, translation "
                 f"{metrics['translation_error_mm']:.1f} mm (medians on positives)", "-", "-", "-", "-",
                 paper.get("heldout", "-")))
    return TableResult(header, rows)


def _s4g_heldout(model: Path, val: Path, seed: int) -> dict[str, float]:
    from selfsup_grasp.learners.s4g.data import load_clouds
    from selfsup_grasp.learners.s4g.train import evaluate
    from selfsup_grasp.learners.s4g.train import load_model as load_s4g

    net, _ = load_s4g(model)
    return evaluate(net, load_clouds([str(val)], net.preset.name))


@table("s4g_ablations")
def s4g_ablations_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """S4G's choices, one at a time: amodal against visible-cloud labels (two nets on the same
    scenes), NMS, and near-vertical approaches only; one grasp per novel-object scene, paired."""
    s4g, model, val = _s4g_main(spec, cells)
    scene, trials, seed = s4g.ablation_scene, s4g.ablation_trials, s4g.robot_seed
    n = s4g.ablation_scenes
    labels = s4g_label_set(cells, s4g.labels, max(n, s4g.scenes), s4g.labels_dir)
    amodal = s4g_model(cells, f"amodal_{n}", [labels], val, n)
    visible = s4g_model(cells, f"visible_{n}", [s4g_label_set(cells, s4g.need_visible(), n)], val, n)
    policy = _s4g_spec(s4g.options)
    with_amodal = cells.policy_grasps(policy, amodal, scene, trials, seed)
    with_visible = cells.policy_grasps(policy, visible, scene, trials, seed)
    full = cells.policy_grasps(policy, model, scene, trials, seed)
    options = [o for o in (s4g.options,) if o]
    no_nms = cells.policy_grasps(_s4g_spec("&".join([*options, "nms=0"])), model, scene, trials, seed)
    vertical = cells.policy_grasps(_s4g_spec("&".join([*options, "max_tilt=15"])), model, scene, trials, seed)
    rows = [
        (f"amodal labels (complete scene), {n} scenes", rate_text(with_amodal), "-", paper.get("amodal", "-")),
        (f"labels from the visible cloud only, {n} scenes", rate_text(with_visible),
         str(PairedComparison.of(with_amodal, with_visible)), paper.get("visible", "-")),
        (f"S4G, {s4g.scenes} scenes: NMS, full SE(3)", rate_text(full), "-", "-"),
        (f"S4G, {s4g.scenes} scenes: without NMS (top collision-free grasps)", rate_text(no_nms),
         str(PairedComparison.of(full, no_nms)), "-"),
        (f"S4G, {s4g.scenes} scenes: near-vertical approaches only (<= 15 deg)", rate_text(vertical),
         str(PairedComparison.of(full, vertical)), paper.get("vertical", "-")),
    ]
    return TableResult([f"variant ({scene}, one grasp per scene, {trials} scenes)", "success",
                        "vs its reference: amodal / NMS, full SE(3) (paired)", "paper"], rows)
