"""The paper's tables, each from one declarative file; every cell is a cached, resumable run.

A table kind is one function registered in `TABLES`; every scene, seed and trial count comes
from its TOML (`experiments/ablations/`), the paper's figures and the column notes from
`experiments/ablations/paper_figures.toml`. A cell is a folder under `out/cells/`: a campaign,
a training run or an evaluation. One rule says a cell is done: its folder holds `cell.json`
with the key of the inputs that made it (a rerun with other inputs recomputes it; campaigns
and trainings resume from their own checkpoints meanwhile). Tables sharing an `out` share
their cells (stage 0, the test set, trained nets).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from selfsup_grasp.core.config import ConfigError, from_dict, load_toml
from selfsup_grasp.core.files import content_hash, short_hash
from selfsup_grasp.core.plugins import import_reference
from selfsup_grasp.core.resources import resolve, with_variant
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learning.registry import learners
from selfsup_grasp.pipeline import cells
from selfsup_grasp.pipeline.ceiling import ORACLE_POINTS, OracleBound
from selfsup_grasp.pipeline.workers import Pool

SECTIONS: dict[str, type] = {}
"""A table file's sections (`[robot]`, `[s4g]`, ...) by name: each a settings dataclass that a
learner's table module registers (`section`) beside the table kinds that read it."""


def section(name: str) -> Callable[[type], type]:
    """Register a settings dataclass as the table-file section `name`."""
    def register(cls: type) -> type:
        SECTIONS[name] = cls
        return cls
    return register


@dataclass(frozen=True)
class AblationSpec:
    """One table (TOML in `experiments/ablations/`): what to compute, on which scenes and seeds."""

    table: str
    """A registered table kind (`table_kinds`)."""
    variant: str
    """'small' (this laptop), 'paper' (the paper's scale), 'tiny' (CI): the file's [variants]."""
    seed: int = 0
    """Seed of the nets, the test-set draw and the baselines' validation split."""
    name: str | None = None
    """Its output folder and title under `out/` (default: the table kind)."""
    sections: dict[str, Any] = field(default_factory=dict)
    """The file's registered sections (`SECTIONS`), parsed: name -> settings."""

    RETIRED: ClassVar[dict[str, str]] = {key: f"it is a key of the [cnn] section now ([cnn] {key} = ...)" for key in (
        "stage0", "testset", "stages", "stage0_dir", "testset_dir", "test_size", "oracle_points", "epochs", "preset",
        "input", "shared_head")}

    @classmethod
    def load(cls, path: str | Path, variant: str | None = None, settings: dict[str, str] | None = None
             ) -> "AblationSpec":
        """A table file (with its `[variants.NAME]` laid over it, the variant its name, and any
        `SECTION.KEY` -> value of `settings` over that): its registered sections parsed by their
        own settings, the rest by this class; a table kind no learner registers is an error naming
        the file and the kinds."""
        path = resolve("experiments", path)
        data, kinds = with_variant(load_toml(path), variant, path), table_kinds()
        for dotted, value in (settings or {}).items():
            name, _, key = dotted.partition(".")
            if name not in SECTIONS or not key:
                raise ConfigError(f"--set {dotted}={value}: name a section's key, SECTION.KEY (sections: "
                                  f"{', '.join(sorted(SECTIONS))})")
            if name in data or _has_defaults(SECTIONS[name]):  # else this file's table has no use for it
                data[name] = {**data.get(name, {}), key: _toml_value(value)}
        if variant is not None:
            data["variant"] = variant
        sections = {name: from_dict(SECTIONS[name], data.pop(name), f"{path}.{name}")
                    for name in list(data) if name in SECTIONS}
        spec = from_dict(cls, data, where=str(path))
        if spec.table not in kinds:
            raise ConfigError(f"{path}: table {spec.table!r} is not a table kind ({', '.join(sorted(kinds))})")
        return replace(spec, sections=sections)

    def need(self, name: str) -> Any:
        """A section this table cannot do without (a clear error naming it when the file lacks it)."""
        value = self.sections.get(name)
        if value is None:
            raise ConfigError(f"table {self.table!r} ({self.variant}) needs {name!r} in its file")
        return value

    def section(self, name: str) -> Any:
        """A section that has defaults: the file's, or the defaults where it has none."""
        return self.sections.get(name) or SECTIONS[name]()


