"""Every table from nothing: a plan of steps (`experiments/reproduce/<preset>.toml`), each one
`selfsup-grasp` command run in dependency order, each a cell.

A step's command names the folders of the steps it reads as `{name}` and its own as `{out}`, so
the plan's order is its dependency graph. A step is done when its record (`DIR/.steps/NAME.json`)
holds the key of what it was made from: its command, the content of every file it names (a
campaign, table or comparison file, and the scene and experiment files those name in turn), the
content of the folders it reads, and the package version (bumped when a change moves results).
Change one input and the steps that read it, and those that read them, run again; nothing else.
A step killed part way keeps its folder and resumes through its command's own resume (every
store, training and cell resumes); a step made from other inputs starts from an empty folder,
unless its command keys its own cells (`cells = true`: tables, comparisons), which then rerun
only what changed.

Why not Snakemake or DVC: the unit of caching here is already a content-keyed cell inside each
command (a campaign's scenes, a table's cells, a comparison's episodes), which an engine would
see as one opaque rule; what is left to schedule is a short chain of commands, and a plan that
imports no engine keeps the two set-up commands and CI as they are. A cluster runs the same
plan with `--backend ray`: the steps stay in order, their scenes spread over the cluster.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selfsup_grasp.core.config import ConfigError, load_toml
from selfsup_grasp.core.files import content_hash, write_json_atomic
from selfsup_grasp.core.machine import code_commit, machine
from selfsup_grasp.core.resources import load_experiment, resolve

RECORDS = ".steps"
PLACEHOLDER = re.compile(r"\{(\w+)\}")


@dataclass(frozen=True)
class Step:
    name: str
    run: str
    """The `selfsup-grasp` command line: `{out}` is this step's folder, `{NAME}` step NAME's."""
    pool: bool = False
    """The command runs scenes on the worker pool: reproduce's `--workers` / `--backend` go to it."""
    minutes: float | None = None
    """Its wall time on the machine the plan was made on (2 cores), for a plan never run here."""
    tables: list[str] = field(default_factory=list)
    """The files it makes that the index links (relative to its folder), e.g. 'comparison.md'."""
    cells: bool = False
    """Its command keys its own cells by their inputs (`ablate`, `compare`): made stale, it reruns
    in its folder and reuses every cell that still holds; otherwise it starts from an empty one."""

    def needs(self) -> list[str]:
        return [n for n in PLACEHOLDER.findall(self.run) if n != "out"]


@dataclass(frozen=True)
class Plan:
    name: str
    summary: str
    steps: list[Step]

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for step in self.steps:
            if step.name in seen or step.name == "out" or not step.name.isidentifier():
                raise ConfigError(f"plan {self.name!r}: step name {step.name!r} repeats or is not a plain name")
            missing = [n for n in step.needs() if n not in seen]
            if missing:
                raise ConfigError(f"plan {self.name!r}: step {step.name!r} reads {missing[0]!r}, which no step "
                                  f"before it makes")
            seen.add(step.name)

    @classmethod
    def load(cls, name: str | Path) -> "Plan":
        """A plan by preset name ('tiny', 'small', 'paper': `experiments/reproduce/`) or path."""
        shipped = Path(name).suffix == "" and "/" not in str(name)
        return load_experiment(cls, f"reproduce/{name}" if shipped else name)


# --- what a step is made from ------------------------------------------------------------------
def _named_file(text: str) -> Path | None:
    """The file or folder a command token or a TOML string names: a path, a shipped scene or
    experiment, or the target of `NAME:PATH?...` (a policy spec) or `NAME=PATH` (an option)."""
    if not text or text.startswith("-") or "{" in text:
        return None
    for candidate in (text, _policy_target(text), text.partition("=")[2]):
        if candidate and Path(candidate).exists():
            return Path(candidate)
    for kind in ("experiments", "envs"):
        try:
            return resolve(kind, text)
        except (ConfigError, ValueError, OSError):
            continue
    return None


