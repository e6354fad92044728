"""`reproduce`: a plan's steps in order, each a cell keyed by what it is made from; the tiny
preset end to end (twice: the second run does nothing), and one input of each kind changed."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from selfsup_grasp.core.config import ConfigError, load_toml
from selfsup_grasp.pipeline.publish import BEGIN, END, KEPT
from selfsup_grasp.pipeline.reproduce import Plan, Reproduction, Step, input_files

EXPERIMENTS = Path(__file__).parents[1] / "experiments"


def cli(*args: str) -> str:
    run = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", *args], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run.stdout


def rows(path: Path) -> dict[str, dict[str, str]]:
    with open(path) as f:
        return {r[next(iter(r))]: r for r in csv.DictReader(f)}


def counts(text: str) -> tuple[int, int]:
    """'55.0% [...] (11/20)' -> (11, 20)."""
    k, n = text.rsplit("(", 1)[1].rstrip(")").split("/")
    return int(k), int(n)


def rate(text: str) -> float:
    k, n = counts(text)
    return k / n


@pytest.mark.slow
def test_the_tiny_preset_makes_every_table_from_nothing_and_a_second_run_does_nothing(tmp_path):
    out = tmp_path / "tiny"
    cli("reproduce", "tiny", "--out", str(out), "--quiet")
    plan = Plan.load("tiny")
    for step in plan.steps:
        for table in step.tables:
            assert (out / step.name / table).is_file(), f"{step.name} made no {table}"

    methods = rows(out / "tables" / "methods" / "table.csv")
    assert {"heuristic", "HoG + kNN", "HoG + SVM", "CNN stage 0", "CNN stage 0, one shared head",
            "CNN after 2 stage(s)"} <= set(methods)
    headline = {p["name"] for p in load_toml(EXPERIMENTS / "compare" / "headline.toml")["policies"]}
    for folder in ("comparison", "giga"):  # one row per method and table, every method with its model
        table = list(csv.DictReader(open(out / folder / "comparison.csv")))
        ceilings = [r for r in table if r["method"].startswith("ceiling")]
        table = [r for r in table if r not in ceilings]
        assert {r["method"] for r in table} == headline and len(table) == 2 * len(headline)
        for ceiling in ceilings:  # a clutter table's ceiling swept the objects its methods met
            placed = {counts(r["completion"])[1] for r in table if r["table"] == ceiling["table"]}
            assert placed == {counts(ceiling["completion"])[1]}
        assert len(ceilings) == 2 * (1 if folder == "comparison" else 2)  # planar and SE(3) per clutter table
        assert all(0 <= k <= n for k, n in map(counts, (r["success"] for r in table)))  # 0/0: nothing to grasp
        times = {r["method"]: r["processing ms (median / p90)"] for r in table}
        assert all(t != "-" for t in times.values())  # every method timed by the bench
    assert "decision times: `bench policies`" in (out / "comparison" / "comparison.md").read_text()
    assert (out / "comparison" / "episode_times.csv").is_file()
    compared = {r["method"]: r for r in csv.DictReader(open(out / "comparison" / "comparison.csv"))}
    assert compared["CNN stage 0"]["training data"] == "200 trials"

    # what cannot be noise: the dense oracle sweep lifts every single object one random grasp lifted
    [single] = [r for r in csv.DictReader(open(out / "tables" / "robot" / "table.csv"))
                if r["robot test"].startswith("random_test1")]
    assert rate(single["oracle sweep: objects it lifts"]) >= rate(single["random"])

    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != "index.md"}
    again = cli("reproduce", "tiny", "--out", str(out))
    assert "0 steps ran" in again and f"{len(plan.steps)} were fresh" in again
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps  # nothing rewritten
    index = (out / "index.md").read_text()
    assert "| stage0 |" in index and " cores |" in index  # each step stamped with the machine it ran on

    # published: what a reader opens, not the stores, models or cells; the README's table from it
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{BEGIN}\nold\n{END}\n\nafter\n")
    cli("publish", str(out), str(tmp_path / "results" / "tiny"), "--readme", str(readme))
    published = {p.suffix for p in (tmp_path / "results" / "tiny").rglob("*") if p.is_file()}
    assert published <= set(KEPT) and not list((tmp_path / "results" / "tiny").rglob("cells"))
    text = readme.read_text()
    assert text.startswith("# x") and text.endswith("after\n") and "old" not in text
    assert all(f"| {name} |" in text for name in headline) and "(results/tiny/index.md)" in text
    assert (tmp_path / "results" / "README.md").read_text().count("| reproduction |") == 1


def write_inputs(folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    scene = folder / "scene.toml"
    scene.write_text('name = "one box"\n[[exact_objects]]\nshape = "box"\nsize = [0.04, 0.06, 0.05]\n'
                     'position = [0.0, 0.0]\n')
    campaign = folder / "campaign.toml"
    campaign.write_text(f'name = "c"\nscene = "{scene}"\ntrials = 4\ntrials_per_scene = 4\nseed = 1\n')
    labels = folder / "labels.toml"
    labels.write_text(f'name = "l"\nscene = "{scene}"\nscenes = 1\nseed = 2\n')
    return {"scene": scene, "campaign": campaign, "labels": labels}


@pytest.mark.slow
def test_changing_one_input_of_each_kind_reruns_exactly_its_dependants(tmp_path):
    """A scene file, a campaign's seed, a label setting, a folder refit in place (one made
    outside the plan, and a step's own): each makes stale the steps that read it, and only those."""
    files = write_inputs(tmp_path / "inputs")
    outside = tmp_path / "inputs" / "made_outside"
    cli("collect", str(files["campaign"]), "--out", str(outside), "--workers", "1", "--quiet")
    plan = Plan("one input of each kind", "", [
        Step("trials", f"collect {files['campaign']} --out {{out}} --quiet", pool=True),
        Step("export", "export {trials} --csv {out}/trials.csv"),
        Step("labels", f"s4g labels {files['labels']} --out {{out}} --quiet", pool=True),
        Step("reader", f"export {outside} --csv {{out}}/trials.csv"),
    ])
    assert outside in input_files([f"cnn:{outside}?rerank=1"]) and outside in input_files([f"data={outside}"])
    out = tmp_path / "out"
    Reproduction(plan, out, workers=1).run(progress=False)

    def states() -> dict[str, str]:
        return {step.name: state for step, state, _ in Reproduction(plan, out, workers=1).status()}

    assert set(states().values()) == {"done"}
    original = {k: v.read_text() for k, v in files.items()}

    files["campaign"].write_text(original["campaign"].replace("seed = 1", "seed = 3"))
    assert states() == {"trials": "stale", "export": "after trials", "labels": "done", "reader": "done"}
    files["campaign"].write_text(original["campaign"])
    assert set(states().values()) == {"done"}

    files["scene"].write_text(original["scene"].replace("0.04, 0.06", "0.04, 0.07"))
    assert states() == {"trials": "stale", "export": "after trials", "labels": "stale", "reader": "done"}
    files["scene"].write_text(original["scene"])

    files["labels"].write_text(original["labels"].replace("seed = 2", "seed = 4"))
    assert states() == {"trials": "done", "export": "done", "labels": "stale", "reader": "done"}
    files["labels"].write_text(original["labels"])

    (outside / "model.pt").write_bytes(b"refit in the same folder")
    assert states() == {"trials": "done", "export": "done", "labels": "done", "reader": "stale"}
    (outside / "model.pt").unlink()

    (out / "trials" / "model.pt").write_bytes(b"a step's folder refit by hand")
    assert states() == {"trials": "done", "export": "stale", "labels": "done", "reader": "done"}