def _has_defaults(settings: type) -> bool:
    """Whether a section's settings stand without the file's section (every key has a default)."""
    from dataclasses import MISSING, fields

    return all(f.default is not MISSING or f.default_factory is not MISSING for f in fields(settings))


def _toml_value(text: str) -> Any:
    """A command-line value as TOML reads it (40, true, [1, 2]), else the text itself (a path)."""
    import tomllib

    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass
class TableResult:
    header: list[str]
    rows: list[tuple]
    plot: Callable[[Path], None] | None = None


class Cells:
    """The cached building blocks every table shares: the one cache rule, any policy's grasps,
    random grasps and the oracle sweep on scene draws. A learner's own cells (its data, its
    trained nets) are functions of a `Cells` in its own table module."""

    def __init__(self, spec: AblationSpec, out: Path, progress: bool, pool: Pool | int = 1):
        self.spec, self.out, self.progress, self.pool = spec, out, progress, pool
        """`pool`: where robot-test episodes run (the same outcomes on any pool)."""
        (out / "cells").mkdir(parents=True, exist_ok=True)

    def cached(self, folder: Path, key: dict[str, Any], compute: Callable[[], Any]) -> Any:
        """The one rule (`pipeline.cells.cached`): `folder/cell.json` with this key is a done cell."""
        return cells.cached(folder, key, compute)

    def random_grasps(self, scene: str, trials: int, seed: int) -> np.ndarray:
        """Outcomes of the random policy's grasps on the same scene draws."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes

        folder = self.out / "cells" / "random_grasps" / f"{Path(scene).stem}_{seed}_{trials}"
        key = {**cells.scene_key(scene), "trials": trials, "seed": seed}
        return np.array(self.cached(folder, key, lambda: grasp_outcomes(
            scene, trials, seed, "random", self.progress, self.pool).astype(int).tolist()), bool)

    def oracle_bound(self, scene: str, episodes: int, seed: int, points: int = ORACLE_POINTS) -> OracleBound:
        """What the dense oracle sweep (`points` per object x 18 angles) lifts on these scene
        draws (cached)."""
        from selfsup_grasp.pipeline.ceiling import oracle_bound

        name = f"{Path(scene).stem}_{seed}_{episodes}" + (f"_{points}" if points != ORACLE_POINTS else "")
        key = {**cells.scene_key(scene), "episodes": episodes, "seed": seed}
        if points != ORACLE_POINTS:
            key["points"] = points
        value = self.cached(self.out / "cells" / "oracle_bound" / name, key, lambda: asdict(oracle_bound(
            scene, episodes, seed, points, progress=self.progress, pool=self.pool)))
        return OracleBound(**value)

    def model(self, name: str) -> Path:
        """A model file another table module makes (`model_cell`), e.g. one learner's net as
        another learner's baseline, named by the table file and never imported."""
        table_kinds()  # imports every table module, which registers its model cells
        if name not in MODEL_CELLS:
            raise ConfigError(f"table {self.spec.table!r}: no model cell {name!r} "
                              f"({', '.join(sorted(MODEL_CELLS)) or 'none registered'})")
        return MODEL_CELLS[name](self)

    def policy_grasps(self, policy: str, model: Path | None, scene: str, trials: int, seed: int) -> np.ndarray:
        """Outcomes of one grasp per scene draw by any policy spec (`{model}` in it stands for
        `model`), cached under `cells/policy_grasps/`."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes

        spec = policy.format(model=model)
        key = {"policy": policy, "model": content_hash(model), **cells.scene_key(scene), "trials": trials,
               "seed": seed}
        folder = self.out / "cells" / "policy_grasps" / f"{Path(scene).stem}_{seed}_{trials}_{short_hash(repr(key))}"
        return np.array(self.cached(folder, key, lambda: grasp_outcomes(
            scene, trials, seed, spec, self.progress, self.pool).astype(int).tolist()), bool)


# --- the tables ---------------------------------------------------------------------------------
TableFunction = Callable[[AblationSpec, Cells, dict[str, str]], TableResult]


TABLES: dict[str, TableFunction] = {}
MODEL_CELLS: dict[str, Callable[[Cells], Path]] = {}
"""Model files by name that a table module offers every table (`Cells.model`)."""


TABLE_NOTES: dict[str, str] = {}
"""Column notes a table kind registers itself, for kinds the shipped `paper_figures.toml` lacks."""


def table(name: str, notes: str | None = None) -> Callable[[TableFunction], TableFunction]:
    """Register a table kind under `name`; `notes` (its report's column notes) for a kind the
    paper has no figures for, e.g. another package's learner's."""
    def register(fn: TableFunction) -> TableFunction:
        TABLES[name] = fn
        if notes is not None:
            TABLE_NOTES[name] = notes
        return fn
    return register


def model_cell(name: str) -> Callable[[Callable[[Cells], Path]], Callable[[Cells], Path]]:
    """Register a function making a model file (a cached cell) under `name`."""
    def register(fn: Callable[[Cells], Path]) -> Callable[[Cells], Path]:
        MODEL_CELLS[name] = fn
        return fn
    return register


def table_kinds() -> dict[str, TableFunction]:
    """Every table kind, registered by the learners' table modules (`Learner.tables`)."""
    for learner in learners().values():
        if learner.tables:
            import_reference(learner.tables)
    return TABLES


def clutter_figures(episodes: list) -> dict[str, str]:
    """Completion, grasp success, attempts to clear, how runs ended, objects lost, over runs."""
    attempts = [len(e.executed) for e in episodes if e.end == "cleared"]
    ends = sorted({e.end for e in episodes})
    return {
        "objects removed (completion)": str(Rate(sum(e.removed for e in episodes), sum(e.objects for e in episodes))),
        "grasp success (successes / attempts)": str(Rate(sum(e.successes for e in episodes),
                                                         sum(len(e.executed) for e in episodes))),
        "mean attempts to clear": f"{np.mean(attempts):.1f}" if attempts else "-",
        "runs ended by": ", ".join(f"{end}: {sum(e.end == end for e in episodes)}" for end in ends),
        "objects fallen off / left out of reach": f"{sum(e.fell_off for e in episodes)} / "
                                                  f"{sum(e.out_of_reach for e in episodes)}",
    }


def rate_text(outcomes: np.ndarray) -> str:
    return str(Rate(int(np.sum(outcomes)), len(outcomes)))


PAPER_FIGURES = "ablations/paper_figures"


def paper_figures() -> dict[str, dict[str, Any]]:
    """The paper's figures and the column notes of every table kind (`paper_figures.toml`)."""
    return load_toml(resolve("experiments", PAPER_FIGURES))


def figures_of(table: str) -> dict[str, Any]:
    """A table kind's section of `paper_figures.toml`: its `notes` and its `[<table>.paper]`
    figures; a missing one is an error naming the file and the section."""
    path = resolve("experiments", PAPER_FIGURES)
    section = paper_figures().get(table)
    if section is None and table in TABLE_NOTES:
        return {"notes": TABLE_NOTES[table], "paper": {}}
    for key, what in (("notes", "its column notes"), ("paper", "the paper's figures")):
        if not isinstance(section, dict) or key not in section:
            name = f"[{table}]" if key == "notes" else f"[{table}.paper]"
            raise ConfigError(f"{path}: no {name} ({what} for table {table!r}); add it beside the other tables'")
    return section


def run_table(spec: AblationSpec, out: str | Path, progress: bool = True,
              command: str = "selfsup-grasp ablate", pool: Pool | int = 1) -> tuple[list[str], list[tuple]]:
    """Compute (or reuse) every cell of the table (under `out/cells/`); write its table.md/.csv,
    report.md and plot.png under `out/<table>/`."""
    out = Path(out)
    figures = figures_of(spec.table)
    result = table_kinds()[spec.table](spec, Cells(spec, out, progress, pool), figures["paper"])
    folder = out / (spec.name or spec.table)
    title = f"{spec.name or spec.table} ({spec.variant})"
    write_table(folder, "table", result.header, result.rows, title=title)
    if result.plot:
        result.plot(folder / "plot.png")
    (folder / "report.md").write_text(
        f"# {title}\n\nMade {time.strftime('%Y-%m-%d %H:%M')} by `{command}`.\n{figures['notes']}\n\n"
        + (folder / "table.md").read_text().split("\n", 2)[2])
    return result.header, result.rows


def campaign_success(folder: Path) -> Rate:
    """Gripper-sensed successes among a campaign's valid trials."""
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        return Rate(store.count("valid = 1 AND success = 1"), store.count("valid = 1"))


def store_key(folder: Path) -> dict[str, Any]:
    """What a campaign store holds: its identity and its trial count."""
    with TrialStore.open(Path(folder) / DB_NAME, readonly=True) as store:
        return {"identity": store.identity, "trials": store.count()}