def _policy_target(text: str) -> str | None:
    """What a token loads if it is a policy spec (read by the registry, as a command would)."""
    if ":" not in text:
        return None
    from selfsup_grasp.policies.registry import parse_spec

    try:
        return parse_spec(text).target
    except (ConfigError, ValueError):
        return None


def input_files(tokens: list[str]) -> list[Path]:
    """Every file or folder a command names, and the scene and experiment files those name,
    transitively."""
    found: dict[Path, None] = {}
    pending = [p for p in map(_named_file, tokens) if p is not None]
    while pending:
        path = pending.pop()
        if path in found:
            continue
        found[path] = None
        if path.suffix == ".toml":
            pending += [p for p in map(_named_file, _strings(load_toml(path))) if p is not None]
    return sorted(found)


def _strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for v in value.values() for s in _strings(v)]
    if isinstance(value, list):
        return [s for v in value for s in _strings(v)]
    return []


def code_version() -> str:
    import selfsup_grasp

    return selfsup_grasp.__version__


class Reproduction:
    """A plan against its folder: each step's key, status and record, and running them."""

    def __init__(self, plan: Plan, out: str | Path, workers: int = 2, backend: str | None = None):
        self.plan, self.out = plan, Path(out)
        self.pool = ["--workers", str(workers)] + (["--backend", backend] if backend else [])

    def folder(self, step: Step) -> Path:
        return self.out / step.name

    def argv(self, step: Step) -> list[str]:
        folders = {s.name: str(self.folder(s)) for s in self.plan.steps} | {"out": str(self.folder(step))}
        tokens = shlex.split(PLACEHOLDER.sub(lambda m: folders[m.group(1)], step.run))
        return tokens + (self.pool if step.pool else [])

    def output_hash(self, name: str) -> str | None:
        """What a step's folder holds now (read afresh: a later step may have refit it in place)."""
        return content_hash(self.out / name)

    def key(self, step: Step) -> dict[str, Any]:
        """What the step is made from (paths as the plan writes them, so a moved folder stays done)."""
        files = input_files(shlex.split(step.run))
        return {"run": step.run, "version": code_version(),
                "files": {_shown(p): content_hash(p) for p in files},
                "reads": {name: self.output_hash(name) for name in step.needs()}}

    def record(self, step: Step) -> dict[str, Any]:
        path = self.out / RECORDS / f"{step.name}.json"
        return json.loads(path.read_text()) if path.is_file() else {}

    def status(self) -> list[tuple[Step, str, float | None]]:
        """Each step: 'done', 'stale' (made from other inputs), 'resumes' (killed part way),
        'to do', or 'after X' (it reads a step that runs first); and its expected minutes."""
        rows, pending = [], set()
        for step in self.plan.steps:
            record = self.record(step)
            minutes = record.get("seconds", 0) / 60 if "seconds" in record else step.minutes
            waits = [n for n in step.needs() if n in pending]
            if waits:
                state = f"after {waits[0]}"
            elif not record:
                state = "to do"
            elif record.get("key") != self.key(step):
                state = "stale"
            else:
                state = "done" if record.get("finished") else "resumes"
            if state != "done":
                pending.add(step.name)
            rows.append((step, state, minutes))
        return rows

    def run(self, progress: bool = True) -> list[tuple[Step, str, float]]:
        """Run every step not done, in order; returns (step, what happened, seconds)."""
        done = []
        total = len(self.plan.steps)
        (self.out / RECORDS).mkdir(parents=True, exist_ok=True)
        for i, step in enumerate(self.plan.steps, 1):
            record, key = self.record(step), self.key(step)
            if record.get("finished") and record.get("key") == key:
                done.append((step, "fresh", 0.0))
                continue
            folder = self.folder(step)
            if record and record.get("key") != key and folder.exists() and not step.cells:
                shutil.rmtree(folder)  # made from other inputs: its resume would refuse or mix them
            expected = step.minutes if "seconds" not in record else record["seconds"] / 60
            if progress:
                eta = f", about {expected:.1f} min" if expected else ""
                print(f"[{i}/{total}] {step.name}: selfsup-grasp {step.run}{eta}", flush=True)
            # A killed run's time so far counts too: the record says it, to the last beat.
            spent = float(record.get("spent", 0.0)) if record.get("key") == key else 0.0
            started = _now()

            def beat(seconds: float) -> None:
                write_json_atomic(self.out / RECORDS / f"{step.name}.json",
                                  {"key": key, "started": started, "spent": round(spent + seconds, 1)})

            beat(0.0)
            seconds = spent + self._execute(step, beat)
            write_json_atomic(self.out / RECORDS / f"{step.name}.json",
                              {"key": key, "started": started, "finished": _now(),
                               "seconds": round(seconds, 1), "command": " ".join(self.argv(step)),
                               "commit": code_commit(), "machine": machine()})
            if progress:
                print(f"[{i}/{total}] {step.name}: done in {seconds / 60:.1f} min", flush=True)
            done.append((step, "ran", seconds))
        write_index(self)
        return done

    def _execute(self, step: Step, beat: Callable[[float], None], every: float = 2.0) -> float:
        """The step's command, to its end; `beat(seconds so far)` every `every` seconds."""
        log = self.out / RECORDS / f"{step.name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with open(log, "w") as f:
            process = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", *self.argv(step)], stdout=f,
                                       stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                                       preexec_fn=_die_with_parent)
            while True:
                try:
                    code = process.wait(timeout=every)
                    break
                except subprocess.TimeoutExpired:
                    beat(time.perf_counter() - start)
        if code != 0:
            tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
            raise StepFailed(f"step {step.name!r} (selfsup-grasp {' '.join(self.argv(step))}) ended with {code}; "
                             f"its log: {log}\n{tail}")
        return time.perf_counter() - start