def test_a_plan_that_reads_a_step_before_it_is_made_is_refused():
    with pytest.raises(ConfigError, match="step 'b' reads 'c', which no step before it makes"):
        Plan("bad", "", [Step("a", "stats x"), Step("b", "stats {c}"), Step("c", "stats y")])


def test_every_preset_lists_its_steps_and_the_small_one_every_committed_table():
    for preset in ("tiny", "small", "paper"):
        plan = Plan.load(preset)
        assert plan.steps and all(step.run.split()[0] for step in plan.steps)
    small = Plan.load("small")
    made = {f"{step.name}/{table}" for step in small.steps for table in step.tables}
    assert {"tables/methods/table.md", "comparison/comparison.md", "giga/giga.md"} <= made


@pytest.mark.slow
def test_a_run_killed_mid_step_resumes_to_the_same_result(tmp_path):
    """SIGKILL to reproduce while a campaign step collects: its command dies with it, the step's
    folder is kept, the rerun resumes the store and ends with the trials of an unbroken run."""
    import os
    import signal
    import time

    from selfsup_grasp.data.trial_store import DB_NAME, TrialStore

    files = write_inputs(tmp_path / "inputs")
    files["campaign"].write_text(files["campaign"].read_text().replace("trials = 4\n", "trials = 60\n"))
    plan_file = tmp_path / "plan.toml"
    plan_file.write_text(f'name = "killed"\nsummary = ""\n[[steps]]\nname = "trials"\n'
                         f'run = "collect {files["campaign"]} --out {{out}} --quiet"\npool = true\n'
                         f'[[steps]]\nname = "export"\nrun = "export {{trials}} --csv {{out}}/trials.csv"\n')
    out = tmp_path / "out"
    run = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "reproduce", str(plan_file), "--out", str(out),
                            "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store, record = out / "trials" / DB_NAME, out / ".steps" / "trials.json"
    deadline = time.time() + 120
    while time.time() < deadline:  # killed once the store holds some trials and not all, the step's time beaten
        if store.is_file() and record.is_file() and json.loads(record.read_text()).get("spent", 0) > 0:
            with TrialStore.open(store, readonly=True) as s:
                if 0 < s.count() < 60:
                    break
        time.sleep(0.2)
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    time.sleep(1.0)  # the step's command follows its parent (PR_SET_PDEATHSIG)
    with TrialStore.open(store, readonly=True) as s:
        partial = s.count()
    assert 0 < partial < 60
    states = {step.name: state for step, state, _ in Reproduction(Plan.load(plan_file), out).status()}
    assert states == {"trials": "resumes", "export": "after trials"}
    killed = json.loads(record.read_text())["spent"]
    cli("reproduce", str(plan_file), "--out", str(out), "--workers", "1")
    assert json.loads(record.read_text())["seconds"] > killed > 0  # the killed run's time counts
    cli("collect", str(files["campaign"]), "--out", str(tmp_path / "unbroken"), "--workers", "1", "--quiet")
    with TrialStore.open(store, readonly=True) as a, TrialStore.open(tmp_path / "unbroken" / DB_NAME,
                                                                       readonly=True) as b:
        assert a.count() == 60 and a.fingerprint() == b.fingerprint()
    assert (out / "export" / "trials.csv").is_file()