class StepFailed(RuntimeError):
    """A step's command failed: the steps before it are kept, and a rerun starts from it."""


def write_index(reproduction: Reproduction) -> Path:
    """`DIR/index.md`: each step, its time and the tables it made, linked."""
    lines = [f"# reproduce {reproduction.plan.name}: {reproduction.plan.summary}", "",
             f"Made by `selfsup-grasp reproduce {reproduction.plan.name} --out {reproduction.out}` "
             f"(selfsup-grasp {code_version()}); each step's command and log are in `{RECORDS}/`.", "",
             "| step | command | minutes | finished | commit | machine | tables |", "|---|---|---|---|---|---|---|"]
    total = 0.0
    for step in reproduction.plan.steps:
        record = reproduction.record(step)
        total += record.get("seconds", 0.0)
        minutes = f"{record['seconds'] / 60:.1f}" if "seconds" in record else "-"
        links = ", ".join(f"[{t}]({step.name}/{t})" for t in step.tables
                          if (reproduction.folder(step) / t).is_file()) or "-"
        lines.append(f"| {step.name} | `{step.run}` | {minutes} | {record.get('finished', '-')} | "
                     f"{record.get('commit', '-')} | {record.get('machine', '-')} | {links} |")
    lines += ["", f"Every step: {total / 60:.1f} min of wall time (each step's own run; a step found fresh "
              "keeps the time it was made in)."]
    path = reproduction.out / "index.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _shown(path: Path) -> str:
    """A file as the key names it: a shipped one by its place in the shipped folders (so a clone
    elsewhere keys alike), any other by its path."""
    parts = path.parts
    return "/".join(parts[parts.index("_shipped") + 1:]) if "_shipped" in parts else str(path)


def _die_with_parent() -> None:
    """A step's command ends when reproduce is killed (Linux), so that a rerun never finds a
    step still writing its folder; where the call is missing, the command runs on alone."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _now() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S")
